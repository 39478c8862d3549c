// End-to-end test of the console in headless Chromium (Debian's /usr/bin/chromium through
// playwright-core) against a running occ-server. Started by tests/tests/console.rs, which starts the
// real all-in-one server first; it can also be run by hand against any server:
//
//   OCC_URL=http://127.0.0.1:8080 OCC_TOKEN=... SCREENSHOT_DIR=/tmp/shots node e2e/console.e2e.mjs
//
// Every step prints one line; the first failure prints "FAIL: <what>" and exits 1. The whole run is
// bounded by OCC_E2E_TIMEOUT_S (default 300 s).

import { mkdirSync, mkdtempSync, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import { join } from "node:path";
import { chromium } from "playwright-core";

const BASE = (process.env.OCC_URL || "http://127.0.0.1:8080").replace(/\/$/, "");
const TOKEN = process.env.OCC_TOKEN || "";
const SHOTS = process.env.SCREENSHOT_DIR || "";
const UPLOAD = process.env.OCC_DEMO_FILE || "";
// A ROS 2 vehicle the test publishes on the vehicle network (tests/ros2_client.py), and its position.
const ROS2 = process.env.OCC_ROS2_VEHICLE || "";
const ROS2_AT = JSON.parse(process.env.OCC_ROS2_POSITION || "null");
const BUDGET_S = Number(process.env.OCC_E2E_TIMEOUT_S || 300);
const CHROMIUM = process.env.CHROMIUM || "/usr/bin/chromium";

const started = Date.now();
const log = (msg) => console.log(`[console-e2e ${((Date.now() - started) / 1000).toFixed(1)}s] ${msg}`);
let failed = false;
function fail(msg) {
  failed = true;
  throw new Error(msg);
}
function check(cond, msg) {
  if (!cond) fail(msg);
}
const watchdog = setTimeout(() => {
  console.log(`FAIL: the console end-to-end run exceeded its ${BUDGET_S} s budget`);
  process.exit(1);
}, BUDGET_S * 1000);

const profile = mkdtempSync(join(tmpdir(), "occ-console-e2e-"));
if (SHOTS) mkdirSync(SHOTS, { recursive: true });

const context = await chromium.launchPersistentContext(profile, {
  executablePath: CHROMIUM,
  headless: true,
  viewport: { width: 1366, height: 768 },
  args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync"],
});
const page = context.pages()[0] || (await context.newPage());

// Console errors are collected by phase: none is allowed before the deliberate API error at the end.
let phase = "normal";
const consoleErrors = [];
page.on("console", (m) => {
  if (m.type() !== "error") return;
  // Asking for the last experiment before any was run is answered 404 ("no latency experiment has
  // been run yet"), which the Experiment tab shows in words; Chromium logs every 404 as an error.
  const url = (m.location() && m.location().url) || "";
  if (/status of 404/.test(m.text()) && url.endsWith("/api/v1/experiments/latency/last")) return;
  consoleErrors.push({ phase, text: `${m.text()} (${url})` });
});
page.on("pageerror", (e) => consoleErrors.push({ phase, text: `uncaught: ${e.message}` }));
// What the console says on its live socket, and the server's answers to its watch.
const wsSent = [];
const wsWatching = [];
page.on("websocket", (ws) => {
  ws.on("framesent", (f) => wsSent.push(String(f.payload)));
  ws.on("framereceived", (f) => {
    const text = String(f.payload);
    if (text.includes('"type":"watching"')) wsWatching.push(text);
  });
});

async function shot(name) {
  if (!SHOTS) return;
  await page.screenshot({ path: join(SHOTS, `${name}.png`) });
  log(`screenshot ${name}.png`);
}
const tab = (id) => page.click(`button[data-tab=${id}]`);
const view = (id) => page.click(`.view-tabs button[data-view=${id}]`);
const messages = () => page.locator("#messages").innerText();
async function noErrorMessages(step) {
  const text = await messages();
  const errors = await page.locator("#messages li.error").allInnerTexts();
  check(errors.length === 0, `${step}: the page showed errors: ${errors.join(" | ")}`);
  return text;
}

/** Sets both directions of the emulated link up or down through the API, as a test rig would. */
async function setLink(up) {
  const headers = { Authorization: `Bearer ${TOKEN}`, "Content-Type": "application/json" };
  const cfg = await (await fetch(`${BASE}/api/v1/link`, { headers })).json();
  for (const d of ["uplink", "downlink"]) cfg[d].up = up;
  if (!cfg.profile) delete cfg.profile;
  const res = await fetch(`${BASE}/api/v1/link`, { method: "PUT", headers, body: JSON.stringify(cfg) });
  check(res.ok, `PUT /api/v1/link up=${up}: ${res.status} ${await res.text()}`);
}

/** 6b. The link goes down while the skill runs: the top bar says so, with the age of the last
 * status, and the skill goes on (the loop below still waits for "succeeded"). */
async function linkOutage() {
  await setLink(false);
  const downAt = Date.now();
  await page.waitForFunction(() => /^link down [3-9] s - the vehicle continues on its own · last status [\d.]+ s old$/.test(document.querySelector("#alert-pill").textContent) && !document.querySelector("#alert-pill").hidden, null, { timeout: 10000 });
  const pill = await page.locator("#alert-pill").innerText();
  log(`link down for ${((Date.now() - downAt) / 1000).toFixed(1)} s: top bar shows "${pill}"`);
  await shot("console-link-down");
  await setLink(true);
  await page.waitForFunction(() => !/link down/.test(document.querySelector("#alert-pill").textContent) || document.querySelector("#alert-pill").hidden, null, { timeout: 15000 });
  log("link up again: the link-down notice is gone");
}

try {
  // 1. The page loads, with its data, without console errors.
  await page.goto(`${BASE}/?token=${encodeURIComponent(TOKEN)}`);
  await page.waitForFunction(() => document.body.dataset.ready, null, { timeout: 30000 });
  check((await page.evaluate(() => document.body.dataset.ready)) === "true", `not every initial request succeeded: ${await messages()}`);
  check(!page.url().includes("token="), "the token stays in the address bar");
  check((await page.evaluate(() => localStorage.getItem("occ-operator-token"))) === TOKEN, "the token from ?token= is not stored");
  // A single OCC shows no OCC pill (only one of a standby pair does: tests/tests/standby.rs).
  check(await page.locator("#occ-pill").isHidden(), "a single OCC shows the standby pair's OCC pill");
  log("page loaded");

  // 2. Live status updates appear: the vehicle time shown advances.
  await page.waitForFunction(() => document.querySelector("#ws-state").textContent === "live", null, { timeout: 15000 });
  await page.waitForFunction(() => /vehicle time/.test(document.querySelector("#status-table").innerText), null, { timeout: 30000 });
  const t1 = await page.evaluate(() => document.querySelector("#status-table").innerText.match(/vehicle time\s+([\d.]+)/)[1]);
  await page.waitForTimeout(1500);
  const t2 = await page.evaluate(() => document.querySelector("#status-table").innerText.match(/vehicle time\s+([\d.]+)/)[1]);
  check(Number(t2) > Number(t1), `status does not update live (vehicle time ${t1} then ${t2})`);
  check((await page.locator("#watch-pill").innerText()) === "operator", "the server did not accept the operator token on the socket");
  log(`live status: vehicle time ${t1} s -> ${t2} s`);
  // The console watches the vehicle it shows (the server then sends other vehicles' status once a
  // second and none of their video), and the server confirms it.
  const selected = await page.evaluate(() => document.querySelector("#vehicle-select").value);
  const watch = wsSent.map((t) => JSON.parse(t)).find((m) => m.type === "watch");
  check(watch && JSON.stringify(watch.vehicles) === JSON.stringify([selected]), `the console did not watch ${selected}: sent ${wsSent.slice(0, 3).join(" | ")}`);
  check(wsWatching.some((t) => JSON.parse(t).vehicles[0] === selected), `no "watching" answer for ${selected}`);
  log(`the console watches ${selected}`);
  await page.waitForTimeout(1000);
  await shot("console-3d");

  // 3. Link panel shows configuration and measurements.
  await tab("tab-link");
  await page.waitForFunction(() => /measured/.test(document.querySelector("#link-table").innerText), null, { timeout: 10000 });
  await page.waitForFunction(() => !/no measurements yet/.test(document.querySelector("#link-table").innerText), null, { timeout: 10000 });
  log(`link: ${(await page.locator("#link-table").innerText()).split("\n").slice(1, 3).join(" | ").replace(/\s+/g, " ")}`);
  await shot("console-link");

  // 4. Record a demonstration through the page: take control, start, fly a little with the keyboard
  // and the dead-man, stop; the new demonstration is listed.
  await tab("tab-fly");
  await page.fill("#operator-name", "e2e");
  await page.click("#take-control");
  await page.waitForFunction(() => /you control/.test(document.querySelector("#lease-pill").textContent), null, { timeout: 10000 });
  await page.click("[data-mode=teleoperation]");
  await page.waitForFunction(() => /teleoperation/.test(document.querySelector("#mode-pill").textContent), null, { timeout: 15000 });
  log("took control; the vehicle reports mode teleoperation");
  await tab("tab-teach");
  const demoName = `e2e-recording-${Date.now() % 100000}`;
  await page.fill("#record-name", demoName);
  await page.click("#record-start");
  await page.waitForFunction(() => /REC/.test(document.querySelector("#record-state").textContent), null, { timeout: 10000 });
  // Keys go to the page, not to a focused field or button.
  await page.evaluate(() => document.activeElement && document.activeElement.blur());
  const flownAt = Date.now();
  await page.keyboard.down(" ");
  await page.keyboard.down("w");
  await page.waitForTimeout(1200);
  await page.keyboard.up("w");
  await page.keyboard.down("d");
  await page.waitForTimeout(800);
  await page.keyboard.up("d");
  await page.keyboard.up(" ");
  await page.waitForTimeout(500);
  await shot("console-teach-recording");
  await page.click("#record-stop");
  await page.waitForFunction((name) => document.querySelector("#demo-table").innerText.includes(name), demoName, { timeout: 15000 });
  check(/recording stopped/.test(await messages()), "no confirmation of the stopped recording");
  const sent = await page.locator("#teleop-sent").innerText();
  await tab("tab-fly");

  // 4b. A gamepad (standard mapping), as the Gamepad API presents one to the page: RB held is the
  // dead-man, the sticks set the master position, A closes the gripper. Headless Chromium has no
  // gamepad device, so the page's navigator.getGamepads returns a synthetic one; everything after
  // that (polling, mapping, sending through the WebSocket, the vehicle's gripper) is the real path.
  const sentCount = async () => Number((await page.locator("#teleop-sent").innerText()).match(/\d+/)[0]);
  const before = await sentCount();
  await page.evaluate(() => {
    const buttons = Array.from({ length: 17 }, () => ({ pressed: false, touched: false, value: 0 }));
    window.__e2ePad = { id: "e2e pad (STANDARD GAMEPAD)", index: 0, connected: true, mapping: "standard", axes: [0.5, -0.6, 0, 0.4], buttons };
    navigator.getGamepads = () => (window.__e2ePad ? [window.__e2ePad] : []);
    buttons[5].pressed = true; buttons[5].value = 1;
    buttons[0].pressed = true; buttons[0].value = 1;
  });
  await page.waitForFunction(() => /e2e pad/.test(document.querySelector("#gamepad-state").textContent), null, { timeout: 5000 });
  await page.waitForFunction(() => {
    const t = document.querySelector("#master-readout").innerText;
    return /master x 6\.0 cm/.test(t) && /master y 5\.0 cm/.test(t) && /master z 2\.6 cm/.test(t) && /gripper close/.test(t);
  }, null, { timeout: 5000 });
  await page.waitForTimeout(1500);
  const during = await sentCount();
  check(during > before + 10, `the gamepad's dead-man sent no teleoperation (${before} -> ${during} messages)`);
  await page.waitForFunction(() => {
    const m = document.querySelector("#hud-text").innerText.match(/gripper (\d+)% open/);
    return m && Number(m[1]) < 90;
  }, null, { timeout: 15000 });
  log(`gamepad: sticks -> master 6.0 / 5.0 / 2.6 cm, RB dead-man sent ${during - before} messages, A closed the gripper`);
  await page.evaluate(() => {
    window.__e2ePad = null;
  });
  await page.waitForFunction(() => /no gamepad/.test(document.querySelector("#gamepad-state").textContent), null, { timeout: 5000 });

  // 4c. The predictive display (docs/console.md): over a link of 1 s each way, the dead-man and 's'
  // fly the arm back towards the vehicle; at once a translucent ghost leads the live (delayed)
  // arm, with its horizon and last disagreement under the HUD; when the input stops the ghost meets
  // the live arm. Then 'w' brings the master (and so the arm) back where it was for the next steps.
  {
    const headers = { Authorization: `Bearer ${TOKEN}`, "Content-Type": "application/json" };
    const saved = await (await fetch(`${BASE}/api/v1/link`, { headers })).json();
    const slow = JSON.parse(JSON.stringify(saved));
    for (const d of ["uplink", "downlink"]) {
      slow[d].delay_ms = 1000;
      slow[d].jitter_ms = 0;
    }
    let res = await fetch(`${BASE}/api/v1/link`, { method: "PUT", headers, body: JSON.stringify(slow) });
    check(res.ok, `PUT /api/v1/link (1 s delay): ${res.status} ${await res.text()}`);
    await page.waitForTimeout(2500);
    const vid = await page.evaluate(() => document.querySelector("#vehicle-select").value);
    const ghost = (id) => window.occConsole.view.ghostState(id);
    // The ghost of the flights before has gone (nothing is flown now).
    await page.waitForFunction((id) => window.occConsole.view.ghostState(id)?.visible !== true, vid, { timeout: 15000 });
    const masterX = async () => Number((await page.locator("#master-readout").innerText()).match(/master x (-?[\d.]+) cm/)[1]);
    const x0 = await masterX();
    await page.evaluate(() => document.activeElement && document.activeElement.blur());
    await page.keyboard.down(" ");
    await page.keyboard.down("s");
    await page.waitForFunction((id) => {
      const g = window.occConsole.view.ghostState(id);
      return g && g.visible && g.flying && g.gap_m > 0.03;
    }, vid, { timeout: 10000 });
    const lead = await page.evaluate(ghost, vid);
    const readout = await page.locator("#prediction-readout").innerText();
    check(/s ahead · last disagreement/.test(readout), `the prediction readout says ${JSON.stringify(readout)}`);
    check(lead.horizon_s >= 1.0, `the ghost reaches ${lead.horizon_s} s ahead over a 1 s link`);
    await page.keyboard.up("s");
    await page.waitForTimeout(300);
    await shot("console-fly-predictive");
    await page.keyboard.up(" ");
    await page.waitForFunction((id) => {
      const g = window.occConsole.view.ghostState(id);
      return g && !g.flying && g.gap_m !== null && g.gap_m < 0.01;
    }, vid, { timeout: 20000 });
    const met = await page.evaluate(ghost, vid);
    await page.keyboard.down(" ");
    await page.keyboard.down("w");
    await page.waitForFunction((x) => Number(document.querySelector("#master-readout").innerText.match(/master x (-?[\d.]+) cm/)[1]) >= x, x0, { timeout: 10000 });
    await page.keyboard.up("w");
    await page.keyboard.up(" ");
    log(`predictive display: ghost ${(lead.gap_m * 100).toFixed(1)} cm ahead of the live arm, horizon ${lead.horizon_s.toFixed(1)} s ("${readout}"); input stopped: it meets the live arm within ${(met.gap_m * 1000).toFixed(1)} mm (last disagreement ${met.disagreement_m === null ? "none" : (met.disagreement_m * 1000).toFixed(0) + " mm"})`);
    // Before the link is restored, the ghost of the flight back should have settled too; this
    // is not what the step checks (the lead and the meeting above are), so a ghost still flying
    // (the arm pressed against the panel never comes to rest) is said, not failed.
    await page.waitForFunction((id) => !window.occConsole.view.ghostState(id).flying, vid, { timeout: 20000 })
      .catch(() => log("the ghost of the flight back still reports flying after 20 s; going on"));
    res = await fetch(`${BASE}/api/v1/link`, { method: "PUT", headers, body: JSON.stringify(saved) });
    check(res.ok, `PUT /api/v1/link (restored): ${res.status} ${await res.text()}`);
    await page.waitForTimeout(2500);
  }

  await page.click("[data-mode=station_keeping]");
  await page.waitForFunction(() => /station_keeping/.test(document.querySelector("#mode-pill").textContent), null, { timeout: 15000 });
  await tab("tab-teach");
  log(`recorded ${demoName} (${sent})`);
  await noErrorMessages("recording");

  // 4c. Replay: the Replay tab lists the vehicle's telemetry recording (still being written), opens
  // it, seeks to just before the flying above and plays at 8x: the 3D view's vehicle moves (its arm
  // follows the keyboard and the gamepad again) and the slider advances; seeking back shows an
  // earlier vehicle time; every panel says REPLAY; Back to live returns to live.
  {
    const vehicle = await page.evaluate(() => document.querySelector("#vehicle-select").value);
    await tab("tab-replay");
    await page.waitForFunction((v) => [...document.querySelectorAll("#replay-select option")].some((o) => o.dataset.vehicle === v), vehicle, { timeout: 10000 });
    const id = await page.evaluate((v) => [...document.querySelectorAll("#replay-select option")].find((o) => o.dataset.vehicle === v).value, vehicle);
    check(id, `no recording of ${vehicle} listed`);
    await page.selectOption("#replay-select", id);
    await page.click("#replay-open");
    await page.waitForFunction(() => document.body.classList.contains("replaying") && window.occConsole.state.replay && window.occConsole.state.replay.status, null, { timeout: 10000 });
    check(await page.locator("#replay-banner").isVisible(), "no REPLAY banner over the 3D view");
    const info = await (await fetch(`${BASE}/api/v1/recordings/${encodeURIComponent(id)}`)).json();
    const flyAt = Math.max(0, flownAt / 1000 - info.start_unix_s - 1);
    check(flyAt < info.duration_s, `the recording (${info.duration_s} s) does not reach the flying (${flyAt.toFixed(1)} s in)`);
    // A seek is what a drag of the slider does: its value set, its input event fired.
    const seekTo = (t) => page.evaluate((t) => {
      const s = document.querySelector("#replay-slider");
      s.value = String(t);
      s.dispatchEvent(new Event("input"));
    }, t);
    const shownAt = (t) => page.waitForFunction((t) => {
      const r = window.occConsole.state.replay;
      return r && Math.abs(r.t - t) < 0.2 && r.statusT > t - 1.5 && r.statusT <= t + 0.1;
    }, t, { timeout: 10000 });
    await seekTo(flyAt);
    await shownAt(flyAt);
    const drawn = () => page.evaluate((v) => {
      const m = window.occConsole.view.vehicles.get(v);
      return { hull: m.group.position.toArray(), gripper: m.gripper.position.toArray() };
    }, vehicle);
    // Right after a seek the status table may not show the replayed status yet: wait until it does.
    const vehicleTime = async () => {
      await page.waitForFunction(() => /vehicle time\s*[\d.]+/.test(document.querySelector("#status-table").textContent), null, { timeout: 10000 });
      return Number((await page.locator("#status-table").textContent()).match(/vehicle time\s*([\d.]+)/)[1]);
    };
    const before = await drawn();
    const sliderBefore = Number(await page.locator("#replay-slider").inputValue());
    const timeBefore = await vehicleTime();
    await page.selectOption("#replay-speed", "8");
    await page.click("#replay-play");
    await page.waitForTimeout(2500);
    const after = await drawn();
    const sliderAfter = Number(await page.locator("#replay-slider").inputValue());
    await page.click("#replay-play");
    const timeAfter = await vehicleTime();
    const dist = (a, b) => Math.hypot(...a.map((c, i) => c - b[i]));
    check(sliderAfter > sliderBefore + 8, `the slider did not advance at 8x for 2.5 s: ${sliderBefore} -> ${sliderAfter} s`);
    check(timeAfter > timeBefore + 8, `the status shown did not follow the replay: vehicle time ${timeBefore} -> ${timeAfter} s`);
    const movedBy = Math.max(dist(after.gripper, before.gripper), dist(after.hull, before.hull));
    check(movedBy > 0.01, `the replayed vehicle did not move in the 3D view (${(movedBy * 1000).toFixed(1)} mm)`);
    const table = await page.locator("#status-table").innerText();
    check(/REPLAY/.test(table) && /REPLAY/.test(await page.locator("#hud-text").innerText()) && /REPLAY/.test(await page.locator("#video-caption").innerText()), `a panel is not marked REPLAY: ${table.slice(0, 120)}`);
    await shot("console-replay");
    const back = Math.max(1, flyAt - 20);
    await seekTo(back);
    await shownAt(back);
    // Earlier than where the playing stopped (the flying may have begun within the recording's
    // first seconds, so `back` is not always before where the playing started).
    await page.waitForFunction((t) => Number(document.querySelector("#status-table").textContent.match(/vehicle time\s*([\d.]+)/)[1]) < t, timeAfter, { timeout: 10000 });
    const timeBack = await vehicleTime();
    log(`replay of ${id}: played from ${flyAt.toFixed(1)} s at 8x, slider ${sliderBefore.toFixed(1)} -> ${sliderAfter.toFixed(1)} s, vehicle time ${timeBefore} -> ${timeAfter} s, the vehicle drawn moved ${(movedBy * 1000).toFixed(0)} mm; seek to ${back.toFixed(1)} s shows vehicle time ${timeBack} s`);
    await page.click("#replay-exit");
    await page.waitForFunction(() => !document.body.classList.contains("replaying") && document.querySelector("#replay-banner").hidden && !/REPLAY/.test(document.querySelector("#status-table").textContent), null, { timeout: 5000 });
    await page.waitForFunction((t) => Number(document.querySelector("#status-table").textContent.match(/vehicle time\s*([\d.]+)/)[1]) > t, timeAfter, { timeout: 10000 });
    log("back to live: the REPLAY marks are gone and the live vehicle time shows again");
    await noErrorMessages("replay");
  }

  // 5. Learn from the bundled demonstrations with both methods: plots and the error table appear.
  let sources = await page.$$eval("#demo-table tr[data-id]", (rows) => rows.map((r) => r.children[4].textContent.trim()));
  if (!sources.includes("bundled") && UPLOAD) {
    log(`no bundled demonstrations: uploading ${UPLOAD} through the page`);
    await page.setInputFiles("#demo-upload", UPLOAD);
    await page.waitForFunction(() => document.querySelectorAll("#demo-table tr[data-id]").length > 1, null, { timeout: 30000 });
    sources = await page.$$eval("#demo-table tr[data-id]", (rows) => rows.map((r) => r.children[4].textContent.trim()));
  }
  const learnFrom = sources.includes("bundled") ? "bundled" : "upload";
  check(sources.includes(learnFrom), `no demonstrations to learn from (sources: ${sources.join(", ")})`);
  await page.$$eval(
    "#demo-table tr[data-id]",
    (rows, src) => {
      for (const r of rows) {
        const box = r.querySelector(".demo-check");
        const want = r.children[4].textContent.trim() === src;
        if (box.checked !== want) box.click();
      }
    },
    learnFrom,
  );
  await tab("tab-learn");
  check(/(\d+) demonstration/.test(await page.locator("#learn-selection").innerText()), "the learn tab does not show the selection");
  await page.selectOption("#learn-method", "udmp");
  await page.check("#learn-compare");
  const learnStart = Date.now();
  await page.click("#learn-go");
  await page.waitForSelector("#learn-bar:not([hidden])", { timeout: 5000 }).catch(() => log("learning finished before its progress bar was seen"));
  await page.waitForSelector("#error-table", { timeout: 180000 });
  const learnSecs = (Date.now() - learnStart) / 1000;
  const table = await page.locator("#error-table").innerText();
  check(/UDMP/.test(table) && /DMP/.test(table.replace(/UDMP/g, "")), `error table lacks a method: ${table}`);
  const numbers = (table.match(/\d+\.\d{3}/g) || []).length;
  check(numbers >= 24, `error table has ${numbers} figures, want 2 methods x 2 statistics x 6 axes`);
  for (const id of ["plot-bic", "plot-band-position", "plot-band-orientation", "plot-repro-position", "plot-repro-orientation"]) {
    const lines = await page.locator(`#${id} svg polyline`).count();
    check(lines > 0, `plot ${id} has no curves`);
  }
  const meta = await page.locator("#learn-summary").innerText();
  check(/UDMP: K position \d+, K orientation \d+ \(8 EM runs pooled\)/.test(meta), `learn summary lacks UDMP's K and pooled runs: ${meta}`);
  log(`learned UDMP + DMP in ${learnSecs.toFixed(1)} s; error table:\n${table}`);
  await noErrorMessages("learning");
  await page.waitForTimeout(300);
  await shot("console-learn-plots");
  await page.locator("#error-table-section").scrollIntoViewIfNeeded();
  await shot("console-learn-table");

  // 5b. An outlier: one of the demonstrations learned from, detoured by 15 cm across its path
  // (y) over 30-60 % of the motion, is uploaded and learned with the others. Learn names it as an
  // outlier and the Teach list marks it; "Leave it out and learn again" learns without it, the
  // report names it as left out, and the GMR plot draws it red and dashed.
  {
    const headers = { Authorization: `Bearer ${TOKEN}`, "Content-Type": "application/json" };
    const list = await (await fetch(`${BASE}/api/v1/demonstrations`, { headers })).json();
    const base = list.find((d) => d.source === learnFrom);
    const tr = (await (await fetch(`${BASE}/api/v1/demonstrations/${encodeURIComponent(base.id)}`, { headers })).json()).trajectory;
    const n = tr.t.length;
    tr.position = tr.position.map((p, k) => {
      const u = k / (n - 1);
      const bump = u > 0.3 && u < 0.6 ? Math.sin((Math.PI * (u - 0.3)) / 0.3) ** 2 : 0;
      return [p[0], p[1] + 0.15 * bump, p[2]];
    });
    const up = await fetch(`${BASE}/api/v1/demonstrations`, { method: "POST", headers, body: JSON.stringify({ name: "detoured", demonstrations: [tr] }) });
    const upText = await up.text();
    check(up.status === 201, `uploading the detoured demonstration: HTTP ${up.status} ${upText}`);
    const detoured = JSON.parse(upText).ids[0];
    await tab("tab-teach");
    await page.click("#demo-refresh");
    const row = `#demo-table tr[data-id="${detoured}"]`;
    await page.waitForSelector(row, { timeout: 10000 });
    await page.check(`${row} .demo-check`);
    await tab("tab-learn");
    await page.uncheck("#learn-compare");
    await page.click("#learn-go");
    await page.waitForSelector(`.learn-outlier[data-id="${detoured}"]`, { timeout: 120000 });
    const said = await page.locator(`.learn-outlier[data-id="${detoured}"]`).innerText();
    check(/bends \d+ mm away from the other \d+ demonstrations' path/.test(said), `the outlier is not explained: ${said}`);
    const flagged = await page.$$eval(".learn-outlier", (ps) => ps.map((p) => p.dataset.id));
    check(flagged.length === 1, `Learn flags ${flagged.length} demonstrations, want only the detoured one: ${flagged.join(", ")}`);
    await tab("tab-teach");
    check((await page.locator(`${row}.outlier .outlier-mark`).count()) === 1, "the Teach list does not mark the outlier");
    await tab("tab-learn");
    await page.click(`.learn-outlier[data-id="${detoured}"] .outlier-toggle`);
    await page.waitForFunction((id) => /left out of this skill/.test(document.querySelector(`.learn-outlier[data-id="${id}"]`)?.textContent || ""), detoured, { timeout: 120000 });
    // The skill just learned, as Learn's result names it (written with the outlier's words).
    const learnedId = ((await page.locator("#learn-result p").first().innerText()).match(/skill-[0-9a-f]+/) || [])[0];
    check(learnedId, "Learn's result does not name the skill it learned");
    const last = { id: learnedId };
    const detail = await (await fetch(`${BASE}/api/v1/skills/${encodeURIComponent(last.id)}`, { headers })).json();
    const at = detail.demonstrations.indexOf(detoured);
    check(at >= 0 && JSON.stringify(detail.report.excluded) === JSON.stringify([at]), `the last skill does not leave the outlier out: excluded ${JSON.stringify(detail.report.excluded)}, outlier at ${at}`);
    check(detail.report.outliers.length === 1 && detail.report.outliers[0].index === at, `the last skill's report does not flag the outlier: ${JSON.stringify(detail.report.outliers)}`);
    await page.waitForSelector("#plot-band-position", { timeout: 30000 });
    const marked = await page.locator('#plot-band-position polyline[stroke="#ff5d5d"][stroke-dasharray="5 4"]').count();
    check(marked === 3, `the GMR plot draws ${marked} red dashed curves, want the outlier on each of x, y, z`);
    log(`outlier ${detoured} flagged (${said.slice(0, 160)}…), left out: skill ${last.id} excludes index ${at}`);
    await noErrorMessages("outlier");
    await shot("console-learn-outlier");
  }

  // 6. Act: target by clicking the valve in the 3D view, preview, execute; wait for "succeeded".
  await view("view3d");
  await tab("tab-act");
  await page.click("#camera-follow");
  await page.waitForTimeout(500);
  for (const id of ["tx", "ty", "tz"]) await page.fill(`#${id}`, "");
  const valve = await page.evaluate(() => window.occConsole.valveOnScreen());
  check(valve, "the page does not know where the valve is");
  const onCanvas = await page.evaluate(({ x, y }) => {
    const el = document.elementFromPoint(x, y);
    return el ? el.tagName : null;
  }, valve);
  check(onCanvas === "CANVAS", `the valve is not visible on the 3D canvas at (${valve.x.toFixed(0)}, ${valve.y.toFixed(0)}): ${onCanvas} is there`);
  await page.mouse.click(valve.x, valve.y);
  await page.waitForFunction(() => document.querySelector("#tx").value !== "", null, { timeout: 5000 });
  const target = await page.evaluate(() => ["tx", "ty", "tz"].map((k) => Number(document.querySelector(`#${k}`).value)));
  log(`clicked the valve at screen (${valve.x.toFixed(0)}, ${valve.y.toFixed(0)}): target ${target.join(", ")}`);
  check(/target set to valve-1 at .* on panel-1/.test(await messages()), "clicking the valve did not set the target (valve-1 on panel-1)");
  const listed = await page.evaluate(() => [...document.querySelectorAll("#target-valve-id option")].map((o) => o.value));
  check(listed.length >= 2 && listed[0] === "valve-1", `the Act tab does not list the site's valves: ${JSON.stringify(listed)}`);
  await page.click("#act-preview");
  await page.waitForFunction(() => /preview: \d+ samples/.test(document.querySelector("#messages").innerText), null, { timeout: 30000 });
  const planned = (await messages()).match(/preview: [^\n]*/)[0];
  check(/from where the vehicle is; the path keeps \d+ mm off the panels/.test(planned), `the preview does not say where from and how close to the panels: ${planned}`);
  log(planned);
  const execStart = Date.now();
  await page.click("#act-execute");
  await page.waitForFunction(() => document.querySelector("#command-id").textContent !== "none", null, { timeout: 15000 });
  let lastState = "";
  let shotRunning = false;
  for (;;) {
    const st = await page.locator("#command-state").innerText();
    if (st !== lastState) {
      log(`command state: ${st} (${((Date.now() - execStart) / 1000).toFixed(1)} s)`);
      lastState = st;
    }
    if (st === "running" && !shotRunning) {
      shotRunning = true;
      await shot("console-act-running");
      await linkOutage();
      // Supervised autonomy: Pause holds the skill (the command box says so once the vehicle's
      // paused progress is back), Resume lets it go on to its result.
      await page.click("#act-pause");
      await page.waitForFunction(() => document.querySelector("#command-state").textContent === "running (paused)", null, { timeout: 20000 });
      log(`paused (${((Date.now() - execStart) / 1000).toFixed(1)} s): the command box says "running (paused)"`);
      await page.waitForTimeout(1000);
      await page.click("#act-resume");
      await page.waitForFunction(() => document.querySelector("#command-state").textContent !== "running (paused)", null, { timeout: 20000 });
      log(`resumed (${((Date.now() - execStart) / 1000).toFixed(1)} s)`);
    }
    if (["succeeded", "failed", "aborted"].includes(st)) break;
    check(Date.now() - execStart < 150000, `the skill did not finish within 150 s (state ${st})`);
    await page.waitForTimeout(250);
  }
  const detail = await page.locator("#command-detail").innerText();
  check(lastState === "succeeded", `the skill ended ${lastState}: ${detail}`);
  log(`executed at the clicked valve: succeeded in ${((Date.now() - execStart) / 1000).toFixed(1)} s; ${detail}`);
  // The jaws hold the valve: the status table says so, with the clamp force and the bar's pull.
  const holding = /holding valve-1: [\d.]+ N clamp, the bar pulls [\d.]+ N/;
  await page.waitForFunction((re) => new RegExp(re).test(document.querySelector("#status-table").textContent), holding.source, { timeout: 10000 });
  const gripRow = (await page.evaluate(() => document.querySelector("#status-table").textContent)).match(/\d+% open, holding valve-1[^\n]*?mm along it/);
  log(`gripper: ${gripRow ? gripRow[0] : "?"}`);
  await page.waitForTimeout(500);
  await shot("console-act-succeeded");

  // 6a. A valve moved with the API (PUT /scene/valves/{id}) is drawn where it went: the server
  // pushes the site to the console, and the click target follows.
  {
    const headers = { Authorization: `Bearer ${TOKEN}`, "Content-Type": "application/json" };
    const site = await (await fetch(`${BASE}/api/v1/scene`)).json();
    const v3 = site.valves.find((v) => v.id === "valve-3");
    check(v3, `the site has no valve-3: ${JSON.stringify(site.valves.map((v) => v.id))}`);
    const moved = { position: [v3.position[0], v3.position[1] + 0.2, v3.position[2]], orientation: v3.orientation };
    const res = await fetch(`${BASE}/api/v1/scene/valves/valve-3`, { method: "PUT", headers, body: JSON.stringify(moved) });
    check(res.status === 200, `PUT /scene/valves/valve-3 answered ${res.status}: ${await res.text()}`);
    await page.waitForFunction((y) => {
      const v = (window.occConsole.state.scene.valves || []).find((x) => x.id === "valve-3");
      return v && Math.abs(v.position[1] - y) < 1e-9;
    }, moved.position[1], { timeout: 10000 });
    const off = await fetch(`${BASE}/api/v1/scene/valves/valve-3`, { method: "PUT", headers, body: JSON.stringify({ position: [20, 0, 95], orientation: [1, 0, 0, 0] }) });
    const said = await off.text();
    check(off.status === 422 && /not on the face of any/.test(said), `a valve moved into open water was not refused: ${off.status} ${said}`);
    log(`valve-3 moved 0.2 m across its panel: the console drew it there; open water refused (${off.status})`);
  }

  // 6b. The Experiment tab runs the quick preset (one seed per cell: 6 runs) on the server: its
  // progress shows at once, then the two figures (served by the server) and the table of 6 cells.
  await tab("tab-experiment");
  await page.selectOption("#exp-preset", "quick");
  await page.fill("#exp-seeds", "1");
  const expStart = Date.now();
  await page.click("#exp-start");
  await page.waitForFunction(() => /of 6 runs done/.test(document.querySelector("#exp-state").textContent), null, { timeout: 10000 });
  log(`experiment started: ${await page.locator("#exp-state").innerText()}`);
  await page.waitForFunction(() => document.body.dataset.experiment === "done", null, { timeout: 180000 });
  await page.waitForFunction(() => [...document.querySelectorAll("#exp-figures img")].filter((i) => i.complete && i.naturalWidth > 0).length === 2, null, { timeout: 10000 });
  const cells = await page.locator("#exp-table tr").count() - 1;
  check(cells === 6, `the experiment's table has ${cells} cells, want 6`);
  const expText = await page.locator("#exp-state").innerText();
  check(/6 cells/.test(expText), `the Experiment tab says ${expText}`);
  log(`experiment done in ${((Date.now() - expStart) / 1000).toFixed(1)} s: ${expText}; 2 figures shown`);
  await shot("console-experiment");

  // No console error so far.
  const early = consoleErrors.filter((e) => e.phase === "normal");
  check(early.length === 0, `console errors: ${early.map((e) => e.text).join(" | ")}`);
  await noErrorMessages("acting");

  // 7. An API error is shown to the operator in words: a wrong token cannot take control.
  phase = "deliberate-error";
  await page.fill("#token-input", "not-the-token");
  await page.click("#token-save");
  await tab("tab-fly");
  await page.click("#take-control");
  await page.waitForFunction(() => /failed \(401\)/.test(document.querySelector("#messages").innerText), null, { timeout: 10000 });
  const shown = (await page.locator("#messages li.error").allInnerTexts()).find((t) => /401/.test(t));
  check(/token/i.test(shown), `the 401 is shown without the server's words: ${shown}`);
  check(await page.locator(".toast.error").count() > 0, "the error was not shown as a toast");
  log(`API error shown: ${shown}`);
  await shot("console-api-error");
  const unexpected = consoleErrors.filter((e) => e.phase !== "normal" && !/status of 401/.test(e.text));
  check(unexpected.length === 0, `unexpected console errors: ${unexpected.map((e) => e.text).join(" | ")}`);

  // Put the real token back and release control, leaving the server as it was.
  await page.fill("#token-input", TOKEN);
  await page.click("#token-save");
  await page.click("#release-control");
  await page.waitForTimeout(300);

  // 8. A ROS 2 vehicle (its pose through rmw_zenoh) is drawn in the 3D view where it says it is,
  // listed watch only, and selecting it shows it without an error.
  if (ROS2) {
    phase = "ros2";
    await page.waitForFunction((id) => window.occConsole.view.vehicles?.has(id) && window.occConsole.state.vehicles.get(id)?.status?.kind === "ros2", ROS2, { timeout: 30000 });
    const drawnAt = await page.evaluate((id) => window.occConsole.view.vehicles.get(id).group.position.toArray(), ROS2);
    check(drawnAt.every((c, i) => Math.abs(c - ROS2_AT[i]) < 1e-6), `the ROS 2 vehicle is drawn at ${drawnAt}, not at ${ROS2_AT}`);
    // The deliberate error above stays in the list: only new ones count.
    const errorsBefore = (await page.locator("#messages li.error").allInnerTexts()).length;
    await page.evaluate((id) => document.querySelector(`#vehicle-table a[data-vid="${id}"]`).click(), ROS2);
    await page.waitForFunction(() => /ROS 2, watch only/.test(document.querySelector("#mode-pill").textContent), null, { timeout: 10000 });
    const row = await page.locator(`#vehicle-table tr:has(a[data-vid="${ROS2}"])`).innerText();
    check(/ROS 2 \(watch only\)/.test(row), `the vehicle list does not say ${ROS2} is ROS 2: ${row}`);
    const errorsAfter = await page.locator("#messages li.error").allInnerTexts();
    check(errorsAfter.length === errorsBefore, `a ROS 2 vehicle selected: the page showed errors: ${errorsAfter.slice(errorsBefore).join(" | ")}`);
    const ros2Errors = consoleErrors.filter((e) => e.phase === "ros2");
    check(ros2Errors.length === 0, `console errors with the ROS 2 vehicle: ${ros2Errors.map((e) => e.text).join(" | ")}`);
    await shot("console-ros2-vehicle");
    log(`ROS 2 vehicle ${ROS2} drawn at ${drawnAt}`);
  }
  console.log("PASS: console end-to-end");
} catch (e) {
  console.log(`FAIL: ${e.message}`);
  if (!failed) console.log(e.stack);
  failed = true;
  await shot("console-failure").catch(() => {});
} finally {
  await context.close().catch(() => {});
  rmSync(profile, { recursive: true, force: true });
  clearTimeout(watchdog);
}
process.exit(failed ? 1 : 0);
