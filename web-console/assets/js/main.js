// The console page: wires the API, the live socket, the 3D view, the instruments and the panels.
// State lives in one object; views are redrawn from it. Every API failure reaches the operator in
// words (api.js notifies; the Messages list keeps them).

import { Api, Live, loadToken, notify, onNotify, saveToken } from "./api.js";
import { baseInWorld, compose, deg, fmt, fmtBps, fmtVec, inverse, qnormalize, rpy } from "./geom.js";
import { drawAttitude, ThrustBars } from "./hud.js";
import { renderLearning } from "./learnview.js";
import { SceneView } from "./scene3d.js";
import { Teleop, WORKSPACE } from "./teleop.js";

const $ = (sel) => document.querySelector(sel);
const $$ = (sel) => [...document.querySelectorAll(sel)];

const state = {
  token: loadToken(),
  watchOnly: true,
  serverOffset: 0, // server clock - client clock, seconds (from the hello message)
  vehicles: new Map(), // id -> {id, alive, controller, status, receivedAt (client s), received_s}
  selected: null,
  scene: null,
  link: null, // {uplink, downlink, profile}
  linkStats: null,
  demos: [],
  checkedDemos: new Set(),
  demoCache: new Map(), // id -> trajectory
  skills: [],
  lease: null, // {vehicle, lease, operator}
  recording: null, // {vehicle, started}
  target: null,
  command: null,
  commands: new Map(),
  alerts: [], // {vehicle, level, message, at}
  video: null,
};

let api = new Api(state.token);

// ---------- messages ----------
onNotify((level, text) => {
  const li = document.createElement("li");
  li.className = level;
  const time = document.createElement("time");
  time.textContent = new Date().toLocaleTimeString();
  li.append(time, text);
  const list = $("#messages");
  list.prepend(li);
  while (list.children.length > 200) list.lastChild.remove();
  const toast = document.createElement("div");
  toast.className = `toast ${level}`;
  toast.textContent = text;
  $("#toasts").append(toast);
  setTimeout(() => toast.remove(), level === "error" ? 9000 : 4000);
});
$("#messages-clear").onclick = () => {
  $("#messages").innerHTML = "";
};
window.addEventListener("error", (e) => notify("error", `console bug: ${e.message}`));
window.addEventListener("unhandledrejection", (e) => {
  // ApiErrors were already shown; anything else is a bug in the page and is shown too.
  if (!(e.reason && e.reason.constructor && e.reason.constructor.name === "ApiError")) {
    notify("error", `console bug: ${e.reason && e.reason.message ? e.reason.message : e.reason}`);
  }
  e.preventDefault();
});

/** Runs an async action from a button: disables it meanwhile; errors were shown by the API layer. */
function action(button, fn) {
  button.addEventListener("click", async (e) => {
    e.preventDefault();
    if (button.disabled) return;
    button.disabled = true;
    try {
      await fn();
    } catch (err) {
      if (!(err && err.constructor && err.constructor.name === "ApiError")) notify("error", err.message || String(err));
    } finally {
      button.disabled = false;
      refreshButtons();
    }
  });
}

/** Our lease on the selected vehicle, to name in requests (the server then says if it was taken over). */
function leaseFor(vehicleId) {
  return state.lease && state.lease.vehicle === vehicleId ? { lease: state.lease.lease } : {};
}

function needToken() {
  if (!state.token) {
    notify("warning", "enter the operator token (top right) first: without it the console only watches");
    return false;
  }
  return true;
}

// ---------- tabs ----------
for (const b of $$(".tabs button")) {
  b.onclick = () => {
    $$(".tabs button").forEach((x) => x.classList.toggle("active", x === b));
    $$(".tab").forEach((t) => t.classList.toggle("active", t.id === b.dataset.tab));
  };
}
function showView(name) {
  $$(".view-tabs button").forEach((x) => x.classList.toggle("active", x.dataset.view === name));
  $$(".view").forEach((v) => v.classList.toggle("active", v.id === name));
  $("#view-hint").hidden = name !== "view3d";
}
for (const b of $$(".view-tabs button")) b.onclick = () => showView(b.dataset.view);

// ---------- 3D ----------
/** The 3D view; without WebGL the rest of the console still works and the view says why it is empty. */
function createView() {
  const handlers = {
    onValvePicked: (valve) => {
      setTarget(valve);
      notify("info", `target set to the valve at ${fmtVec(valve.position)}`);
    },
    onVehiclePicked: (id) => selectVehicle(id),
  };
  try {
    return new SceneView($("#three-host"), handlers);
  } catch (e) {
    $("#three-host").innerHTML = `<p class="hint" style="padding:300px 20px 0;text-align:center">The 3D view needs WebGL, which this browser refused (${e.message}). Everything else works; use "Use the valve" in Act to target.</p>`;
    notify("warning", "3D view unavailable: WebGL is off in this browser");
    const nothing = () => {};
    return new Proxy({}, { get: (_, name) => (name === "screenOf" ? () => null : nothing) });
  }
}
const view = createView();
// Without a GPU the view renders less often and at a lower resolution so that teleoperation keeps
// its rate (framebudget.js); the operator is told, since a 3 fps view is otherwise a mystery.
setInterval(() => {
  const rate = view.renderRate ? view.renderRate() : null;
  const note = $("#view-rate");
  note.hidden = !(rate && rate.throttled) || $("#view-hint").hidden;
  if (rate && rate.throttled) {
    note.textContent = `· 3D ${rate.fps} fps, ${Math.round(rate.scale * 100)}% res.`;
    note.title = "No fast graphics here: the 3D view draws less often and at a lower resolution so that teleoperation keeps its 25 Hz";
  }
}, 1000);
for (const box of $$("#layers input[data-layer]")) box.onchange = () => view.setLayer(box.dataset.layer, box.checked);
$("#camera-follow").onclick = () => view.followVehicle();
const thrust = new ThrustBars($("#thrust-bars"));

