// Drive kneebenchd's live view in Debian's headless Chromium (playwright-core).
//
// usage: node page.mjs URLFILE SCREENSHOT.png RESULT.json
//
// The browser starts first (it is the heaviest thing here, and a real-time recording
// should not compete with its start-up): once it runs this prints "ready", then waits
// for URLFILE to hold the page's address.
//
// Opens the page while a run records and checks, with bounded waits (no timing
// assertion), that the plot's data grows while the run records and that the page keeps
// redrawing; waits for the daemon to finish (the stream's "end" event); writes what the
// page then shows of the last run (run id, run i of N,
// samples, late, gaps, interlock, dropped) to RESULT.json for the caller to compare with
// the recorded file, and saves a screenshot. Exits non-zero, saying why, on any failure.
import { chromium } from "playwright-core";
import { existsSync, readFileSync, writeFileSync } from "node:fs";

const [urlFile, shot, resultPath] = process.argv.slice(2);
if (!urlFile || !shot || !resultPath) {
  console.error("usage: node page.mjs URLFILE SCREENSHOT.png RESULT.json");
  process.exit(2);
}
const fail = (msg) => { console.error("page.mjs: FAIL: " + msg); process.exitCode = 1; };

// The flags the machine notes call for: as root no sandbox, and no background
// networking (this machine has no network but loopback). Playwright gives the browser
// a fresh empty profile of its own.
const browser = await chromium.launch({
  executablePath: process.env.KB_CHROMIUM || "/usr/bin/chromium",
  headless: true,
  args: ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"],
});
try {
  const page = await browser.newPage({ viewport: { width: 1280, height: 650 } });
  await page.goto("about:blank");
  console.log("ready");
  let url = "";
  for (const end = Date.now() + 120000; !url && Date.now() < end; ) {
    if (existsSync(urlFile)) url = readFileSync(urlFile, "utf8").trim();
    if (!url) await new Promise((r) => setTimeout(r, 50));
  }
  if (!url) throw new Error("no address in " + urlFile + " within 120 s");
  const errors = [];
  page.on("pageerror", (e) => errors.push(String(e)));
  page.on("console", (m) => { if (m.type() === "error") errors.push(m.text()); });
  await page.goto(url, { waitUntil: "load" });

  const state = () => page.evaluate(() => ({
    statusEvents: window.kbLive.statusEvents,
    ended: !!window.kbLive.ended,
    points: window.kbLive.points(),
    loop: window.kbLive.loopPoints(),
    draws: window.kbLive.draws,
    status: window.kbLive.status,
    conn: document.getElementById("conn").textContent,
  }));
  // Poll a condition on the page's state, up to timeout ms.
  async function until(what, cond, timeout) {
    const end = Date.now() + timeout;
    let s;
    while (Date.now() < end) {
      s = await state();
      if (cond(s)) return s;
      await page.waitForTimeout(50);
    }
    throw new Error("timed out waiting for " + what + "; last state " + JSON.stringify(s));
  }

  // 1. While the run records, the plotted data grows and the page redraws.
  const a = await until("samples on the plot while recording",
    (s) => s.status && s.status.state === "recording" && !s.status.run_status && s.points > 0, 60000);
  const b = await until("the plot to grow",
    (s) => s.points > a.points && s.draws > a.draws, 30000);
  const grewWhileRecording = b.status.state === "recording" && !b.status.run_status;
  console.log(`plot grew from ${a.points} to ${b.points} points (${b.draws - a.draws} redraws) ` +
              `while recording: ${grewWhileRecording}`);
  if (!grewWhileRecording) fail("the plot grew only after the run ended");
  const c = await until("the force-displacement loop", (s) => s.loop > 10, 60000);
  console.log(`loop of cycle has ${c.loop} points`);
  // A screenshot some way into the run (both plots with data, the status panel live);
  // a run that ends first is photographed as it ended.
  await until("the run to be well under way",
    (s) => s.status && (s.status.run_status || s.status.samples >= 0.7 * s.status.planned), 300000);
  await page.screenshot({ path: shot });

  // 2. The daemon finishes (all runs, or stopped by an interlock): the page shows the
  // last run's final numbers.
  const t0 = Date.now(), s0 = await state();
  const end = await until("the daemon to finish", (s) => s.ended && s.status, 300000);
  // For the log only (no timing assertion): how often the page was updated.
  const secs = (Date.now() - t0) / 1000;
  console.log(`page updates: ${end.statusEvents - s0.statusEvents} status events and ` +
              `${end.draws - s0.draws} redraws in ${secs.toFixed(1)} s`);
  await page.waitForTimeout(200); // one more tick reaches the DOM
  const dom = await page.evaluate(() => {
    const t = (id) => document.getElementById(id).textContent;
    return { run_id: t("run-id"), run_index: +t("run-index"), run_count: +t("run-count"),
             samples: +t("samples"), late: +t("late"), gaps: +t("gaps"),
             interlock: t("interlock"), state: t("state"), dropped: +t("dropped"),
             points: window.kbLive.points(), received: window.kbLive.samplesReceived };
  });
  dom.run_status = end.status.run_status;
  console.log("page shows " + JSON.stringify(dom));
  writeFileSync(resultPath, JSON.stringify(dom) + "\n");
  if (errors.length) fail("errors on the page: " + errors.join("; "));
} catch (e) {
  fail(e.message);
} finally {
  await browser.close();
}
