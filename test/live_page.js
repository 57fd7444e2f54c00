// Opens the live view's page in headless Chromium during a run, waits until it has drawn the end
// of the plan, saves a screenshot and prints what it drew (JSON) for test_live.py. It prints
// "ready" once the browser is up, then loads URL as soon as it is served, so that a run started
// after "ready" is watched from its first sample.
//   node live_page.js URL SCREENSHOT PLAN_END_S TIMEOUT_MS
// PLAYWRIGHT_CORE: the playwright-core module's path; CHROMIUM: the browser's executable.
"use strict";
const { chromium } = require(process.env.PLAYWRIGHT_CORE);

(async () => {
  const [url, shot, planEnd, timeoutMs] = process.argv.slice(2);
  const browser = await chromium.launch({
    executablePath: process.env.CHROMIUM, headless: true, args: ["--no-sandbox"] });
  try {
    const page = await browser.newPage({ viewport: { width: 900, height: 860 } });
    console.log("ready");
    const until = Date.now() + Number(timeoutMs);
    for (;;) {
      try {
        await page.goto(url);
        break;
      } catch (e) {
        if (Date.now() > until) throw e;
        await new Promise((r) => setTimeout(r, 50));
      }
    }
    await page.waitForFunction(
      (end) => window.fivebarLive && window.fivebarLive.last
        && window.fivebarLive.last.plan_time !== null && window.fivebarLive.last.plan_time >= end,
      Number(planEnd), { timeout: Number(timeoutMs), polling: 50 });
    await page.waitForTimeout(300);
    await page.screenshot({ path: shot });
    const state = await page.evaluate(() => ({
      samples: window.fivebarLive.samples, topic: window.fivebarLive.topic,
      last: window.fivebarLive.last, drawn: window.fivebarLive.drawn,
      drives: document.getElementById("state").textContent }));
    console.log(JSON.stringify(state));
  } finally {
    await browser.close();
  }
})().catch((e) => { console.error(String(e)); process.exit(1); });
