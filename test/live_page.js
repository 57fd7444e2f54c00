// Opens the live view's page in headless Chromium during a run, waits until it has drawn the end
// of the plan, saves a screenshot and prints what it drew (JSON) for test_live.py. It prints
// "ready" once the browser is up, then loads URL as soon as it is served, so that a run started
// after "ready" is watched from its first sample.
//   node live_page.js URL SCREENSHOT PLAN_END_S TIMEOUT_MS
// PLAYWRIGHT_CORE: the playwright-core module's path; CHROMIUM: the browser's executable.
// On failure it prints what the page showed and said (its connection line, the samples it took,
// its console: a failed WebSocket handshake is reported there with its reason).
"use strict";
const { chromium } = require(process.env.PLAYWRIGHT_CORE);

(async () => {
  const [url, shot, planEnd, timeoutMs] = process.argv.slice(2);
  const browser = await chromium.launch({
    executablePath: process.env.CHROMIUM, headless: true, args: ["--no-sandbox"] });
  try {
    const page = await browser.newPage({ viewport: { width: 900, height: 860 } });
    const said = [];
    const t0 = Date.now();
    page.on("console", (m) => said.push(`${(Date.now() - t0) / 1000} s ${m.type()}: ${m.text()}`));
    page.on("pageerror", (e) => said.push(`${(Date.now() - t0) / 1000} s error: ${e}`));
    console.log("ready");
    const until = Date.now() + Number(timeoutMs);
    let loaded = null;
    for (;;) {
      try {
        await page.goto(url);
        loaded = (Date.now() - t0) / 1000;
        break;
      } catch (e) {
        if (Date.now() > until) throw e;
        await new Promise((r) => setTimeout(r, 50));
      }
    }
    try {
      await page.waitForFunction(
        (end) => window.fivebarLive && window.fivebarLive.last
          && window.fivebarLive.last.plan_time !== null && window.fivebarLive.last.plan_time >= end,
        Number(planEnd), { timeout: Number(timeoutMs), polling: 50 });
    } catch (e) {
      const shown = await page.evaluate(() => ({
        conn: document.getElementById("conn").textContent,
        samples: window.fivebarLive && window.fivebarLive.samples,
        last: window.fivebarLive && window.fivebarLive.last })).catch((x) => String(x));
      throw new Error(`${e}; the page loaded ${loaded} s after "ready" and shows `
        + `${JSON.stringify(shown)}; its console:\n${said.slice(-30).join("\n")}`);
    }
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
