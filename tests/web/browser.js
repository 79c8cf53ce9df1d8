// Debian's chromium, headless, through playwright-core (no browser download): the launch every
// browser test shares. Environment: MOCODEC_CHROMIUM (default /usr/bin/chromium).
"use strict";
const fs = require("fs");
const os = require("os");
const path = require("path");
const { chromium } = require("playwright-core");

const FLAGS = [
  "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
  "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic",
  "--disable-default-apps", "--disable-extensions",
];

// run `body(context)` in a fresh browser profile, closed and removed afterwards
async function withBrowser(body, options = {}) {
  const profile = fs.mkdtempSync(path.join(os.tmpdir(), "mocodec-chromium-"));
  const context = await chromium.launchPersistentContext(profile, {
    executablePath: process.env.MOCODEC_CHROMIUM || "/usr/bin/chromium",
    headless: true,
    args: FLAGS,
    ...options,
  });
  try {
    return await body(context);
  } finally {
    await context.close();
    fs.rmSync(profile, { recursive: true, force: true });
  }
}

module.exports = { FLAGS, withBrowser };
