// The learning figures, after the paper: BIC curves; the GMM-GMR band over the demonstrations
// (Figures 6-7); the reproductions of both methods against the demonstrations, with their errors from
// the typical trajectory (Figures 10-11); and the error table (Table 3). Orientation is shown as roll,
// pitch and yaw (ZYX) of the unit quaternions.

import { interp, rpy, unwrap } from "./geom.js";
import { legend, linePlot } from "./plots.js";

const C = { demo: "#8a9bb0", outlier: "#ff5d5d", band: "#3fa7ff", typical: "#1b5fd1", udmp: "#ff9f1c", dmp: "#e14fd8" };
const AXES = ["x", "y", "z"];
const ANGLES = ["roll", "pitch", "yaw"];

function section(title, id) {
  const div = document.createElement("section");
  div.className = "plot-section";
  if (id) div.id = id;
  const h = document.createElement("h2");
  h.textContent = title;
  div.append(h);
  return div;
}

function row(plots, cls = "") {
  const div = document.createElement("div");
  div.className = `plot-row ${cls}`;
  div.append(...plots);
  return div;
}

function rpySeries(quats) {
  const angles = quats.map(rpy);
  return [0, 1, 2].map((i) => unwrap(angles.map((a) => a[i])));
}

/** Each demonstration's time scaled onto [t0, t1], the common time base the band is computed on. */
function scaledTime(t, t0, t1) {
  const a = t[0];
  const span = t[t.length - 1] - a || 1;
  return t.map((x) => t0 + ((x - a) / span) * (t1 - t0));
}

/** +-2 sigma around the mean; sigma per axis from the band's variances. */
function bandFor(band, key, axis) {
  const mean = band[`${key}_mean`];
  const variance = band[`${key}_var`];
  if (!mean || !variance) return null;
  if (key === "position") {
    const m = mean.map((p) => p[axis]);
    const s = variance.map((v) => 2 * Math.sqrt(Math.max(0, v[axis])));
    return { mean: m, lo: m.map((v, i) => v - s[i]), hi: m.map((v, i) => v + s[i]) };
  }
  // Orientation variance is per tangent-space axis when it has three entries; with four (quaternion
  // components), a small rotation of angle a about an axis moves the vector part by a/2, so sigma of
  // the angle is about twice sigma of the component.
  const angles = rpySeries(mean)[axis];
  const s = variance.map((v) => 2 * Math.sqrt(Math.max(0, v.length === 4 ? 4 * v[axis + 1] : v[axis])));
  return { mean: angles, lo: angles.map((v, i) => v - s[i]), hi: angles.map((v, i) => v + s[i]) };
}

/**
 * Renders every figure into host. demos: [{id, name, trajectory}]; skills: {udmp?: detail, dmp?: detail}
 * where detail is GET /skills/{id}.
 */