// ---------- token ----------
$("#token-input").value = state.token;
function tokenChanged(token) {
  state.token = token;
  saveToken(token);
  api = new Api(token);
  live.reconnect(token);
}
$("#token-form").addEventListener("submit", (e) => {
  e.preventDefault();
  tokenChanged($("#token-input").value.trim());
  notify("info", state.token ? "operator token saved in this browser" : "operator token removed: watching only");
});

// ---------- live socket ----------
function onLive(msg) {
  switch (msg.type) {
    case "hello":
      state.serverOffset = msg.server_time_s - Date.now() / 1000;
      state.watchOnly = !!msg.watch_only;
      $("#watch-pill").textContent = state.watchOnly ? "watch only" : "operator";
      $("#watch-pill").className = `pill ${state.watchOnly ? "warn" : "ok"}`;
      if (state.token && state.watchOnly) notify("warning", "the server did not accept the operator token: watching only");
      refreshVehicles();
      break;
    case "status": {
      const v = vehicle(msg.vehicle);
      v.status = msg.status;
      v.alive = true;
      v.receivedAt = Date.now() / 1000;
      v.received_s = msg.received_s;
      if (!state.selected) selectVehicle(msg.vehicle);
      view.updateVehicle(msg.vehicle, msg.status);
      break;
    }
    case "video":
      if (msg.vehicle === state.selected) {
        $("#video").src = `data:image/${msg.format};base64,${msg.data}`;
        $("#video").hidden = false;
        $("#video-none").hidden = true;
        state.video = { at: Date.now() / 1000, width: msg.width, height: msg.height, format: msg.format };
      }
      break;
    case "link":
      state.linkStats = msg.stats;
      if (msg.config) state.link = msg.config;
      renderLink();
      break;
    case "command":
      onCommand(msg.command);
      break;
    case "vehicle": {
      const v = vehicle(msg.vehicle);
      v.alive = !!msg.alive;
      if (!msg.alive) notify("error", `${msg.vehicle}: liveliness lost`);
      renderVehicleTable();
      break;
    }
    case "alert":
      state.alerts.unshift({ vehicle: msg.vehicle, level: msg.level, message: msg.message, at: Date.now() / 1000 });
      state.alerts.length = Math.min(state.alerts.length, 50);
      notify(msg.level === "error" ? "error" : "warning", `${msg.vehicle}: ${msg.message}`);
      break;
    case "error":
      notify("error", `server: ${msg.message}`);
      break;
    default:
      break;
  }
}
const live = new Live(state.token, onLive, (s) => {
  const pill = $("#ws-state");
  pill.textContent = { open: "live", closed: "disconnected: retrying", connecting: "connecting…" }[s];
  pill.className = `pill ${s === "open" ? "ok" : s === "closed" ? "err" : "warn"}`;
});
live.connect();

// ---------- vehicles ----------
function vehicle(id) {
  let v = state.vehicles.get(id);
  if (!v) {
    v = { id, alive: true, controller: null, status: null };
    state.vehicles.set(id, v);
    renderVehicleSelect();
  }
  return v;
}

function selectVehicle(id) {
  state.selected = id;
  view.select(id);
  $("#vehicle-select").value = id;
  teleop.vehicle = id;
  renderStatus();
}

function renderVehicleSelect() {
  const sel = $("#vehicle-select");
  const ids = [...state.vehicles.keys()].sort();
  sel.innerHTML = ids.map((id) => `<option value="${id}">${id}</option>`).join("") || "<option value=''>no vehicle</option>";
  if (state.selected) sel.value = state.selected;
}
$("#vehicle-select").onchange = (e) => selectVehicle(e.target.value);

async function refreshVehicles() {
  const list = await api.get("/vehicles", { quiet: true }).catch(() => null);
  if (!Array.isArray(list)) return;
  const seen = new Set();
  for (const item of list) {
    seen.add(item.id);
    const v = vehicle(item.id);
    v.alive = item.alive;
    v.controller = item.controller;
    v.last_seen_s = item.last_seen_s;
    // A recording started earlier (another tab, before a reload) can still be stopped here.
    if (item.recording && !state.recording) {
      state.recording = { vehicle: item.id, name: "recording in progress", started: Date.now() };
      renderRecording();
    } else if (item.recording === false && state.recording && state.recording.vehicle === item.id && Date.now() - state.recording.started > 5000) {
      state.recording = null;
      renderRecording();
    }
    if (item.status && !v.status) {
      v.status = item.status;
      view.updateVehicle(item.id, item.status);
    }
  }
  for (const id of [...state.vehicles.keys()]) {
    if (!seen.has(id)) {
      state.vehicles.delete(id);
      view.removeVehicle(id);
    }
  }
  renderVehicleSelect();
  if (!state.selected && list.length) selectVehicle(list[0].id);
  renderVehicleTable();
}
setInterval(refreshVehicles, 2000);

