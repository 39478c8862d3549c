// Instruments over the 3D view: an attitude indicator (artificial horizon with heading), the text HUD
// and the thrust bars.

import { deg, fmt } from "./geom.js";

/** Draws the artificial horizon: roll turns it, pitch moves it (4 px per degree), heading on a tape. */
export function drawAttitude(canvas, rollRad, pitchRad, yawRad) {
  const ctx = canvas.getContext("2d");
  const w = canvas.width;
  const h = canvas.height;
  const r = Math.min(w, h) / 2 - 4;
  ctx.clearRect(0, 0, w, h);
  ctx.save();
  ctx.translate(w / 2, h / 2);
  ctx.beginPath();
  ctx.arc(0, 0, r, 0, 2 * Math.PI);
  ctx.clip();
  const valid = Number.isFinite(rollRad) && Number.isFinite(pitchRad);
  ctx.save();
  ctx.rotate(valid ? -rollRad : 0);
  const pxPerDeg = 3;
  const shift = valid ? deg(pitchRad) * pxPerDeg : 0;
  ctx.fillStyle = valid ? "#2f79c2" : "#333";
  ctx.fillRect(-2 * r, -2 * r + shift, 4 * r, 2 * r);
  ctx.fillStyle = valid ? "#7a5530" : "#222";
  ctx.fillRect(-2 * r, shift, 4 * r, 2 * r);
  ctx.strokeStyle = "#fff";
  ctx.fillStyle = "#fff";
  ctx.lineWidth = 1;
  ctx.font = "9px sans-serif";
  ctx.textAlign = "left";
  for (let p = -30; p <= 30; p += 10) {
    if (p === 0) continue;
    const y = shift - p * pxPerDeg;
    const half = p % 20 === 0 ? 22 : 12;
    ctx.beginPath();
    ctx.moveTo(-half, y);
    ctx.lineTo(half, y);
    ctx.stroke();
    ctx.fillText(`${p}`, half + 3, y + 3);
  }
  ctx.lineWidth = 2;
  ctx.beginPath();
  ctx.moveTo(-2 * r, shift);
  ctx.lineTo(2 * r, shift);
  ctx.stroke();
  ctx.restore();

  // The fixed aircraft symbol and the roll pointer.
  ctx.strokeStyle = "#ffd200";
  ctx.lineWidth = 3;
  ctx.beginPath();
  ctx.moveTo(-40, 0);
  ctx.lineTo(-12, 0);
  ctx.lineTo(-6, 6);
  ctx.moveTo(40, 0);
  ctx.lineTo(12, 0);
  ctx.lineTo(6, 6);
  ctx.stroke();
  ctx.fillStyle = "#ffd200";
  ctx.fillRect(-2, -2, 4, 4);

  // Heading tape along the top.
  ctx.fillStyle = "rgba(0,0,0,.55)";
  ctx.fillRect(-r, -r, 2 * r, 20);
  if (Number.isFinite(yawRad)) {
    const hdg = (deg(yawRad) + 360) % 360;
    ctx.strokeStyle = "#fff";
    ctx.fillStyle = "#fff";
    ctx.lineWidth = 1;
    ctx.textAlign = "center";
    ctx.font = "9px sans-serif";
    const pxPerHdg = 2;
    for (let d = Math.floor((hdg - 40) / 10) * 10; d <= hdg + 40; d += 10) {
      const x = (d - hdg) * pxPerHdg;
      ctx.beginPath();
      ctx.moveTo(x, -r + 14);
      ctx.lineTo(x, -r + 20);
      ctx.stroke();
      const label = { 0: "N", 90: "E", 180: "S", 270: "W" }[(d + 360) % 360] ?? `${(d + 360) % 360}`;
      ctx.fillText(label, x, -r + 11);
    }
    ctx.fillStyle = "#ffd200";
    ctx.font = "bold 11px sans-serif";
    ctx.fillText(`${hdg.toFixed(0)}°`, 0, -r + 34);
  }
  ctx.restore();
  ctx.strokeStyle = "#556";
  ctx.lineWidth = 2;
  ctx.beginPath();
  ctx.arc(w / 2, h / 2, r, 0, 2 * Math.PI);
  ctx.stroke();
  if (!valid) {
    ctx.fillStyle = "#ccc";
    ctx.font = "12px sans-serif";
    ctx.textAlign = "center";
    ctx.fillText("no attitude", w / 2, h / 2 + 30);
  }
}

/** Thrust bars, one per thruster, centred on zero, scaled to the largest magnitude seen so far. */
export class ThrustBars {
  constructor(host) {
    this.host = host;
    this.scale = 1;
    this.bars = [];
  }

  update(thrust) {
    if (!Array.isArray(thrust)) return;
    if (this.bars.length !== thrust.length) {
      this.host.innerHTML = "";
      this.bars = thrust.map((_, i) => {
        const bar = document.createElement("div");
        bar.className = "tbar";
        const fill = document.createElement("div");
        const label = document.createElement("span");
        label.textContent = `T${i + 1}`;
        bar.append(fill, label);
        this.host.append(bar);
        return { bar, fill };
      });
    }
    for (const t of thrust) this.scale = Math.max(this.scale, Math.abs(t));
    thrust.forEach((t, i) => {
      const { bar, fill } = this.bars[i];
      const frac = Math.min(1, Math.abs(t) / this.scale) * 50;
      fill.className = t < 0 ? "neg" : "";
      fill.style.height = `${frac}%`;
      fill.style.top = t < 0 ? "50%" : `${50 - frac}%`;
      bar.title = `thruster ${i + 1}: ${fmt(t, 1)} N (bar scale ±${fmt(this.scale, 0)} N)`;
    });
  }
}
