// Poses and quaternions as the API writes them: positions [x, y, z] in metres, quaternions
// [w, x, y, z] (scalar first), world frame NED. Small, dependency-free, so that frame changes done in
// the page (base frame <-> world frame) read like the maths.

export function qmul(a, b) {
  const [aw, ax, ay, az] = a;
  const [bw, bx, by, bz] = b;
  return [
    aw * bw - ax * bx - ay * by - az * bz,
    aw * bx + ax * bw + ay * bz - az * by,
    aw * by - ax * bz + ay * bw + az * bx,
    aw * bz + ax * by - ay * bx + az * bw,
  ];
}

export function qconj(q) {
  return [q[0], -q[1], -q[2], -q[3]];
}

export function qnormalize(q) {
  const n = Math.hypot(q[0], q[1], q[2], q[3]);
  if (!(n > 0)) throw new Error("zero quaternion");
  return q.map((c) => c / n);
}

/** Rotates vector v by unit quaternion q. */
export function qrotate(q, v) {
  const r = qmul(qmul(q, [0, v[0], v[1], v[2]]), qconj(q));
  return [r[1], r[2], r[3]];
}

export const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
export const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
export const norm = (a) => Math.hypot(a[0], a[1], a[2]);

/** a * b for poses {position, orientation}: b expressed in a's frame, result in a's parent frame. */
export function compose(a, b) {
  return {
    position: add(a.position, qrotate(a.orientation, b.position)),
    orientation: qnormalize(qmul(a.orientation, b.orientation)),
  };
}

export function inverse(p) {
  const qi = qconj(p.orientation);
  const t = qrotate(qi, p.position);
  return { position: [-t[0], -t[1], -t[2]], orientation: qi };
}

/**
 * The manipulator base frame in the world, from one status: the status carries the end effector both
 * in the world (`ee`) and in the base frame (`ee_base`), so T_world_base = T_world_ee * inv(T_base_ee).
 * Falls back to the vehicle body pose when `ee_base` is absent.
 */
export function baseInWorld(status) {
  if (status && status.ee && status.ee_base && status.ee_base.orientation) {
    return compose(status.ee, inverse(status.ee_base));
  }
  return status ? status.pose : null;
}

/** Roll, pitch, yaw (rad, ZYX) of a unit quaternion [w, x, y, z]. */
export function rpy(q) {
  const [w, x, y, z] = q;
  const roll = Math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y));
  const pitch = Math.asin(Math.max(-1, Math.min(1, 2 * (w * y - z * x))));
  const yaw = Math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z));
  return [roll, pitch, yaw];
}

/** Unwraps a series of angles so that plots of yaw near +-pi do not jump by 2 pi. */
export function unwrap(values) {
  const out = [];
  let offset = 0;
  for (let i = 0; i < values.length; i++) {
    if (i > 0) {
      const d = values[i] + offset - out[i - 1];
      if (d > Math.PI) offset -= 2 * Math.PI;
      else if (d < -Math.PI) offset += 2 * Math.PI;
    }
    out.push(values[i] + offset);
  }
  return out;
}

/** Linear interpolation of samples ys at times ts (increasing) onto time t; clamps at the ends. */
export function interp(ts, ys, t) {
  if (t <= ts[0]) return ys[0];
  const n = ts.length;
  if (t >= ts[n - 1]) return ys[n - 1];
  let lo = 0;
  let hi = n - 1;
  while (hi - lo > 1) {
    const mid = (lo + hi) >> 1;
    if (ts[mid] <= t) lo = mid;
    else hi = mid;
  }
  const f = (t - ts[lo]) / (ts[hi] - ts[lo]);
  return ys[lo] + f * (ys[hi] - ys[lo]);
}

export const deg = (rad) => (rad * 180) / Math.PI;

export function fmt(x, digits = 2) {
  return Number.isFinite(x) ? x.toFixed(digits) : "—";
}

export function fmtVec(v, digits = 2) {
  return v ? `[${v.map((c) => fmt(c, digits)).join(", ")}]` : "—";
}

export function fmtBps(bps) {
  if (!Number.isFinite(bps)) return "—";
  if (bps >= 1e6) return `${(bps / 1e6).toFixed(2)} Mbit/s`;
  if (bps >= 1e3) return `${(bps / 1e3).toFixed(1)} kbit/s`;
  return `${bps.toFixed(0)} bit/s`;
}

/**
 * The default six-joint arm of shared::kinematics (ArmModel::work_class, 1.6 m reach), in the arm base
 * frame (x forward, y starboard, z down): joint axes and points in the home configuration, and the tool
 * centre point at home. The console draws the arm from the reported joint angles with it, by the same
 * product of exponentials, and checks the result against the reported end-effector pose.
 */
const LINKS = [0.15, 0.7, 0.55, 0.2];
const JOINT_AXES = [[0, 0, 1], [0, 1, 0], [0, 1, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0]];
const JOINT_X = [0, LINKS[0], LINKS[0] + LINKS[1], LINKS[0] + LINKS[1], LINKS[0] + LINKS[1] + LINKS[2], LINKS[0] + LINKS[1] + LINKS[2]];
const TOOL_HOME = [LINKS[0] + LINKS[1] + LINKS[2] + LINKS[3], 0, 0];

function axisAngle(axis, angle) {
  const s = Math.sin(angle / 2);
  return [Math.cos(angle / 2), axis[0] * s, axis[1] * s, axis[2] * s];
}

/**
 * Forward kinematics by product of exponentials: the world-free chain of the arm in its base frame.
 * Returns {points: [joint 1..6 positions, tool], tool: {position, orientation}}, or null when the joint
 * list is not six finite angles.
 */
export function armChain(joints) {
  if (!Array.isArray(joints) || joints.length !== 6 || !joints.every(Number.isFinite)) return null;
  let t = { position: [0, 0, 0], orientation: [1, 0, 0, 0] };
  const points = [];
  for (let i = 0; i < 6; i++) {
    const p = [JOINT_X[i], 0, 0];
    const r = axisAngle(JOINT_AXES[i], joints[i]);
    // exp([S] q) = rotation r about the axis through p: x -> r x + (p - r p).
    const motion = { position: sub(p, qrotate(r, p)), orientation: r };
    t = compose(t, motion);
    // A point on joint i's own axis is not moved by joint i: its place is T_1..i applied to it.
    points.push(add(t.position, qrotate(t.orientation, p)));
  }
  const tool = compose(t, { position: TOOL_HOME, orientation: [1, 0, 0, 0] });
  points.push(tool.position);
  return { points, tool };
}
