// The replay page (`sotbt replay`) in headless Chromium, driven by playwright-core:
//  - it loads from a file:// URL with no console error and no page error;
//  - at three cursor positions the 3D view differs as the arm moves;
//  - the arm's pixels are where the recorded hand and TCP project (the recording's /tf,
//    read by the Python mcap package, not by the page; the camera from the page);
//  - the BT nodes shown at a time are those running, by the .btlog, at that time.
//
//   node tests/browser/replay.mjs PAGE.html RUN.btlog FRAMES.json OUT_DIR
// BROWSERS: `chromium,firefox` by default. PW_DIR: where playwright-core (Chromium) and
// puppeteer-core (Firefox, over WebDriver BiDi: playwright drives only its own patched
// Firefox) are installed; CHROMIUM and FIREFOX: the browsers (Debian's chromium and
// firefox-esr). Firefox gets WebGL only with a display: run under xvfb-run.
import { createRequire } from "node:module";
import { readFileSync, writeFileSync } from "node:fs";
import { pathToFileURL } from "node:url";

const [page_path, btlog_path, frames_path, out_dir] = process.argv.slice(2);
const require = createRequire((process.env.PW_DIR || ".") + "/");
const browsers = (process.env.BROWSERS || "chromium,firefox").split(",").filter(Boolean);
let failed = 0;
function check(ok, what) {
  console.log(`${ok ? "ok  " : "FAIL"} ${what}`);
  if (!ok) failed++;
}

// ---- the .btlog: header, the tree's XML, 9-byte records ----
function readBtlog(path) {
  const b = readFileSync(path);
  const magic = b.subarray(0, 18).toString();
  if (magic !== "BTCPP4-FileLogger2") throw new Error(`${path}: not a .btlog`);
  const len = b.readUInt32LE(19);
  const xml = b.subarray(23, 23 + len).toString();
  const recs = [];
  for (let o = 23 + len + 8; o + 9 <= b.length; o += 9) {
    const us = b.readUIntLE(o, 6), uid = b.readUInt16LE(o + 6), st = b[o + 8];
    recs.push([us, uid, ["IDLE", "RUNNING", "SUCCESS", "FAILURE", "SKIPPED"][st]]);
  }
  return { xml, recs };
}
// Parent of every node from the XML (its own small tag walk: not the page's DOMParser code).
function treeOf(xml) {
  const parent = new Map(), name = new Map(), subtreeOf = new Map(), rootsOf = new Map();
  const stack = [];
  const attr = (s, k) => { const m = s.match(new RegExp(`\\s${k}="([^"]*)"`)); return m ? m[1] : null; };
  for (const m of xml.matchAll(/<(\/?)([\w:.-]+)([^>]*?)(\/?)>/g)) {
    const [, close, tag, attrs, selfClose] = m;
    if (close) { stack.pop(); continue; }
    const uid = attr(attrs, "_uid");
    const entry = { tag, uid: uid === null ? null : +uid, fullpath: attr(attrs, "_fullpath") };
    if (entry.uid !== null) {
      name.set(entry.uid, attr(attrs, "name") || attr(attrs, "ID") || tag);
      const up = [...stack].reverse().find((e) => e.uid !== null || e.tag === "BehaviorTree");
      if (up && up.uid !== null) parent.set(entry.uid, up.uid);
      else if (up) rootsOf.set(entry.uid, up.fullpath);
      if (tag === "SubTree") subtreeOf.set(entry.fullpath, entry.uid);
    }
    if (!selfClose) stack.push(entry);
  }
  for (const [uid, fp] of rootsOf) if (subtreeOf.has(fp)) parent.set(uid, subtreeOf.get(fp));
  return { parent, name };
}
function runningLeavesAt(log, tree, t) {
  const st = new Map();
  for (const [us, uid, s] of log.recs) { if (us > t * 1e6 + 0.5) break; st.set(uid, s); }
  const running = [...st].filter(([, s]) => s === "RUNNING").map(([u]) => u);
  const busy = new Set(running.map((u) => tree.parent.get(u)));
  return running.filter((u) => !busy.has(u)).sort((a, b) => a - b);
}