function renderVehicleTable() {
  const rows = [...state.vehicles.values()].map((v) => `<tr><td><a href="#" data-vid="${v.id}">${v.id}</a></td><td>${v.alive ? "alive" : "<span style='color:var(--err)'>lost</span>"}</td><td>${v.status ? v.status.mode : "—"}</td><td>${v.controller ?? "nobody"}</td></tr>`);
  $("#vehicle-table").innerHTML = `<tr><th>vehicle</th><th>liveliness</th><th>mode</th><th>controlled by</th></tr>${rows.join("")}`;
  for (const a of $$("#vehicle-table a[data-vid]")) {
    a.onclick = (e) => {
      e.preventDefault();
      selectVehicle(a.dataset.vid);
    };
  }
}

// ---------- status & HUD (redrawn at 10 Hz from the latest status) ----------
function currentStatus() {
  const v = state.vehicles.get(state.selected);
  return v && v.status ? v.status : null;
}

function statusAge(v) {
  if (!v || !v.receivedAt) return null;
  const now = Date.now() / 1000;
  // Time since the status reached the OCC, on the server's clock, plus the measured downlink delay it
  // spent on its way there.
  const atOcc = Number.isFinite(v.received_s) ? now + state.serverOffset - v.received_s : now - v.receivedAt;
  const down = state.linkStats && state.linkStats.downlink && state.linkStats.downlink.delay_ms ? state.linkStats.downlink.delay_ms.p50 / 1000 : 0;
  return { atOcc: Math.max(0, atOcc), total: Math.max(0, atOcc) + (down || 0), down };
}

function renderStatus() {
  const s = currentStatus();
  const v = state.vehicles.get(state.selected);
  const angles = s ? (s.rpy && s.rpy.length === 3 ? s.rpy : rpy(s.pose.orientation)) : [NaN, NaN, NaN];
  drawAttitude($("#attitude"), angles[0], angles[1], angles[2]);
  const age = statusAge(v);
  const modePill = $("#mode-pill");
  modePill.textContent = s ? `mode ${s.mode}` : "mode —";
  modePill.className = `pill ${s ? (s.mode === "hold" ? "warn" : "ok") : ""}`;
  const depth = s ? (Number.isFinite(s.depth_m) ? s.depth_m : s.pose.position[2]) : NaN;
  const speed = s && s.current ? Math.hypot(...s.current) : NaN;
  $("#hud-text").innerHTML = s
    ? [
        `<b>${state.selected}</b> · ${s.mode}`,
        `depth   ${fmt(depth, 2)} m`,
        `heading ${fmt((deg(angles[2]) + 360) % 360, 1)}°`,
        `roll ${fmt(deg(angles[0]), 1)}° pitch ${fmt(deg(angles[1]), 1)}°`,
        `gripper ${s.gripper ? `${fmt(100 * s.gripper.opening, 0)}% open${s.gripper.grasped ? " · GRASPED" : ""}` : "—"}`,
        `current ${fmt(speed, 2)} m/s`,
        `status age ${age ? fmt(age.total, 2) : "—"} s`,
      ].join("<br>")
    : "no status yet";
  if (s) thrust.update(s.thrust_n);

  const rows = s
    ? [
        ["vehicle", `${state.selected} (${v.alive ? "alive" : "LOST"})`],
        ["mode", s.mode],
        ["vehicle time", `${fmt(s.t, 2)} s · seq ${s.seq ?? "—"}`],
        ["status age", age ? `${fmt(age.total, 2)} s (${fmt(age.down, 2)} s downlink + ${fmt(age.atOcc, 2)} s since it reached the OCC)` : "—"],
        ["position (world)", `${fmtVec(s.pose.position, 2)} m`],
        ["depth", `${fmt(depth, 2)} m`],
        ["roll / pitch / yaw", `${fmt(deg(angles[0]), 1)}° / ${fmt(deg(angles[1]), 1)}° / ${fmt(deg(angles[2]), 1)}°`],
        ["velocity u v w", s.velocity ? `${fmtVec(s.velocity.slice(0, 3), 3)} m/s` : "—"],
        ["ee (world)", `${fmtVec(s.ee.position, 3)} m · q ${fmtVec(s.ee.orientation, 3)}`],
        ["ee (arm base)", s.ee_base ? `${fmtVec(s.ee_base.position, 3)} m · q ${fmtVec(s.ee_base.orientation, 3)}` : "—"],
        ["joints", s.joints && s.joints.length ? `${fmtVec(s.joints.map(deg), 1)}°` : "—"],
        ["gripper", s.gripper ? `${fmt(100 * s.gripper.opening, 0)}% open, ${s.gripper.grasped ? "grasping the valve" : "not grasping"}` : "—"],
        ["thrust", s.thrust_n && s.thrust_n.length ? `${fmtVec(s.thrust_n, 0)} N` : "—"],
        ["current", s.current ? `${fmtVec(s.current, 3)} m/s` : "—"],
      ]
    : [["vehicle", state.selected ? `${state.selected}: no status yet` : "no vehicle seen yet"]];
  $("#status-table").innerHTML = rows.map(([k, val]) => `<tr><td>${k}</td><td>${val}</td></tr>`).join("");

  // Alerts: the ones the vehicle reports now, then recent pushed alerts.
  const active = s && Array.isArray(s.alerts) ? s.alerts : [];
  const pushed = state.alerts.filter((a) => a.vehicle === state.selected && Date.now() / 1000 - a.at < 120);
  const items = [...active.map((m) => `<li class="error">${m} <span class="muted">(active)</span></li>`), ...pushed.map((a) => `<li class="${a.level}">${a.message} <span class="muted">(${new Date(a.at * 1000).toLocaleTimeString()})</span></li>`)];
  $("#alert-list").innerHTML = items.join("") || "<li class='muted'>none</li>";
  // Stale: nothing new from the vehicle for 2 s at the OCC (the link may be down).
  const stale = age && age.atOcc > 2;
  const pill = $("#alert-pill");
  const lost = v && !v.alive;
  pill.hidden = active.length === 0 && !lost && !stale;
  pill.textContent = lost
    ? "vehicle lost"
    : active.length
      ? `⚠ ${active[0]}${active.length > 1 ? ` (+${active.length - 1})` : ""}`
      : stale
        ? `no status for ${fmt(age.atOcc, 0)} s`
        : "";
  pill.className = "pill err";
  $("#hud").classList.toggle("stale", !!stale);

  const lease = $("#lease-pill");
  const controller = v ? v.controller : null;
  const mine = state.lease && state.lease.vehicle === state.selected;
  lease.textContent = mine ? `you control ${state.selected}` : controller ? `controlled by ${controller}` : "nobody in control";
  lease.className = `pill ${mine ? "ok" : controller ? "warn" : ""}`;

  if (state.video) {
    const ago = Date.now() / 1000 - state.video.at;
    $("#video-caption").textContent = `video ${state.video.width}x${state.video.height} ${state.video.format}, ${fmt(ago, 1)} s ago`;
  }
  const sAge = $("#status-age");
  sAge.textContent = age ? `Status shown is ${fmt(age.total, 2)} s old: ${fmt(age.down, 2)} s measured downlink delay + ${fmt(age.atOcc, 2)} s since it reached the OCC.` : "No status received yet.";
}
setInterval(renderStatus, 100);

