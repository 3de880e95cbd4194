// Open a kneebench report in Debian's headless Chromium (playwright-core, as page.mjs)
// and say what a reader would see.
//
// usage: node report.mjs REPORT.html RESULT.json [SCREENSHOT.png]
//
// Records every console error and page error, and every network request that is not
// the report file itself or a data: URI (a self-contained report makes none); checks
// every <img> decoded (naturalWidth > 0); collects the sections (h2 ids and titles) and
// every number cell's data-key -> data-v; writes all of it to RESULT.json for the
// caller to compare with the programs' JSON. Exits non-zero, saying why, on an error,
// a request, or a figure that did not render.
import { chromium } from "playwright-core";
import { writeFileSync } from "node:fs";
import { resolve } from "node:path";

const [html, resultPath, shot] = process.argv.slice(2);
if (!html || !resultPath) {
  console.error("usage: node report.mjs REPORT.html RESULT.json [SCREENSHOT.png]");
  process.exit(2);
}
const url = "file://" + resolve(html);
const browser = await chromium.launch({
  executablePath: process.env.KB_CHROMIUM || "/usr/bin/chromium",
  headless: true,
  args: ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"],
});
let failed = false;
const fail = (msg) => { console.error("report.mjs: FAIL: " + msg); failed = true; };
try {
  const page = await browser.newPage({ viewport: { width: 1280, height: 900 } });
  const errors = [], requests = [];
  page.on("pageerror", (e) => errors.push(String(e)));
  page.on("console", (m) => { if (m.type() === "error") errors.push(m.text()); });
  page.on("request", (r) => {
    const u = r.url();
    if (u !== url && !u.startsWith("data:")) requests.push(u);
  });
  await page.goto(url, { waitUntil: "load" });
  const seen = await page.evaluate(() => ({
    sections: [...document.querySelectorAll("h2[id]")].map((h) => ({ id: h.id, title: h.textContent })),
    images: [...document.images].map((i) => ({ id: i.id, complete: i.complete, w: i.naturalWidth, h: i.naturalHeight })),
    values: Object.fromEntries([...document.querySelectorAll("[data-key]")].map((e) =>
      [e.dataset.key, { v: Number(e.dataset.v), shown: e.textContent }])),
    scripts: document.scripts.length,
  }));
  seen.errors = errors;
  seen.requests = requests;
  if (errors.length) fail("console/page errors: " + errors.join(" | "));
  if (requests.length) fail("network requests: " + requests.join(" "));
  const broken = seen.images.filter((i) => !i.complete || i.w === 0);
  if (!seen.images.length) fail("no figures");
  if (broken.length) fail("figures that did not render: " + broken.map((i) => i.id).join(" "));
  if (shot) await page.screenshot({ path: shot, fullPage: false });
  writeFileSync(resultPath, JSON.stringify(seen));
  console.log(`report: ${seen.sections.length} sections, ${seen.images.length} figures, ` +
              `${Object.keys(seen.values).length} numbers, ${requests.length} requests, ${errors.length} errors`);
} catch (e) {
  fail(String(e));
} finally {
  await browser.close();
}
process.exit(failed ? 1 : 0);
