// The control lease and the vehicle's mode (Fly tab's first rows) and the lease pill in the top bar:
// take control, take over, release, request a mode.

import { notify } from "./api.js";
import { api, leaseFor, needToken, state } from "./state.js";
import { $, $$, action } from "./ui.js";
import { refreshVehicles } from "./vehicles.js";

export function initControl() {
  $("#operator-name").value = localStorage.getItem("occ-operator-name") || "operator";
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
}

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

/** Whether we hold the lease on the selected vehicle (only then does teleop fly). */
export function holdsLease() {
  return !!(state.lease && state.lease.vehicle === state.selected);
}

/** The lease pill: us, someone else, or nobody in control of the selected vehicle. */
export function renderLease() {
  const v = state.vehicles.get(state.selected);
  const lease = $("#lease-pill");
  const controller = v ? v.controller : null;
  const mine = holdsLease();
  lease.textContent = mine ? `you control ${state.selected}` : controller ? `controlled by ${controller}` : "nobody in control";
  lease.className = `pill ${mine ? "ok" : controller ? "warn" : ""}`;
}