// ---------- link ----------
async function loadLink() {
  state.link = await api.get("/link");
  fillLinkForm();
  renderLink();
}

function fillLinkForm() {
  if (!state.link) return;
  const f = $("#link-form");
  for (const [dir, key] of [["up", "uplink"], ["down", "downlink"]]) {
    for (const k of ["delay_ms", "jitter_ms", "bandwidth_bps", "loss"]) f.elements[`${dir}_${k}`].value = state.link[key][k];
  }
  if (state.link.profile) $("#profile-select").value = state.link.profile;
}

function renderLink() {
  const cfg = state.link;
  const st = state.linkStats;
  if (!cfg) return;
  const dirRow = (key) => {
    const c = cfg[key] || {};
    const s = st ? st[key] : null;
    const d = s && s.delay_ms ? s.delay_ms : null;
    const lossMeasured = s && s.messages + s.dropped > 0 ? s.dropped / (s.messages + s.dropped) : null;
    const use = s ? s.bandwidth_in_use_bps : null;
    const frac = use != null && c.bandwidth_bps > 0 ? Math.min(1, use / c.bandwidth_bps) : 0;
    return `<tr><td><b>${key}</b></td>
      <td class="num">${fmt(c.delay_ms, 0)} ± ${fmt(c.jitter_ms, 0)}</td>
      <td class="num">${d ? `${fmt(d.p50, 0)} / ${fmt(d.p99, 0)}` : "—"}</td>
      <td class="num">${fmtBps(use)} of ${fmtBps(c.bandwidth_bps)}<div class="progress"><div style="width:${(100 * frac).toFixed(1)}%"></div></div></td>
      <td class="num">${s ? `${s.queue_depth} msg` : "—"}</td>
      <td class="num">${fmt(100 * c.loss, 1)}% / ${lossMeasured == null ? "—" : `${fmt(100 * lossMeasured, 1)}%`}</td></tr>`;
  };
  $("#link-table").innerHTML = `<tr><th></th><th class="num">delay set (ms)</th><th class="num">measured p50/p99</th><th class="num">bandwidth in use</th><th class="num">queue</th><th class="num">loss set / seen</th></tr>${dirRow("uplink")}${dirRow("downlink")}
    <tr><td colspan="6" class="muted">profile: <b>${cfg.profile ?? "custom"}</b>${st ? ` · uplink ${st.uplink.messages} msgs, ${st.uplink.dropped} dropped · downlink ${st.downlink.messages} msgs, ${st.downlink.dropped} dropped` : " · no measurements yet"}</td></tr>`;
}

action($("#profile-apply"), async () => {
  if (!needToken()) return;
  const profile = $("#profile-select").value;
  state.link = await api.put("/link", { profile });
  fillLinkForm();
  renderLink();
  notify("ok", `link profile ${profile} loaded`);
});

action($("#link-apply"), async () => {
  if (!needToken()) return;
  const f = $("#link-form").elements;
  const dir = (p) => ({
    delay_ms: Number(f[`${p}_delay_ms`].value),
    jitter_ms: Number(f[`${p}_jitter_ms`].value),
    bandwidth_bps: Number(f[`${p}_bandwidth_bps`].value),
    loss: Number(f[`${p}_loss`].value),
  });
  state.link = await api.put("/link", { uplink: { ...state.link.uplink, ...dir("up") }, downlink: { ...state.link.downlink, ...dir("down") } });
  fillLinkForm();
  renderLink();
  notify("ok", "custom link settings applied");
});
$("#link-form").addEventListener("submit", (e) => e.preventDefault());
action($("#link-reload"), loadLink);

// ---------- fly ----------
const teleop = new Teleop({
  send: (msg) => live.send({ ...msg, ...leaseFor(msg.vehicle) }),
  onChange: () => renderFly(),
  canFly: () => !!(state.lease && state.lease.vehicle === state.selected),
});
$("#operator-name").value = localStorage.getItem("occ-operator-name") || "operator";

