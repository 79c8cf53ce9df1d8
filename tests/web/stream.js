// Drive Debian's chromium headless (tests/web/browser.js) through harness/stream.html: for each
// job (a JSON list on the command line), the page's client connects to a `mocodec serve` server,
// and one JSON line per job is printed as soon as it is done.
// Usage: node stream.js BASE_URL JOBS_JSON. Environment: MOCODEC_CHROMIUM, MOCODEC_TIMEOUT_MS.
"use strict";
const { withBrowser } = require("./browser");

(async () => {
  const [base, jobs] = process.argv.slice(2);
  const timeout = Number(process.env.MOCODEC_TIMEOUT_MS || 120000);
  await withBrowser(async (context) => {
    const page = context.pages()[0] || await context.newPage();
    page.setDefaultTimeout(timeout);
    let problems = [];
    page.on("console", (m) => { if (m.type() === "error") problems.push(m.text()); });
    page.on("pageerror", (e) => problems.push(String(e)));
    await page.goto(new URL("harness/stream.html", base).href);
    await page.waitForFunction(() => window.__ready === true);
    for (const job of JSON.parse(jobs)) {
      const result = await page.evaluate((j) => window.runStream(j), job);
      result.console_errors = problems;
      problems = [];
      process.stdout.write(JSON.stringify(result) + "\n");
    }
  });
})().catch((e) => {
  console.error(String(e && e.stack || e));
  process.exit(1);
});
