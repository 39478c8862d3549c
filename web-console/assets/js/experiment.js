// The Experiment tab: the latency experiment (direct teleoperation against the learned skills across
// link delay, docs/experiment.md) started from the console. The server runs it in its fast harness,
// one at a time; the tab shows its progress with the rows of the cells done so far, then the two
// figures and the table of summary.json when it ends.

import { fmt, fmtBps } from "./geom.js";
import { api } from "./state.js";
import { $, action } from "./ui.js";

const PATH = "/experiments/latency";
let polling = false;

/** Wires the tab's buttons (loadExperiment reads what the server has). */
export function initExperiment() {
  action($("#exp-start"), async () => {
    const body = { preset: $("#exp-preset").value };
    const seeds = $("#exp-seeds").value.trim();
    if (seeds) body.seeds = Number(seeds);
    const started = await api.post(PATH, body);
    render({ rows: [], running: started.running, last_failure: null });
    poll();
  });
  $("button[data-tab='tab-experiment']").addEventListener("click", () => loadExperiment());
}

/** Reads the last result or the run in progress; polls while one runs. */
export async function loadExperiment() {
  let last;
  try {
    last = await api.get(`${PATH}/last`, { quiet: true });
  } catch (e) {
    if (e.status === 404) render(null);
    else $("#exp-state").textContent = `cannot read the experiment: ${e.message}`;
    return;
  }
  render(last);
  if (last.running) poll();
}

async function poll() {
  if (polling) return;
  polling = true;
  try {
    for (;;) {
      await new Promise((r) => setTimeout(r, 1000));
      const last = await api.get(`${PATH}/last`, { quiet: true }).catch(() => null);
      if (!last) continue;
      render(last);
      if (!last.running) break;
    }
  } finally {
    polling = false;
  }
}

/** `last`: GET /experiments/latency/last, or null when no experiment has been run. */
function render(last) {
  const running = last && last.running;
  const stateEl = $("#exp-state");
  const bar = $("#exp-bar");
  $("#exp-start").hidden = Boolean(running);
  if (!last) {
    stateEl.textContent = "No experiment has been run on this server yet.";
    bar.style.width = "0";
    $("#exp-figures").innerHTML = "";
    $("#exp-table").innerHTML = "";
    return;
  }
  document.body.dataset.experiment = running ? "running" : last.last_failure ? "failed" : "done";
  if (running) {
    const share = running.runs ? running.done / running.runs : 0;
    const left = running.done ? (running.elapsed_s * (running.runs - running.done)) / running.done : null;
    stateEl.textContent = [
      `${running.preset}, ${running.seeds} seed(s) per cell: ${running.done} of ${running.runs} runs done`,
      `${fmt(running.elapsed_s, 0)} s`,
      left === null ? null : `about ${fmt(left, 0)} s left`,
    ].filter(Boolean).join(" · ");
    bar.style.width = `${(100 * share).toFixed(1)}%`;
    $("#exp-figures").innerHTML = "";
    renderTable(running.rows, "Cells done so far (a cell's runs count its seeds done)");
    return;
  }
  bar.style.width = last.rows.length ? "100%" : "0";
  stateEl.textContent = last.last_failure
    ? `The last run (${last.last_failure.preset}) failed: ${last.last_failure.error}`
    : `The last result: ${last.rows.length} cells.`;
  if (last.rows.length) {
    // The figures as the server wrote them beside summary.json (no-cache: a new run shows at once).
    const stamp = Date.now();
    $("#exp-figures").innerHTML = ["success_vs_delay", "time_vs_delay"]
      .map((n) => `<img id="exp-${n}" class="figure" alt="${n.replaceAll("_", " ")}" src="/api/v1${PATH}/last/${n}.svg?v=${stamp}">`)
      .join("") + `<p><a href="/api/v1${PATH}/last/runs.csv" download="runs.csv">runs.csv</a> (every run)</p>`;
  } else {
    $("#exp-figures").innerHTML = "";
  }
  renderTable(last.rows, "summary.json");
}

function renderTable(rows, caption) {
  const body = rows.map((r) => {
    const mode = r.upload === "in task" ? `${r.mode}, first use` : r.mode;
    return `<tr><td>${mode}</td><td class="num">${r.delay_s}</td><td class="num">${fmtBps(r.bandwidth_bps)}</td>`
      + `<td class="num">${r.loss}</td><td>${r.current}</td><td class="num">${r.runs}</td>`
      + `<td class="num">${fmt(100 * r.success_rate, 0)} %</td>`
      + `<td class="num">${r.median_time_s === null ? "—" : fmt(r.median_time_s, 1)}</td>`
      + `<td class="num">${fmt(r.median_uplink_bytes, 0)}</td><td class="num">${fmt(1000 * r.median_final_error_m, 1)}</td></tr>`;
  });
  $("#exp-table").innerHTML = rows.length
    ? `<caption>${caption}</caption><tr><th>mode</th><th class="num">delay (s)</th><th class="num">downlink</th><th class="num">loss</th><th>current</th><th class="num">runs</th><th class="num">success</th><th class="num">median time (s)</th><th class="num">uplink (B)</th><th class="num">error (mm)</th></tr>${body.join("")}`
    : "";
}