async function takeControl(takeover) {
  if (!needToken() || !state.selected) return;
  const operator = $("#operator-name").value.trim() || "operator";
  localStorage.setItem("occ-operator-name", operator);
  try {
    const res = await api.post(`/vehicles/${state.selected}/control`, takeover ? { operator, takeover: true } : { operator });
    state.lease = { vehicle: state.selected, lease: res.lease, operator: res.operator };
    $("#takeover").hidden = true;
    notify("ok", `you control ${state.selected} now`);
    refreshVehicles();
  } catch (e) {
    if (e.status === 409) $("#takeover").hidden = false;
    throw e;
  }
}
action($("#take-control"), () => takeControl(false));
action($("#takeover"), () => takeControl(true));
action($("#release-control"), async () => {
  if (!needToken() || !state.selected) return;
  await api.del(`/vehicles/${state.selected}/control`);
  state.lease = null;
  notify("info", `released control of ${state.selected}`);
  refreshVehicles();
});
for (const b of $$("[data-mode]")) {
  action(b, async () => {
    if (!needToken() || !state.selected) return;
    await api.put(`/vehicles/${state.selected}/mode`, { mode: b.dataset.mode, ...leaseFor(state.selected) });
    notify("info", `mode ${b.dataset.mode} requested for ${state.selected} (takes effect after the uplink delay)`);
  });
}
for (const r of $$("input[name=teleop-target]")) r.onchange = () => teleop.setTarget(r.value);

const dm = $("#deadman");
dm.addEventListener("pointerdown", (e) => {
  dm.setPointerCapture(e.pointerId);
  teleop.setPointerDeadman(true);
});
for (const ev of ["pointerup", "pointercancel", "lostpointercapture"]) dm.addEventListener(ev, () => teleop.setPointerDeadman(false));

const pad = $("#master-pad");
function padMove(e) {
  const r = pad.getBoundingClientRect();
  const fx = (e.clientX - r.left) / r.width - 0.5; // right = +y (starboard)
  const fy = 0.5 - (e.clientY - r.top) / r.height; // up = +x (forward)
  teleop.setMaster(fy * WORKSPACE[0], fx * WORKSPACE[1], teleop.master[2]);
}
pad.addEventListener("pointerdown", (e) => {
  pad.setPointerCapture(e.pointerId);
  padMove(e);
});
pad.addEventListener("pointermove", (e) => {
  if (e.buttons) padMove(e);
});
$("#master-z").oninput = (e) => teleop.setMaster(teleop.master[0], teleop.master[1], Number(e.target.value));
$("#master-centre").onclick = () => teleop.centre();
$("#gripper-open").onclick = () => teleop.setGripper("open");
$("#gripper-close").onclick = () => teleop.setGripper("close");

function renderFly() {
  const on = teleop.engaged;
  const flying = on && teleop.canFly();
  dm.className = `deadman ${flying ? "on" : "off"}`;
  dm.textContent = flying
    ? `DEAD-MAN HELD · flying the ${teleop.target}`
    : on
      ? "DEAD-MAN HELD but you do not hold the control lease: take control first"
      : "DEAD-MAN RELEASED · vehicle holds (hold Space, this button, or RB)";
  const [x, y, z] = teleop.master;
  $("#master-dot").style.left = `${50 + (y / WORKSPACE[1]) * 100}%`;
  $("#master-dot").style.top = `${50 - (x / WORKSPACE[0]) * 100}%`;
  $("#master-z").value = z;
  $("#master-readout").innerHTML = `master x ${fmt(x * 100, 1)} cm<br>master y ${fmt(y * 100, 1)} cm<br>master z ${fmt(z * 100, 1)} cm<br>gripper ${teleop.gripper ?? "unchanged"}<br>target ${teleop.target}`;
  $(`input[name=teleop-target][value=${teleop.target}]`).checked = true;
  $("#gamepad-state").textContent = teleop.gamepadName ? `gamepad: ${teleop.gamepadName.slice(0, 28)}` : "no gamepad";
  $("#teleop-sent").textContent = `${teleop.sent} teleop messages sent`;
}
renderFly();

// ---------- teach ----------
async function loadDemos() {
  const list = await api.get("/demonstrations");
  const first = !state.demosLoaded;
  state.demosLoaded = true;
  state.demos = Array.isArray(list) ? list : [];
  // On first load every demonstration is ticked, so the 3D view and Learn start from the whole set.
  if (first && state.checkedDemos.size === 0) state.demos.forEach((d) => state.checkedDemos.add(d.id));
  const ids = new Set(state.demos.map((d) => d.id));
  for (const id of [...state.checkedDemos]) if (!ids.has(id)) state.checkedDemos.delete(id);
  renderDemos();
  await drawCheckedDemos();
}

async function demoTrajectory(id) {
  if (!state.demoCache.has(id)) {
    const d = await api.get(`/demonstrations/${encodeURIComponent(id)}`);
    state.demoCache.set(id, d.trajectory);
  }
  return state.demoCache.get(id);
}

async function drawCheckedDemos() {
  const ids = [...state.checkedDemos];
  const demos = [];
  for (const id of ids) demos.push({ id, trajectory: await demoTrajectory(id) });
  view.setDemos(demos);
}

