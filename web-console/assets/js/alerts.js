// Alerts: the Alerts list in Status (what the selected vehicle reports now, then alerts the server
// pushed in the last two minutes), the alert pill in the top bar, and the stale mark on the HUD.

import { notify } from "./api.js";
import { fmt } from "./geom.js";
import { state } from "./state.js";
import { currentStatus, statusAge } from "./status.js";
import { $ } from "./ui.js";

/** A pushed alert: kept (the last 50) and shown as a message. */
export function onAlert(msg) {
  state.alerts.unshift({ vehicle: msg.vehicle, level: msg.level, message: msg.message, at: Date.now() / 1000 });
  state.alerts.length = Math.min(state.alerts.length, 50);
  notify(msg.level === "error" ? "error" : "warning", `${msg.vehicle}: ${msg.message}`);
}

export function renderAlerts() {
  const s = currentStatus();
  const v = state.vehicles.get(state.selected);
  const age = statusAge(v);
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
}
