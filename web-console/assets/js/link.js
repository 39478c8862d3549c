// The Link tab and the top bar's profile selector: the emulated link's settings and measurements,
// loading a profile, a custom link, and how old the status shown is.

import { notify } from "./api.js";
import { fmt, fmtBps } from "./geom.js";
import { api, needToken, state } from "./state.js";
import { statusAge } from "./status.js";
import { $, action } from "./ui.js";

export function initLink() {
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
}

export async function loadLink() {
  try {
    state.link = await api.get("/link", { quiet: true });
  } catch (err) {
    // An OCC that joined a ground network (one of a standby pair) runs no link emulator: the link
    // is real and not ours to set. Said in the panel; the profile controls are disabled.
    if (err.status !== 409) {
      notify("error", err.message);
      throw err;
    }
    $("#link-table").innerHTML = `<tr><td class="muted">${err.detail}</td></tr>`;
    for (const el of [$("#profile-select"), $("#profile-apply"), $("#link-apply")]) el.disabled = true;
    return;
  }
  fillLinkForm();
  renderLink();
}

/** Pushed once a second: the measurements, and the settings when they changed. */
export function onLinkMessage(msg) {
  state.linkStats = msg.stats;
  if (msg.config) state.link = msg.config;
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

/** The line under the link table: how old the selected vehicle's status is, and why. */
export function renderStatusAge() {
  const age = statusAge(state.vehicles.get(state.selected));
  const sAge = $("#status-age");
  sAge.textContent = age ? `Status shown is ${fmt(age.total, 2)} s old: ${fmt(age.down, 2)} s measured downlink delay + ${fmt(age.atOcc, 2)} s since it reached the OCC.` : "No status received yet.";
}