function renderDemos() {
  const rows = state.demos.map((d) => `<tr data-id="${d.id}">
      <td><input type="checkbox" class="demo-check" ${state.checkedDemos.has(d.id) ? "checked" : ""}></td>
      <td>${d.name ?? d.id}</td><td class="num">${d.samples ?? "—"}</td><td class="num">${fmt(d.duration_s, 1)} s</td><td>${d.source ?? ""}</td>
      <td><button class="demo-replay" title="Replay in the 3D view">▶</button>
          <a href="/api/v1/demonstrations/${encodeURIComponent(d.id)}/export?format=json" download title="Download as JSON">⬇</a>
          <button class="demo-delete danger" title="Delete">✕</button></td></tr>`);
  $("#demo-table").innerHTML = `<tr><th></th><th>name</th><th class="num">samples</th><th class="num">duration</th><th>source</th><th></th></tr>${rows.join("") || "<tr><td colspan='6' class='muted'>no demonstrations yet</td></tr>"}`;
  for (const tr of $$("#demo-table tr[data-id]")) {
    const id = tr.dataset.id;
    tr.querySelector(".demo-check").onchange = async (e) => {
      if (e.target.checked) state.checkedDemos.add(id);
      else state.checkedDemos.delete(id);
      renderLearnSelection();
      await drawCheckedDemos().catch(() => {});
    };
    action(tr.querySelector(".demo-replay"), async () => {
      const traj = await demoTrajectory(id);
      showView("view3d");
      notify("info", `replaying ${id} in the 3D view (${fmt(traj.t[traj.t.length - 1] - traj.t[0], 1)} s)`);
      await view.replay(traj);
    });
    action(tr.querySelector(".demo-delete"), async () => {
      if (!needToken()) return;
      if (!window.confirm(`Delete demonstration ${id}? This cannot be undone.`)) return;
      await api.del(`/demonstrations/${encodeURIComponent(id)}`);
      state.checkedDemos.delete(id);
      state.demoCache.delete(id);
      notify("info", `demonstration ${id} deleted`);
      await loadDemos();
    });
  }
  renderLearnSelection();
}

action($("#demo-refresh"), loadDemos);
action($("#demo-select-all"), async () => {
  const all = state.demos.every((d) => state.checkedDemos.has(d.id));
  state.checkedDemos = all ? new Set() : new Set(state.demos.map((d) => d.id));
  renderDemos();
  await drawCheckedDemos();
});

$("#demo-upload").onchange = async (e) => {
  const file = e.target.files[0];
  e.target.value = "";
  if (!file || !needToken()) return;
  notify("info", `uploading ${file.name} (${(file.size / 1024).toFixed(0)} KiB)…`);
  try {
    const isJson = file.name.endsWith(".json") || file.type === "application/json";
    const res = isJson ? await api.post("/demonstrations", JSON.parse(await file.text())) : await api.request("POST", "/demonstrations", await file.arrayBuffer(), { contentType: "application/x-mcap" });
    notify("ok", `uploaded ${file.name}: ${res.ids.length} demonstration(s)`);
    await loadDemos();
  } catch (err) {
    if (err instanceof SyntaxError) notify("error", `${file.name} is not valid JSON: ${err.message}`);
  }
};

let recordTimer = null;
action($("#record-start"), async () => {
  if (!needToken() || !state.selected) return;
  const name = $("#record-name").value.trim() || `demo-${new Date().toISOString().slice(11, 19)}`;
  const res = await api.post(`/vehicles/${state.selected}/recording/start`, { name });
  state.recording = { vehicle: state.selected, id: res.recording_id, name, started: Date.now() };
  recordTimer = setInterval(renderRecording, 200);
  renderRecording();
  notify("info", `recording ${name} from ${state.selected}: fly the demonstration, then press Stop`);
});
action($("#record-stop"), async () => {
  if (!state.recording) return;
  const res = await api.post(`/vehicles/${state.recording.vehicle}/recording/stop`);
  const ids = res && res.ids ? res.ids : [];
  notify("ok", `recording stopped: demonstration ${ids.join(", ")} stored`);
  state.recording = null;
  clearInterval(recordTimer);
  renderRecording();
  for (const id of ids) state.checkedDemos.add(id);
  await loadDemos();
});
function renderRecording() {
  const r = state.recording;
  $("#record-start").disabled = !!r;
  $("#record-stop").disabled = !r;
  $("#record-state").innerHTML = r ? `<span style="color:var(--err)">● REC</span> ${r.name} ${fmt((Date.now() - r.started) / 1000, 1)} s` : "";
}

// ---------- learn ----------
function renderLearnSelection() {
  const n = state.checkedDemos.size;
  $("#learn-selection").textContent = n ? `${n} demonstration(s) ticked in Teach will be learned from.` : "Tick demonstrations in the Teach tab to learn from them.";
}

async function loadSkills() {
  const list = await api.get("/skills");
  state.skills = Array.isArray(list) ? list : [];
  renderSkills();
}

function renderSkills() {
  const rows = state.skills.map((s) => `<tr data-id="${s.id}"><td>${s.name}</td><td>${s.method}</td><td class="num">${(s.demonstrations || []).length}</td>
      <td><button class="skill-show">plots</button> <button class="skill-delete danger">✕</button></td></tr>`);
  $("#skill-table").innerHTML = `<tr><th>name</th><th>method</th><th class="num">demos</th><th></th></tr>${rows.join("") || "<tr><td colspan='4' class='muted'>no skills yet</td></tr>"}`;
  for (const tr of $$("#skill-table tr[data-id]")) {
    const id = tr.dataset.id;
    action(tr.querySelector(".skill-show"), () => showSkills([id]));
    action(tr.querySelector(".skill-delete"), async () => {
      if (!needToken()) return;
      if (!window.confirm(`Delete skill ${id}?`)) return;
      await api.del(`/skills/${encodeURIComponent(id)}`);
      notify("info", `skill ${id} deleted`);
      await loadSkills();
    });
  }
  const sel = $("#act-skill");
  const keep = sel.value;
  sel.innerHTML = state.skills.map((s) => `<option value="${s.id}">${s.name} (${s.method})</option>`).join("") || "<option value=''>learn a skill first</option>";
  if (state.skills.some((s) => s.id === keep)) sel.value = keep;
}