// ---- pixels ----
const isArm = (r, g, b) => b > 40 && g / b < 0.55 && r / b > 0.5 && r / b < 0.95; // the links' purple
const isFinger = (r, g, b) => r > 40 && g / r < 0.45 && b / r < 0.45;
function project(vp, p, w, h) {
  const x = vp[0] * p[0] + vp[4] * p[1] + vp[8] * p[2] + vp[12];
  const y = vp[1] * p[0] + vp[5] * p[1] + vp[9] * p[2] + vp[13];
  const ww = vp[3] * p[0] + vp[7] * p[1] + vp[11] * p[2] + vp[15];
  return [(x / ww * 0.5 + 0.5) * w, (1 - (y / ww * 0.5 + 0.5)) * h];
}
function fraction(px, w, h, cx, cy, half, pred) {
  let n = 0, k = 0;
  for (let y = Math.round(cy) - half; y <= Math.round(cy) + half; y++)
    for (let x = Math.round(cx) - half; x <= Math.round(cx) + half; x++) {
      if (x < 0 || y < 0 || x >= w || y >= h) continue;
      const o = 4 * (y * w + x);
      n++;
      if (pred(px[o], px[o + 1], px[o + 2])) k++;
    }
  return n ? k / n : 0;
}

// One browser behind the few calls the checks make.
async function open(kind) {
  if (kind === "chromium") {
    const { chromium } = require("playwright-core");
    const browser = await chromium.launch({
      executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
      args: ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             "--use-angle=swiftshader", "--enable-unsafe-swiftshader"],
    });
    const page = await browser.newPage({ viewport: { width: 1300, height: 820 } });
    return { browser, page, text: (sel) => page.textContent(sel) };
  }
  if (kind === "firefox") {
    const puppeteer = require("puppeteer-core");
    const browser = await puppeteer.launch({
      browser: "firefox",
      executablePath: process.env.FIREFOX || "/usr/bin/firefox-esr",
      // Headless Firefox gives no WebGL context here; under xvfb-run it has Mesa's.
      headless: !process.env.DISPLAY,
      extraPrefsFirefox: { "webgl.force-enabled": true, "network.proxy.type": 0 },
    });
    const page = await browser.newPage();
    await page.setViewport({ width: 1300, height: 820 });
    return { browser, page, text: (sel) => page.$eval(sel, (e) => e.textContent) };
  }
  throw new Error(`unknown browser ${kind}`);
}

async function checkIn(kind) {
  console.log(`--- ${kind}`);
  const { browser, page, text } = await open(kind);
  try {
    await checks(kind, page, text);
  } finally {
    await browser.close();
  }
}