export function renderLearning(host, demos, skills) {
  host.innerHTML = "";
  const methods = ["udmp", "dmp"].filter((m) => skills[m]);
  const withBand = skills.udmp && skills.udmp.band ? skills.udmp : methods.map((m) => skills[m]).find((s) => s.band);
  const band = withBand ? withBand.band : null;
  const t0 = band ? band.t[0] : 0;
  const t1 = band ? band.t[band.t.length - 1] : 1;
  const demoT = demos.map((d) => (band ? scaledTime(d.trajectory.t, t0, t1) : d.trajectory.t));
  const demoRpy = demos.map((d) => rpySeries(d.trajectory.orientation));
  // The report's outliers (red) and left-out demonstrations (dashed), by index into `demos`.
  const judged = (skills.udmp || skills[methods[0]] || {}).report || {};
  const outlierAt = new Set((judged.outliers || []).map((o) => o.index));
  const leftOutAt = new Set(judged.excluded || []);
  const demoStyle = (i, opacity) => ({
    color: outlierAt.has(i) ? C.outlier : C.demo,
    width: outlierAt.has(i) ? 1.5 : 1,
    opacity,
    ...(leftOutAt.has(i) ? { dash: "5 4" } : {}),
  });
  const judgedLegend = [
    ...(outlierAt.size ? [{ label: "outlier (report)", color: C.outlier }] : []),
    ...(leftOutAt.size ? [{ label: "dashed: left out", color: C.demo }] : []),
  ];

  // BIC.
  const bic = section("Model selection: BIC against the number of Gaussian components", "plot-bic");
  const bicPlots = [
    ["bic_position", "k_position", "position"],
    ["bic_orientation", "k_orientation", "orientation"],
  ].map(([key, kkey, what]) => {
    const series = [];
    const markers = [];
    for (const m of methods) {
      const rep = skills[m].report || {};
      const pts = rep[key] || [];
      if (!pts.length) continue;
      series.push({ x: pts.map((p) => p[0]), y: pts.map((p) => p[1]), color: C[m] });
      const chosen = pts.find((p) => p[0] === rep[kkey]);
      if (chosen) markers.push({ x: chosen[0], y: chosen[1], color: C[m], label: `K=${chosen[0]}` });
    }
    return linePlot({ title: `BIC, ${what}`, xlabel: "K", series, markers, width: 420, height: 190 });
  });
  bic.append(legend(methods.map((m) => ({ label: m === "udmp" ? "UDMP: GMM over [t, pose]" : "DMP [12]: GMM over (s, f(s))", color: C[m] }))), row(bicPlots, "two"));
  host.append(bic);

  if (band) {
    const lg = [
      { label: "demonstrations (time-normalised)", color: C.demo },
      { label: "GMR typical trajectory", color: C.typical },
      { label: "± 2σ", color: C.band, band: true },
      ...judgedLegend,
    ];
    const fig6 = section("GMM-GMR over the demonstrations: position (paper Fig. 6)", "plot-band-position");
    fig6.append(legend(lg), row(AXES.map((name, axis) => {
      const b = bandFor(band, "position", axis);
      return linePlot({
        title: `${name} (m)`, xlabel: "t (s)",
        bands: [{ x: band.t, lo: b.lo, hi: b.hi, color: C.band }],
        series: [
          ...demos.map((d, i) => ({ x: demoT[i], y: d.trajectory.position.map((p) => p[axis]), ...demoStyle(i, 0.8) })),
          { x: band.t, y: b.mean, color: C.typical, width: 2 },
        ],
      });
    })));
    host.append(fig6);
    if (band.orientation_mean) {
      const fig7 = section("GMM-GMR over the demonstrations: orientation (paper Fig. 7)", "plot-band-orientation");
      fig7.append(legend(lg), row(ANGLES.map((name, axis) => {
        const b = bandFor(band, "orientation", axis);
        return linePlot({
          title: `${name} (rad)`, xlabel: "t (s)",
          bands: [{ x: band.t, lo: b.lo, hi: b.hi, color: C.band }],
          series: [
            ...demos.map((d, i) => ({ x: demoT[i], y: demoRpy[i][axis], ...demoStyle(i, 0.8) })),
            { x: band.t, y: b.mean, color: C.typical, width: 2 },
          ],
        });
      })));
      host.append(fig7);
    }
  }

  // Reproductions of both methods over the demonstrations, and their error from the typical trajectory.
  const repro = methods.filter((m) => skills[m].reproduction && skills[m].reproduction.t);
  if (repro.length) {
    const lg = [
      { label: "demonstrations", color: C.demo },
      ...(band ? [{ label: "GMR typical", color: C.typical }] : []),
      ...repro.map((m) => ({ label: `${m.toUpperCase()} reproduction`, color: C[m] })),
      ...judgedLegend,
    ];
    for (const [key, names, fig, id] of [
      ["position", AXES, "10", "plot-repro-position"],
      ["orientation", ANGLES, "11", "plot-repro-orientation"],
    ]) {
      const unit = key === "position" ? "m" : "rad";
      const sec = section(`Reproduction against the demonstrations: ${key} (paper Fig. ${fig})`, id);
      const values = (traj) => (key === "position" ? [0, 1, 2].map((a) => traj.position.map((p) => p[a])) : rpySeries(traj.orientation));
      const typical = band ? (key === "position" ? [0, 1, 2].map((a) => band.position_mean.map((p) => p[a])) : band.orientation_mean ? rpySeries(band.orientation_mean) : null) : null;
      const rep = Object.fromEntries(repro.map((m) => [m, values(skills[m].reproduction)]));
      sec.append(legend(lg), row(names.map((name, axis) => linePlot({
        title: `${name} (${unit})`, xlabel: "t (s)",
        series: [
          ...demos.map((d, i) => ({ x: demoT[i], y: key === "position" ? d.trajectory.position.map((p) => p[axis]) : demoRpy[i][axis], ...demoStyle(i, 0.7) })),
          ...(typical ? [{ x: band.t, y: typical[axis], color: C.typical, width: 1.5, dash: "4 3" }] : []),
          ...repro.map((m) => ({ x: skills[m].reproduction.t, y: rep[m][axis], color: C[m], width: 1.8 })),
        ],
      }))));
      if (typical) {
        // Errors over the typical trajectory's duration, where the table compares (afterwards the
        // reproduction only settles at the goal).
        const tEnd = band.t[band.t.length - 1];
        sec.append(row(names.map((name, axis) => linePlot({
          title: `error in ${name} vs typical (${unit})`, xlabel: "t (s)", height: 130,
          series: repro.map((m) => {
            const t = skills[m].reproduction.t;
            const idx = t.map((ti, i) => i).filter((i) => t[i] <= tEnd + 1e-9);
            return { x: idx.map((i) => t[i]), y: idx.map((i) => rep[m][axis][i] - interp(band.t, typical[axis], t[i])), color: C[m], width: 1.2 };
          }),
        }))));
      }
      host.append(sec);
    }
  }

  host.append(errorTable(skills, methods));
}

