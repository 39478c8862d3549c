// Small SVG line plots: series, shaded bands and markers on linear axes with "nice" ticks. Enough for
// the learning figures (BIC curve, GMM-GMR band, reproductions) without a plotting library.

const NS = "http://www.w3.org/2000/svg";

function el(name, attrs = {}, text) {
  const node = document.createElementNS(NS, name);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  if (text !== undefined) node.textContent = text;
  return node;
}

function niceStep(span, count) {
  const raw = span / Math.max(count, 1);
  const mag = 10 ** Math.floor(Math.log10(raw));
  const f = raw / mag;
  return (f < 1.5 ? 1 : f < 3 ? 2 : f < 7 ? 5 : 10) * mag;
}

function ticks(lo, hi, count) {
  const step = niceStep(hi - lo, count);
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
  return out;
}

function label(v) {
  const a = Math.abs(v);
  if (a === 0) return "0";
  if (a >= 1e4 || a < 1e-3) return v.toExponential(1);
  return `${+v.toPrecision(3)}`;
}

function extent(values) {
  let lo = Infinity;
  let hi = -Infinity;
  for (const v of values) {
    if (Number.isFinite(v)) {
      if (v < lo) lo = v;
      if (v > hi) hi = v;
    }
  }
  if (!Number.isFinite(lo)) return [0, 1];
  if (hi - lo < 1e-12) {
    const pad = Math.abs(lo) * 0.05 || 1e-3;
    return [lo - pad, hi + pad];
  }
  const pad = (hi - lo) * 0.05;
  return [lo - pad, hi + pad];
}

/**
 * spec: {title, xlabel, ylabel, width, height,
 *        series: [{x, y, color, width, dash, opacity}], bands: [{x, lo, hi, color, opacity}],
 *        markers: [{x, y, color, label}]}
 */
export function linePlot(spec) {
  const W = spec.width || 320;
  const H = spec.height || 180;
  const m = { l: 48, r: 8, t: 18, b: 28 };
  const xs = [];
  const ys = [];
  for (const s of spec.series || []) {
    xs.push(...s.x);
    ys.push(...s.y);
  }
  for (const b of spec.bands || []) {
    xs.push(...b.x);
    ys.push(...b.lo, ...b.hi);
  }
  for (const k of spec.markers || []) {
    xs.push(k.x);
    ys.push(k.y);
  }
  const [x0, x1] = spec.xrange || extent(xs);
  const [y0, y1] = extent(ys);
  const sx = (x) => m.l + ((x - x0) / (x1 - x0)) * (W - m.l - m.r);
  const sy = (y) => H - m.b - ((y - y0) / (y1 - y0)) * (H - m.t - m.b);

  const svg = el("svg", { class: "plot", viewBox: `0 0 ${W} ${H}`, role: "img" });
  if (spec.id) svg.id = spec.id;
  svg.append(el("text", { x: m.l, y: 12, class: "title" }, spec.title || ""));
  for (const v of ticks(y0, y1, 4)) {
    svg.append(el("line", { x1: m.l, x2: W - m.r, y1: sy(v), y2: sy(v), class: "gridline" }));
    svg.append(el("text", { x: m.l - 4, y: sy(v) + 3, "text-anchor": "end" }, label(v)));
  }
  for (const v of ticks(x0, x1, 5)) {
    svg.append(el("line", { x1: sx(v), x2: sx(v), y1: m.t, y2: H - m.b, class: "gridline" }));
    svg.append(el("text", { x: sx(v), y: H - m.b + 12, "text-anchor": "middle" }, label(v)));
  }
  svg.append(el("line", { x1: m.l, x2: m.l, y1: m.t, y2: H - m.b, class: "axis" }));
  svg.append(el("line", { x1: m.l, x2: W - m.r, y1: H - m.b, y2: H - m.b, class: "axis" }));
  if (spec.xlabel) svg.append(el("text", { x: W - m.r, y: H - 3, "text-anchor": "end" }, spec.xlabel));
  if (spec.ylabel) svg.append(el("text", { x: 4, y: m.t - 6 }, spec.ylabel));

  for (const b of spec.bands || []) {
    const top = b.x.map((x, i) => `${sx(x).toFixed(1)},${sy(b.hi[i]).toFixed(1)}`);
    const bottom = b.x.map((x, i) => `${sx(x).toFixed(1)},${sy(b.lo[i]).toFixed(1)}`).reverse();
    svg.append(el("polygon", { points: [...top, ...bottom].join(" "), fill: b.color, "fill-opacity": b.opacity ?? 0.25, stroke: "none" }));
  }
  for (const s of spec.series || []) {
    const pts = [];
    // Long series are thinned to about one point per half pixel: the picture is the same, the DOM is small.
    const stride = Math.max(1, Math.floor(s.x.length / (2 * (W - m.l - m.r))));
    for (let i = 0; i < s.x.length; i += stride) {
      if (Number.isFinite(s.y[i])) pts.push(`${sx(s.x[i]).toFixed(1)},${sy(s.y[i]).toFixed(1)}`);
    }
    const last = s.x.length - 1;
    if (last > 0 && last % stride !== 0 && Number.isFinite(s.y[last])) pts.push(`${sx(s.x[last]).toFixed(1)},${sy(s.y[last]).toFixed(1)}`);
    const attrs = { points: pts.join(" "), fill: "none", stroke: s.color, "stroke-width": s.width ?? 1.5, "stroke-opacity": s.opacity ?? 1 };
    if (s.dash) attrs["stroke-dasharray"] = s.dash;
    svg.append(el("polyline", attrs));
  }
  for (const k of spec.markers || []) {
    svg.append(el("circle", { cx: sx(k.x), cy: sy(k.y), r: 4, fill: k.color }));
    // Labels near the right edge go to the left of their marker, so they are not cut off.
    const right = sx(k.x) > W - m.r - 40;
    if (k.label) svg.append(el("text", { x: sx(k.x) + (right ? -6 : 6), y: sy(k.y) - 6, fill: k.color, "text-anchor": right ? "end" : "start" }, k.label));
  }
  return svg;
}

/** A legend row: [{label, color, dash}] */
export function legend(items) {
  const div = document.createElement("div");
  div.className = "legend";
  for (const it of items) {
    const span = document.createElement("span");
    const swatch = document.createElement("i");
    swatch.style.background = it.color;
    if (it.band) swatch.style.height = "8px";
    span.append(swatch, it.label);
    div.append(span);
  }
  return div;
}
