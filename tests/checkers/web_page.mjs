// Loads mocapd's page in Debian's headless Chromium (driven by playwright-core), takes two screenshots of the
// canvas a moment apart, then clicks Stop recording, Start recording and, a second later, Stop recording again:
// node web_page.mjs PAGE_URL OUT_DIR. Prints one JSON line: frames drawn, the status texts seen, console errors.
import { createRequire } from "node:module";
const require = createRequire(process.env.MOCAPD_CHECKERS + "/page-node/");
const { chromium } = require("playwright-core");
const [url, out] = [process.argv[2], process.argv[3]];
const report = { errors: [], frames: 0, messages: [] };
const browser = await chromium.launch({
  executablePath: process.env.MOCAPD_CHROMIUM || "/usr/bin/chromium",
  args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync"],
});
try {
  const page = await browser.newPage({ viewport: { width: 1000, height: 700 } });
  page.on("console", m => { if (m.type() === "error") report.errors.push(m.text()); });
  page.on("pageerror", e => report.errors.push(String(e)));
  await page.goto(url);
  await page.waitForFunction(() => window.mocapFrames > 5, null, { timeout: 60000 });
  const box = await page.locator("#c").boundingBox();
  report.canvas = box;
  await page.screenshot({ path: out + "/shot1.png" });
  await page.waitForTimeout(700);
  await page.screenshot({ path: out + "/shot2.png" });
  // Orbit: drag across the canvas and take a third view.
  await page.mouse.move(box.x + 200, box.y + 300);
  await page.mouse.down();
  await page.mouse.move(box.x + 420, box.y + 260, { steps: 8 });
  await page.mouse.up();
  await page.screenshot({ path: out + "/shot3.png" });
  report.frames = await page.evaluate(() => window.mocapFrames);
  const waitMsg = async (re) => {
    await page.waitForFunction(r => new RegExp(r).test(document.getElementById("msg").textContent + " " + document.getElementById("rec").textContent), re, { timeout: 30000 });
    report.messages.push(await page.evaluate(() => document.getElementById("msg").textContent + " | " + document.getElementById("rec").textContent));
  };
  await page.click("#stop");
  await waitMsg("wrote |not recording");
  await page.click("#start");
  await waitMsg("recording: ");
  await page.waitForTimeout(1500);
  await page.click("#stop");
  await waitMsg("wrote .*take-");
  report.status = await page.evaluate(() => window.mocapStatus);
  // What the operator reads: the device table (rate, lost, battery, latency) and the sink table, as text rows.
  await page.waitForFunction(() => document.querySelectorAll("#devices tbody tr").length > 0, null, { timeout: 30000 });
  report.tables = await page.evaluate(() => Object.fromEntries(["devices", "sinks"].map(id =>
    [id, [...document.querySelectorAll("#" + id + " tbody tr")].map(tr => [...tr.cells].map(c => c.textContent.trim()))])));
} catch (e) {
  report.errors.push(String(e));
} finally {
  await browser.close();
}
console.log(JSON.stringify(report));
