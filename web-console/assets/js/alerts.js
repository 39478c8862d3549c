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
  // Alerts about the server itself (its journal, its recordings) name no vehicle.
  notify(msg.level === "error" ? "error" : "warning", `${msg.vehicle || "server"}: ${msg.message}`);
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
  // Stale: nothing new from the vehicle for 2 s at the OCC. A vehicle whose liveliness stays is
  // still there: the link is down, and the vehicle goes on with what it was doing (a skill runs
  // to its end, teleoperation falls back to holding station after its dead-man time); the command's
  // result arrives with the first status after the link returns.
  const stale = age && age.atOcc > 2;
  const pill = $("#alert-pill");
  const lost = v && !v.alive;
  pill.hidden = active.length === 0 && !lost && !stale;
  pill.textContent = lost
    ? "vehicle lost"
    : stale
      ? `link down ${fmt(age.atOcc, 0)} s - the vehicle continues on its own · last status ${fmt(age.total, 1)} s old`
      : active.length
        ? `⚠ ${active[0]}${active.length > 1 ? ` (+${active.length - 1})` : ""}`
        : "";
  pill.className = "pill err";
  $("#hud").classList.toggle("stale", !!stale);
}
