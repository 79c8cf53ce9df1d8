// Drive `mocodec view`'s page in headless chromium: load it, play, switch what is compared,
// click a key pose of the strip, save a screenshot; print one JSON line of what was seen.
// Usage: node view.js PAGE_URL SCREENSHOT.png [WIDTH HEIGHT]
// The JSON: {samples: [state while playing], before/orbited: state before and after a drag and a
// wheel on the stage, scrubbed: after a click a quarter along the error chart (axis: its time
// axis), slowed: after choosing 0.5x, compared: after "both", clicked: after clicking the strip's
// 4th pose (cell), problems: [console errors and warnings, page errors, failed requests, requests
// that left the page's server], probe: what problems caught of a request to elsewhere the script
// itself makes at the end}.
"use strict";
const { FLAGS, withBrowser } = require("./browser");

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

(async () => {
  const [url, shot, width = "1280", height = "860"] = process.argv.slice(2);
  const origin = new URL(url).origin;
  const viewport = { width: Number(width), height: Number(height) };
  // every host name but the page's resolves to nothing: a request meant for elsewhere fails here
  // (and is reported below) instead of reaching the internet
  const args = [...FLAGS, `--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE ${new URL(url).hostname}`];
  await withBrowser(async (context) => {
    const problems = [];
    // every request of the browser context (pages, workers), not only the page's own
    context.on("request", (r) => { if (!r.url().startsWith(origin + "/") && !r.url().startsWith("data:")) problems.push(`left the server: ${r.url()}`); });
    const page = context.pages()[0] || await context.newPage();
    await page.setViewportSize(viewport);
    page.setDefaultTimeout(60000);
    page.on("console", (m) => { if (m.type() === "error" || m.type() === "warning") problems.push(`${m.type()}: ${m.text()}`); });
    page.on("pageerror", (e) => problems.push(`page error: ${e}`));
    page.on("requestfailed", (r) => problems.push(`request failed: ${r.url()}`));
    await page.goto(url);
    await page.waitForFunction(() => window.viewer && window.viewer.state().ready);
    const state = () => page.evaluate(() => window.viewer.state());
    // play with the page's own button, and watch the clock
    await page.click("#play");
    const samples = [];
    for (let i = 0; i < 6; i++) {
      await sleep(200);
      samples.push(await state());
    }
    await page.click("#play");  // pause
    // orbit (drag on the stage) and zoom (wheel)
    const stage = await page.locator("#stage").boundingBox();
    const before = await state();
    await page.mouse.move(stage.x + stage.width / 2, stage.y + stage.height / 2);
    await page.mouse.down();
    await page.mouse.move(stage.x + stage.width / 2 + 120, stage.y + stage.height / 2 + 30, { steps: 4 });
    await page.mouse.up();
    await page.mouse.wheel(0, 300);
    await sleep(100);
    const orbited = await state();
    await page.dblclick("#stage");  // back to the fitted view for the picture
    // scrub: click on the error chart a quarter of the way along its time axis
    const axis = await page.evaluate(() => window.viewer.axis());
    const chart = await page.locator("#errors").boundingBox();
    const x = axis.left + 0.25 * (chart.width - axis.left - axis.right);
    await page.mouse.click(chart.x + x, chart.y + chart.height / 2);
    await sleep(100);
    const scrubbed = await state();
    // speed: half
    await page.selectOption("#speed", "0.5");
    const slowed = await state();
    // both comparisons: the engine's keys are made now, on first request
    await page.selectOption("#compare", "both");
    await page.waitForFunction(() => window.viewer.state().pending === 0 && window.viewer.state().compare === "both");
    const compared = await state();
    // the strip: click its 4th pose (the page's layout says where it is)
    const cell = await page.evaluate(() => window.viewer.stripCell(3));
    const box = await page.locator("#timeline").boundingBox();
    await page.mouse.click(box.x + cell.x + cell.w / 2, box.y + cell.y + cell.h / 2);
    await page.waitForFunction((f) => window.viewer.state().frame === f, cell.frame);
    await sleep(100);
    const clicked = await state();
    await page.screenshot({ path: shot });
    // the watch on requests works: a request for elsewhere, made on purpose, is caught (and blocked)
    const seenBefore = problems.length;
    await page.evaluate(() => fetch("http://mocodec-probe.invalid/x").catch(() => null));
    await sleep(100);
    const probe = problems.splice(seenBefore);
    process.stdout.write(JSON.stringify({ samples, before, orbited, scrubbed, axis, slowed, compared, clicked, cell, problems, probe }) + "\n");
  }, { args });
})().catch((e) => {
  console.error(String(e && e.stack || e));
  process.exit(1);
});