async function checks(kind, page, text) {
  const errors = [];
  const requests = [];
  page.on("console", (m) => { if (m.type() === "error") errors.push(m.text()); });
  page.on("pageerror", (e) => errors.push(e.message));
  page.on("request", (r) => { if (!r.url().startsWith("file:") && !r.url().startsWith("data:")) requests.push(r.url()); });
  await page.goto(pathToFileURL(page_path).href);
  await page.waitForFunction(() => window.replay && window.replay.count() > 0);
  check(errors.length === 0, `loads with no console or page error (${errors.join(" | ") || "none"})`);
  // The browser's own resource timing as well: not every driver reports every request.
  const loaded = await page.evaluate(() => performance.getEntriesByType("resource")
    .map((e) => e.name).filter((u) => !u.startsWith("file:") && !u.startsWith("data:")));
  check(requests.length === 0 && loaded.length === 0,
    `asks the network for nothing (${requests.length} requests seen, ${loaded.length} resources loaded${loaded.length ? ": " + loaded.join(" ") : ""})`);

  const frames = JSON.parse(readFileSync(frames_path, "utf8")); // {t: [...], hand: [...], tcp: [...]}
  const log = readBtlog(btlog_path);
  const tree = treeOf(log.xml);
  const n = await page.evaluate(() => window.replay.count());
  const shots = [];
  let nonEmpty = 0;
  for (const frac of [0.15, 0.45, 0.8]) {
    const i = Math.floor((n - 1) * frac);
    await page.evaluate((k) => window.replay.seek(k), i);
    const t = await page.evaluate(() => window.replay.time());
    const cam = await page.evaluate(() => window.replay.camera());
    // The canvas's own pixels (the test's code, run in the page).
    const px = await page.evaluate(() => {
      const c = document.getElementById("view");
      const o = document.createElement("canvas");
      o.width = c.width; o.height = c.height;
      const g = o.getContext("2d");
      g.drawImage(c, 0, 0);
      return Array.from(g.getImageData(0, 0, c.width, c.height).data);
    });
    await page.screenshot({ path: `${out_dir}/replay-${kind}-${Math.round(frac * 100)}.png` });
    shots.push(px);
    // The recorded hand and TCP at t (nearest sample).
    let k = 0;
    for (let j = 0; j < frames.t.length; j++) if (Math.abs(frames.t[j] - t) < Math.abs(frames.t[k] - t)) k = j;
    const [hx, hy] = project(cam.viewProj, frames.hand[k], cam.width, cam.height);
    const [tx, ty] = project(cam.viewProj, frames.tcp[k], cam.width, cam.height);
    const armHere = fraction(px, cam.width, cam.height, hx, hy, 6, isArm);
    const fingersNearTcp = fraction(px, cam.width, cam.height, tx, ty, 15, (r, g, b) => isArm(r, g, b) || isFinger(r, g, b));
    const armAnywhere = fraction(px, cam.width, cam.height, cam.width / 2, cam.height / 2, 400, isArm);
    check(armHere > 0.5, `t=${t.toFixed(2)} s: the hand projects to (${hx.toFixed(0)}, ${hy.toFixed(0)}) px, ${(100 * armHere).toFixed(0)} % arm pixels there`);
    check(fingersNearTcp > 0.05 && fingersNearTcp > 2 * armAnywhere,
      `t=${t.toFixed(2)} s: around the projected TCP (${tx.toFixed(0)}, ${ty.toFixed(0)}) ${(100 * fingersNearTcp).toFixed(0)} % arm or finger pixels, ${(100 * armAnywhere).toFixed(1)} % over the whole view`);
    // The BT nodes the page shows, against the .btlog.
    const shown = await page.evaluate(() => document.getElementById("bt-active").dataset.uids);
    const want = runningLeavesAt(log, tree, t);
    if (want.length) nonEmpty++;
    check(shown === want.join(","), `t=${t.toFixed(2)} s: BT running ${shown || "(none)"} on the page, ${want.join(",") || "(none)"} in the .btlog (${want.map((u) => tree.name.get(u)).join(", ")})`);
    const shownText = await text("#bt-active");
    check(want.every((u) => shownText.includes(tree.name.get(u))), `t=${t.toFixed(2)} s: the page names them: ${shownText}`);
  }
  check(nonEmpty > 0, "a node was running at one of the three times at least");
  // At the first sample at or after the moment a node starts running, over the whole run
  // (40 such moments): an off-by-one in time shows here.
  const times = await page.evaluate(() => window.replay.times());
  const starts = log.recs.filter(([, , s]) => s === "RUNNING").map(([us]) => us);
  const picked = [...new Set(starts)].filter((_, j, a) => j % Math.max(1, Math.floor(a.length / 40)) === 0);
  let agree = 0;
  const disagree = [];
  for (const us of picked) {
    const i = times.findIndex((t) => t * 1e6 + 0.5 >= us);
    if (i < 0) continue;
    await page.evaluate((k) => window.replay.seek(k), i);
    const shown = await page.evaluate(() => document.getElementById("bt-active").dataset.uids);
    const want = runningLeavesAt(log, tree, times[i]).join(",");
    if (shown === want) agree++; else disagree.push(`${times[i].toFixed(3)} s: ${shown} vs ${want}`);
  }
  check(disagree.length === 0 && agree >= 20, `BT nodes at ${agree} moments a node starts running agree with the .btlog${disagree.length ? ": " + disagree.slice(0, 3).join("; ") : ""}`);
  const differ = (a, b) => { let d = 0; for (let o = 0; o < a.length; o += 4) if (Math.abs(a[o] - b[o]) + Math.abs(a[o + 1] - b[o + 1]) + Math.abs(a[o + 2] - b[o + 2]) > 30) d++; return d / (a.length / 4); };
  for (const [a, b] of [[0, 1], [1, 2], [0, 2]]) {
    const d = differ(shots[a], shots[b]);
    check(d > 0.003, `views ${a + 1} and ${b + 1} differ in ${(100 * d).toFixed(2)} % of their pixels`);
  }
  // Play runs the cursor forward.
  await page.evaluate(() => window.replay.seek(0));
  await page.click("#play");
  await new Promise((r) => setTimeout(r, 700));
  const moved = await page.evaluate(() => window.replay.index());
  check(moved > 0, `play moves the cursor (to sample ${moved})`);
  check(errors.length === 0, `no console error by the end (${errors.join(" | ") || "none"})`);
}

for (const kind of browsers) await checkIn(kind);
writeFileSync(`${out_dir}/browser-test.txt`, failed ? `${failed} failed\n` : "passed\n");
if (failed) { console.log(`${failed} check(s) failed`); process.exit(1); }
console.log("replay page: all checks passed");