function errorTable(skills, methods) {
  const sec = section("Reproduction errors (paper Table 3)", "error-table-section");
  for (const [key, what] of [
    ["reproduction_vs_typical", "against the GMR typical trajectory (the paper's Table 3)"],
    ["reproduction_vs_mean", "against the plain mean of the time-aligned demonstrations"],
  ]) {
    const rows = methods.filter((m) => skills[m].report && skills[m].report[key]);
    if (!rows.length) continue;
    const caption = document.createElement("p");
    caption.className = "muted";
    caption.textContent = `Errors ${what}.`;
    const table = document.createElement("table");
    table.className = "errors";
    if (key === "reproduction_vs_typical") table.id = "error-table";
    // Millimetres and milliradians, three decimals: the paper's metres and radians with four decimals
    // would print today's sub-0.1 mm errors as 0.0000.
    table.innerHTML = "<tr><th>method</th><th></th><th>x (mm)</th><th>y (mm)</th><th>z (mm)</th><th>roll (mrad)</th><th>pitch (mrad)</th><th>yaw (mrad)</th></tr>";
    for (const m of rows) {
      const e = skills[m].report[key];
      for (const [stat, name] of [["rmse", "rmse"], ["max_error", "max. error"]]) {
        const tr = document.createElement("tr");
        const cells = [m === "udmp" ? "UDMP" : "DMP", name, ...["x", "y", "z", "roll", "pitch", "yaw"].map((a) => (e[stat] && Number.isFinite(e[stat][a]) ? (1000 * e[stat][a]).toFixed(3) : "—"))];
        for (const c of cells) {
          const td = document.createElement("td");
          td.textContent = c;
          tr.append(td);
        }
        table.append(tr);
      }
    }
    sec.append(caption, table);
  }
  const meta = document.createElement("p");
  meta.className = "muted";
  meta.id = "learn-summary";
  meta.textContent = methods
    .map((m) => {
      const r = skills[m].report || {};
      const ms = r.timings_ms && Number.isFinite(r.timings_ms.total) ? `${r.timings_ms.total.toFixed(0)} ms` : "—";
      // UDMP's typical trajectory (and the baseline's forcing term, if asked for) is the GMR of
      // several EM runs at the chosen K pooled into one mixture.
      const runs = r.params ? (m === "udmp" ? r.params.em_runs : r.params.baseline_em_runs) : undefined;
      const pooled = Number.isFinite(runs) && runs > 1 ? ` (${runs} EM runs pooled)` : "";
      return `${m.toUpperCase()}: K position ${r.k_position ?? "—"}, K orientation ${r.k_orientation ?? "—"}${pooled}, learned in ${ms}`;
    })
    .join(" · ");
  sec.append(meta);
  return sec;
}