/** Fetches skill details and their demonstrations, and draws the learning figures and the 3D band. */
async function showSkills(ids) {
  const skills = {};
  let demoIds = [];
  for (const id of ids) {
    const detail = await api.get(`/skills/${encodeURIComponent(id)}`);
    skills[detail.method] = detail;
    demoIds = detail.demonstrations || demoIds;
  }
  const demos = [];
  for (const id of demoIds) demos.push({ id, trajectory: await demoTrajectory(id) });
  $("#plots-empty").hidden = true;
  renderLearning($("#plots-content"), demos, skills);
  const withBand = skills.udmp || Object.values(skills).find((s) => s.band);
  view.setBand(withBand ? withBand.band : null);
  showView("plots");
}

action($("#learn-go"), async () => {
  if (!needToken()) return;
  const ids = state.demos.map((d) => d.id).filter((id) => state.checkedDemos.has(id));
  if (ids.length === 0) {
    notify("error", "pick at least one demonstration in the Teach tab before learning");
    return;
  }
  const method = $("#learn-method").value;
  const methods = $("#learn-compare").checked ? [method, method === "udmp" ? "dmp" : "udmp"] : [method];
  const params = {};
  const kmax = $("#learn-kmax").value;
  const basis = $("#learn-basis").value;
  if (kmax !== "") params.kmax = Number(kmax);
  if (basis !== "") params.basis = Number(basis);
  const name = $("#skill-name").value.trim() || "skill";
  const bar = $("#learn-bar");
  const progress = $("#learn-progress");
  const started = performance.now();
  bar.hidden = false;
  const tick = setInterval(() => {
    progress.textContent = `learning ${methods.join(" + ")} from ${ids.length} demonstration(s)… ${((performance.now() - started) / 1000).toFixed(1)} s`;
  }, 100);
  const learned = [];
  try {
    for (const m of methods) {
      const body = { name: methods.length > 1 && m !== method ? `${name}-${m}` : name, demonstrations: ids, method: m };
      if (Object.keys(params).length) body.params = params;
      const res = await api.post("/skills", body);
      learned.push({ method: m, id: res.id, report: res.report });
    }
  } catch (e) {
    clearInterval(tick);
    progress.textContent = `learning ${learned.length ? `${methods[learned.length]} ` : ""}failed after ${((performance.now() - started) / 1000).toFixed(1)} s: ${e.detail || e.message}`;
    if (learned.length) await loadSkills();
    throw e;
  } finally {
    clearInterval(tick);
    bar.hidden = true;
  }
  const secs = ((performance.now() - started) / 1000).toFixed(1);
  progress.textContent = `learned ${learned.map((l) => `${l.method} → ${l.id}`).join(", ")} in ${secs} s`;
  $("#learn-result").innerHTML = learned
    .map((l) => {
      const e = l.report && l.report.reproduction_vs_typical ? l.report.reproduction_vs_typical.rmse : null;
      return `<p><b>${l.method.toUpperCase()}</b> ${l.id}: K ${l.report.k_position}/${l.report.k_orientation}${e ? `, RMSE vs typical x ${fmt(e.x * 1000, 2)} y ${fmt(e.y * 1000, 2)} z ${fmt(e.z * 1000, 2)} mm` : ""}</p>`;
    })
    .join("");
  notify("ok", `learned ${learned.length} skill(s) in ${secs} s`);
  await loadSkills();
  $("#act-skill").value = learned[0].id;
  await showSkills(learned.map((l) => l.id));
});

// ---------- act ----------
function setTarget(pose) {
  state.target = pose;
  const [x, y, z] = pose.position;
  const [w, qx, qy, qz] = pose.orientation;
  Object.entries({ tx: x, ty: y, tz: z, tqw: w, tqx: qx, tqy: qy, tqz: qz }).forEach(([k, v]) => {
    $(`#${k}`).value = Number(v).toFixed(4);
  });
  view.setTarget(pose);
}

/** The typed target, checked: finite numbers and a non-zero quaternion (normalised here). */
function readTarget() {
  const vals = ["tx", "ty", "tz", "tqw", "tqx", "tqy", "tqz"].map((k) => Number($(`#${k}`).value));
  const raw = ["tx", "ty", "tz", "tqw", "tqx", "tqy", "tqz"].map((k) => $(`#${k}`).value);
  if (raw.some((r) => r.trim() === "") || vals.some((v) => !Number.isFinite(v))) throw new Error("the target pose needs seven numbers: position x y z and orientation w x y z");
  let q;
  try {
    q = qnormalize(vals.slice(3));
  } catch {
    throw new Error("the target orientation is a zero quaternion");
  }
  const pose = { position: vals.slice(0, 3), orientation: q };
  view.setTarget(pose);
  return pose;
}

$("#target-valve").onclick = () => {
  if (state.scene) setTarget(state.scene.valve);
  else notify("error", "the scene (valve pose) is not loaded yet");
};

