// The predictive display's ghost: a translucent arm, gripper and hull where the teleoperation input
// already sent will put them once it has crossed the uplink. The server computes it (the ground
// core's predictor, shared::models::predict, the same code the latency experiment's predictive
// operator reads) and pushes it as {"type": "prediction"}; this module only draws it, over the live
// (delayed) vehicle that scene3d.js draws from the status.

import * as THREE from "three";
import { armChain, baseInWorld, compose, norm, sub } from "./geom.js";

const GHOST = 0x7fe3ff;
/** After the prediction says the ghost is the live arm again, it stays drawn this long (s). */
const MET_SHOWN_S = 1.0;
/** Without a new prediction for this long the ghost goes (s). */
const STALE_S = 2.0;

function quat(q) {
  return new THREE.Quaternion(q[1], q[2], q[3], q[0]);
}

function vec(p) {
  return new THREE.Vector3(p[0], p[1], p[2]);
}

export class Ghost {
  constructor(parent, hull) {
    this.group = new THREE.Group();
    this.group.name = "prediction ghost";
    this.group.visible = false;
    const mat = new THREE.MeshBasicMaterial({ color: GHOST, transparent: true, opacity: 0.4, depthWrite: false });
    this.hull = new THREE.LineSegments(
      new THREE.EdgesGeometry(new THREE.BoxGeometry(...hull)),
      new THREE.LineBasicMaterial({ color: GHOST, transparent: true, opacity: 0.7 }),
    );
    this.links = Array.from({ length: 6 }, () => new THREE.Mesh(new THREE.CylinderGeometry(0.045, 0.045, 1, 10), mat));
    this.joints = Array.from({ length: 6 }, () => new THREE.Mesh(new THREE.SphereGeometry(0.065, 12, 8), mat));
    this.gripper = new THREE.Group();
    const finger = new THREE.BoxGeometry(0.12, 0.02, 0.03);
    this.fingerA = new THREE.Mesh(finger, mat);
    this.fingerB = new THREE.Mesh(finger, mat);
    this.gripper.add(this.fingerA, this.fingerB);
    this.group.add(this.hull, ...this.links, ...this.joints, this.gripper);
    parent.add(this.group);
    /** What the ghost shows, for the readout and the end-to-end test. */
    this.state = { visible: false, flying: false, horizon_s: 0, disagreement_m: null, gap_m: null, at: 0 };
    this.metAt = null;
  }

  /**
   * A prediction arrived at `now` (s, page clock); `live` is the vehicle's latest status (the
   * delayed picture), to measure how far the ghost leads the live arm.
   */
  update(msg, live, now) {
    const p = msg.prediction;
    if (!p || !p.vehicle || !p.ee || !p.ee_base) return;
    this.hull.position.copy(vec(p.vehicle.position));
    this.hull.quaternion.copy(quat(p.vehicle.orientation));
    const base = baseInWorld(p);
    const chain = armChain(p.joints);
    if (chain && base) {
      const pts = chain.points.map((q) => vec(compose(base, { position: q, orientation: [1, 0, 0, 0] }).position));
      for (let i = 0; i < 6; i++) {
        const d = pts[i + 1].clone().sub(pts[i]);
        const link = this.links[i];
        link.visible = d.length() > 1e-3;
        if (link.visible) {
          link.position.copy(pts[i]).addScaledVector(d, 0.5);
          link.scale.set(1, d.length(), 1);
          link.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), d.normalize());
        }
        this.joints[i].position.copy(pts[i]);
      }
    }
    // The chain's tool and the prediction's end effector are the same point (the server's IK and
    // this page's forward kinematics share the arm model); the gripper goes to the prediction's.
    this.gripper.position.copy(vec(p.ee.position));
    this.gripper.quaternion.copy(quat(p.ee.orientation));
    const opening = msg.gripper === "close" ? 0 : msg.gripper === "open" ? 1 : 0.5;
    const gap = 0.02 + 0.08 * opening;
    this.fingerA.position.set(0.06, gap / 2, 0);
    this.fingerB.position.set(0.06, -gap / 2, 0);

    if (p.flying) this.metAt = null;
    else if (this.metAt === null) this.metAt = now;
    const shown = p.flying || now - this.metAt < MET_SHOWN_S;
    this.group.visible = shown;
    this.state = {
      visible: shown,
      flying: !!p.flying,
      horizon_s: p.horizon_s,
      disagreement_m: p.disagreement_m ?? null,
      gap_m: live && live.ee ? norm(sub(p.ee.position, live.ee.position)) : null,
      reachable: p.reachable !== false,
      at: now,
    };
  }

  /** Hides a ghost whose predictions stopped coming (the server stops once nothing is flown). */
  expire(now) {
    if (this.group.visible && now - this.state.at > STALE_S) {
      this.group.visible = false;
      this.state = { ...this.state, visible: false };
    }
  }

  dispose(parent) {
    parent.remove(this.group);
  }
}
