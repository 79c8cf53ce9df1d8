// Drive Debian's chromium headless (playwright-core, no browser download) through the sampling
// page (one page, three.js loaded once) for each file, and print one JSON line per file as soon
// as it is done: the page's result plus any console errors since the previous file.
// Usage: node sample.js BASE_URL FILE_URL... (FILE_URL relative to BASE_URL; a FILE_URL may end
// in "#fps=HZ&frames=N" for files without mocodec's extras).
// Environment: MOCODEC_CHROMIUM (default /usr/bin/chromium), MOCODEC_TIMEOUT_MS (default 120000).
"use strict";
const { withBrowser } = require("./browser");

(async () => {
  const [base, ...files] = process.argv.slice(2);
  const timeout = Number(process.env.MOCODEC_TIMEOUT_MS || 120000);
  await withBrowser(async (context) => {
    const page = context.pages()[0] || await context.newPage();
    page.setDefaultTimeout(timeout);
    let problems = [];
    page.on("console", (m) => { if (m.type() === "error") problems.push(m.text()); });
    page.on("pageerror", (e) => problems.push(String(e)));
    page.on("requestfailed", (r) => problems.push(`request failed: ${r.url()}`));
    await page.goto(new URL("harness/sample.html", base).href);
    await page.waitForFunction(() => window.__ready === true);
    for (const file of files) {
      const [name, extra] = file.split("#");
      const q = new URLSearchParams(extra || "");
      const result = await page.evaluate(
        ([u, f, n]) => window.sampleFile(u, f, n),
        [new URL(name, base).href, q.get("fps"), q.get("frames")],
      );
      result.file = file;
      result.console_errors = problems;
      problems = [];
      process.stdout.write(JSON.stringify(result) + "\n");
    }
  });
})().catch((e) => {
  console.error(String(e && e.stack || e));
  process.exit(1);
});