action($("#act-preview"), async () => {
  const skill = $("#act-skill").value;
  if (!skill) throw new Error("learn a skill first (Learn tab)");
  const target = readTarget();
  const base = baseInWorld(currentStatus());
  if (!base) throw new Error("no vehicle status yet: the preview needs the arm base pose");
  // Skills live in the manipulator base frame: the goal is the world target seen from the base now.
  const goal = compose(inverse(base), target);
  const traj = await api.post(`/skills/${encodeURIComponent(skill)}/generalize`, { goal });
  view.setPreview(traj);
  showView("view3d");
  notify("info", `preview: ${traj.t.length} samples over ${fmt(traj.t[traj.t.length - 1] - traj.t[0], 1)} s, drawn in orange (from the arm base as it is now)`);
});

action($("#act-execute"), async () => {
  if (!needToken() || !state.selected) return;
  const skill = $("#act-skill").value;
  if (!skill) throw new Error("learn a skill first (Learn tab)");
  const target = readTarget();
  view.clearFlown();
  const res = await api.post(`/vehicles/${state.selected}/execute`, { skill, target, ...leaseFor(state.selected) });
  state.command = res.command_id;
  onCommand({ command_id: res.command_id, vehicle: state.selected, skill, state: "sent", progress: 0, sent_at_s: null });
  notify("info", `command ${res.command_id} sent to ${state.selected}: one short message across the link`);
  pollCommand(res.command_id);
});

action($("#act-abort"), async () => {
  if (!needToken() || !state.selected) return;
  const res = await api.post(`/vehicles/${state.selected}/abort`);
  notify("warning", `abort sent to ${state.selected}${res && res.command_id ? ` (command ${res.command_id})` : ""}`);
});

const FINAL = new Set(["succeeded", "failed", "aborted"]);

/** Pushed command updates arrive on the socket; polling covers a socket that is down or late. */
async function pollCommand(id) {
  while (state.command === id) {
    await new Promise((r) => setTimeout(r, 1000));
    const c = state.commands.get(id);
    if (c && FINAL.has(c.state)) return;
    try {
      onCommand(await api.get(`/commands/${encodeURIComponent(id)}`, { quiet: true }));
    } catch (e) {
      notify("warning", `cannot read the command's state: ${e.message}`);
    }
  }
}

function onCommand(c) {
  if (!c || !c.command_id) return;
  const prev = state.commands.get(c.command_id);
  state.commands.set(c.command_id, { ...prev, ...c });
  if (c.command_id === state.command) {
    const merged = state.commands.get(c.command_id);
    $("#command-id").textContent = merged.command_id;
    const stateEl = $("#command-state");
    stateEl.textContent = merged.state;
    stateEl.className = `state ${merged.state}`;
    $("#command-bar").style.width = `${(100 * Math.max(0, Math.min(1, merged.progress ?? 0))).toFixed(1)}%`;
    const fe = merged.final_error;
    $("#command-detail").textContent = [
      `progress ${fmt(100 * (merged.progress ?? 0), 0)}%`,
      fe ? `final error ${fmt(fe.position_m * 1000, 1)} mm, ${fmt(deg(fe.orientation_rad), 2)}°` : null,
      merged.reason ? `reason: ${merged.reason}` : null,
      Number.isFinite(merged.updated_at_s) && Number.isFinite(merged.sent_at_s) ? `${fmt(merged.updated_at_s - merged.sent_at_s, 1)} s since sent` : null,
    ].filter(Boolean).join(" · ");
    if (prev && prev.state !== merged.state && FINAL.has(merged.state)) {
      notify(merged.state === "succeeded" ? "ok" : "error", `command ${merged.command_id} ${merged.state}${merged.reason ? `: ${merged.reason}` : ""}`);
    }
  }
  renderCommands();
}

function renderCommands() {
  const rows = [...state.commands.values()].slice(-8).reverse().map((c) => `<tr><td class="mono">${c.command_id}</td><td>${c.vehicle ?? ""}</td><td>${c.skill ?? ""}</td><td class="state ${c.state}">${c.state}</td><td class="num">${fmt(100 * (c.progress ?? 0), 0)}%</td></tr>`);
  $("#command-table").innerHTML = `<tr><th>command</th><th>vehicle</th><th>skill</th><th>state</th><th class="num">progress</th></tr>${rows.join("")}`;
}

// ---------- start ----------
function refreshButtons() {
  renderRecording();
}

async function start() {
  const results = await Promise.allSettled([
    api.get("/scene").then((s) => {
      state.scene = s;
      view.setScene(s);
      if (!state.target) setTarget(s.valve);
    }),
    loadLink(),
    loadDemos(),
    loadSkills(),
    refreshVehicles(),
    api.get("/commands", { quiet: true }).then((list) => {
      if (Array.isArray(list)) list.slice(0, 8).reverse().forEach((c) => state.commands.set(c.command_id, c));
      renderCommands();
    }).catch(() => {}),
  ]);
  // Failures were shown by the API layer; the page stays usable for what did load.
  if (results.every((r) => r.status === "fulfilled")) document.body.dataset.ready = "true";
  else document.body.dataset.ready = "partial";
}
renderRecording();
start();

// For the end-to-end test and for operators' own scripts: where the valve is on screen right now.
window.occConsole = {
  valveOnScreen: () => (state.scene ? view.screenOf(state.scene.valve.position) : null),
  state,
  view,
  showSkills,
};
