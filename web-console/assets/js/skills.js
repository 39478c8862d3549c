// The Learn tab: learning skills from the ticked demonstrations (one or both methods), what the report
// says about the set (warnings, outliers to leave out), the Skills list (which also fills Act's skill choice), and showing a skill's figures in Learning plots.

import { notify } from "./api.js";
import { fmt } from "./geom.js";
import { renderDemos } from "./demos.js";
import { renderLearning } from "./learnview.js";
import { api, demoTrajectory, needToken, state } from "./state.js";
import { showView } from "./tabs.js";
import { $, $$, action } from "./ui.js";
import { view } from "./view.js";

export function initSkills() {
  action($("#learn-go"), learn);
}

/** The line at the top of Learn: what Teach's ticks will be learned from. */
export function renderLearnSelection() {
  const n = state.checkedDemos.size;
  const out = [...state.checkedDemos].filter((id) => state.leftOut.has(id)).length;
  $("#learn-selection").textContent = n
    ? `${n - out} demonstration(s) ticked in Teach will be learned from${out ? ` (${out} more ticked but left out)` : ""}.`
    : "Tick demonstrations in the Teach tab to learn from them.";
}

export async function loadSkills() {
  const list = await api.get("/skills");
  state.skills = Array.isArray(list) ? list : [];
  renderSkills();
}

function renderSkills() {
  const rows = state.skills.map((s) => `<tr data-id="${s.id}"><td>${s.name}</td><td>${s.method}</td><td class="num">${(s.demonstrations || []).length - (s.excluded || []).length}${(s.excluded || []).length ? ` <span class="muted">(${s.excluded.length} left out)</span>` : ""}</td>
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
export async function showSkills(ids) {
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

/**
 * What the report says about the set, in words: its warnings, and each outlier with a button that
 * leaves it out (or brings it back) and learns again. The outliers also mark the Teach list.
 */
function renderJudgement(ids, report) {
  const outliers = report.outliers || [];
  state.outliers = new Map(outliers.map((o) => [ids[o.index], o]));
  renderDemos();
  const host = $("#learn-result");
  for (const w of report.warnings || []) {
    const p = document.createElement("p");
    p.className = "learn-warning";
    p.textContent = `⚠ ${w}`;
    host.append(p);
  }
  for (const o of outliers) {
    const id = ids[o.index];
    const name = state.demos.find((d) => d.id === id)?.name ?? id;
    const out = state.leftOut.has(id);
    const p = document.createElement("p");
    p.className = "learn-outlier";
    p.dataset.id = id;
    p.textContent = `⚠ outlier: demonstration ${o.index} (${name}) ${o.reason}${out ? " — left out of this skill." : "."} `;
    const b = document.createElement("button");
    b.className = "outlier-toggle";
    b.textContent = out ? "Include it and learn again" : "Leave it out and learn again";
    action(b, async () => {
      if (out) state.leftOut.delete(id);
      else state.leftOut.add(id);
      renderDemos();
      await learn();
    });
    p.append(b);
    host.append(p);
  }
}

/** The Learn button: learns the chosen method (and the other one with compare), then shows them. */
async function learn() {
  if (!needToken()) return;
  const ids = state.demos.map((d) => d.id).filter((id) => state.checkedDemos.has(id));
  if (ids.length === 0) {
    notify("error", "pick at least one demonstration in the Teach tab before learning");
    return;
  }
  // Left-out demonstrations are sent too, by index in `exclude`: the report still judges them, so
  // the Teach list keeps saying why they were left out.
  const exclude = ids.map((id, i) => (state.leftOut.has(id) ? i : -1)).filter((i) => i >= 0);
  if (exclude.length === ids.length) {
    notify("error", "every ticked demonstration is left out: include one (Teach) before learning");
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
    progress.textContent = `learning ${methods.join(" + ")} from ${ids.length - exclude.length} demonstration(s)… ${((performance.now() - started) / 1000).toFixed(1)} s`;
  }, 100);
  const learned = [];
  try {
    for (const m of methods) {
      const body = { name: methods.length > 1 && m !== method ? `${name}-${m}` : name, demonstrations: ids, method: m };
      if (Object.keys(params).length) body.params = params;
      if (exclude.length) body.exclude = exclude;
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
  renderJudgement(ids, learned[0].report);
  const judged = learned[0].report;
  const flags = [
    ...(judged.warnings?.length ? [`${judged.warnings.length} warning(s)`] : []),
    ...(judged.outliers?.length ? [`${judged.outliers.length} outlier(s)`] : []),
  ];
  notify(flags.length ? "warning" : "ok", `learned ${learned.length} skill(s) in ${secs} s${flags.length ? `: ${flags.join(", ")}, read them in Learn` : ""}`);
  await loadSkills();
  $("#act-skill").value = learned[0].id;
  await showSkills(learned.map((l) => l.id));
}
