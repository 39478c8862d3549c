// The 3D view: every vehicle, its arm and gripper, the panel and the valve, the current, and the
// trajectories drawn in place. Everything is built in the world frame NED (x north, y east, z down)
// inside one group whose matrix turns NED into three.js's y-up frame, so API poses go in unchanged.
// Trajectories in the manipulator base frame (demonstrations, band, generalised path) live in a group
// that follows the selected vehicle's base frame, the frame they were recorded in.

import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { armChain, baseInWorld, compose, norm } from "./geom.js";
import { FrameBudget } from "./framebudget.js";
import { Ghost } from "./ghost.js";

const COLORS = {
  vehicle: 0xf2c230, vehicleOther: 0x9aa7b4, arm: 0xd8dde3, panel: 0x46586b, valve: 0xff7a1a,
  valveHover: 0xffc27a, demo: 0x8a9bb0, band: 0x3fa7ff, typical: 0x1b5fd1, preview: 0xff9f1c,
  flown: 0x3ccf7a, current: 0x5ee0ff, target: 0xff4fd8, replay: 0xffffff,
};

/** Seed vehicle size (m): 2.3 long, 1.3 wide, 1.5 high. */
const HULL = [2.3, 1.3, 1.5];
const FLOWN_MAX = 4000;

function quat(q) {
  return new THREE.Quaternion(q[1], q[2], q[3], q[0]);
}

function vec(p) {
  return new THREE.Vector3(p[0], p[1], p[2]);
}

function line(points, color, opacity = 1) {
  const geometry = new THREE.BufferGeometry().setFromPoints(points.map(vec));
  const material = new THREE.LineBasicMaterial({ color, transparent: opacity < 1, opacity });
  return new THREE.Line(geometry, material);
}

/** A tube of varying radius around a polyline (the GMR typical trajectory's +-2 sigma band). */
function bandTube(centres, radii, color) {
  const ring = 12;
  const positions = [];
  const indices = [];
  const n = centres.length;
  for (let i = 0; i < n; i++) {
    const c = vec(centres[i]);
    const next = vec(centres[Math.min(i + 1, n - 1)]);
    const prev = vec(centres[Math.max(i - 1, 0)]);
    const tangent = next.sub(prev);
    if (tangent.lengthSq() < 1e-18) tangent.set(1, 0, 0);
    tangent.normalize();
    const helper = Math.abs(tangent.z) < 0.9 ? new THREE.Vector3(0, 0, 1) : new THREE.Vector3(1, 0, 0);
    const u = new THREE.Vector3().crossVectors(tangent, helper).normalize();
    const v = new THREE.Vector3().crossVectors(tangent, u).normalize();
    for (let k = 0; k < ring; k++) {
      const a = (2 * Math.PI * k) / ring;
      const p = c.clone().addScaledVector(u, Math.cos(a) * radii[i]).addScaledVector(v, Math.sin(a) * radii[i]);
      positions.push(p.x, p.y, p.z);
    }
  }
  for (let i = 0; i + 1 < n; i++) {
    for (let k = 0; k < ring; k++) {
      const a = i * ring + k;
      const b = i * ring + ((k + 1) % ring);
      const c = (i + 1) * ring + k;
      const d = (i + 1) * ring + ((k + 1) % ring);
      indices.push(a, c, b, b, c, d);
    }
  }
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute("position", new THREE.Float32BufferAttribute(positions, 3));
  geometry.setIndex(indices);
  geometry.computeVertexNormals();
  const material = new THREE.MeshBasicMaterial({ color, transparent: true, opacity: 0.18, side: THREE.DoubleSide, depthWrite: false });
  return new THREE.Mesh(geometry, material);
}

/** A valve's stem: from the bar's axis to its panel's face along the face's normal (as
 * shared::scene's Panel::stem_length: at least 2 cm, at most 1 m). */
function stemLength(valve, panel) {
  if (!panel) return 0.1;
  const q = quat(panel.orientation);
  const normal = new THREE.Vector3(1, 0, 0).applyQuaternion(q);
  const thick = (panel.size_m || [0.1])[0];
  const face = vec(panel.position).sub(normal.clone().multiplyScalar(thick / 2));
  const d = face.sub(vec(valve.position)).dot(normal);
  return Math.min(1, Math.max(0.02, d));
}

function disposeChildren(group) {
  for (const child of [...group.children]) {
    group.remove(child);
    child.traverse((o) => {
      if (o.geometry) o.geometry.dispose();
      if (o.material) o.material.dispose();
    });
  }
}

class VehicleModel {
  constructor(parent, id) {
    this.id = id;
    this.group = new THREE.Group();
    this.group.name = `vehicle ${id}`;
    const hullMat = new THREE.MeshLambertMaterial({ color: COLORS.vehicle, transparent: true, opacity: 0.35, depthWrite: false });
    const hull = new THREE.Mesh(new THREE.BoxGeometry(...HULL), hullMat);
    hull.userData.vehicle = id;
    this.hullMat = hullMat;
    this.group.add(hull);
    this.group.add(new THREE.LineSegments(new THREE.EdgesGeometry(hull.geometry), new THREE.LineBasicMaterial({ color: 0x000000 })));
    // The bow: a cone pointing along body x, so heading reads at a glance.
    const bow = new THREE.Mesh(new THREE.ConeGeometry(0.18, 0.45, 12), new THREE.MeshLambertMaterial({ color: 0xff5d5d }));
    bow.rotation.z = -Math.PI / 2;
    bow.position.set(HULL[0] / 2 + 0.22, 0, 0);
    this.group.add(bow);
    parent.add(this.group);

    // The arm is drawn in the world group: base joint, a two-link schematic to the measured end effector.
    this.arm = new THREE.Group();
    const armMat = new THREE.MeshLambertMaterial({ color: COLORS.arm });
    this.upper = new THREE.Mesh(new THREE.CylinderGeometry(0.05, 0.05, 1, 10), armMat);
    this.fore = new THREE.Mesh(new THREE.CylinderGeometry(0.04, 0.04, 1, 10), armMat);
    this.elbow = new THREE.Mesh(new THREE.SphereGeometry(0.07, 12, 8), armMat);
    this.shoulder = new THREE.Mesh(new THREE.SphereGeometry(0.08, 12, 8), armMat);
    this.gripper = new THREE.Group();
    const fingerGeo = new THREE.BoxGeometry(0.12, 0.02, 0.03);
    const fingerMat = new THREE.MeshLambertMaterial({ color: 0xff5d5d });
    this.fingerA = new THREE.Mesh(fingerGeo, fingerMat);
    this.fingerB = new THREE.Mesh(fingerGeo, fingerMat);
    this.gripper.add(this.fingerA, this.fingerB);
    this.arm.add(this.upper, this.fore, this.elbow, this.shoulder, this.gripper);
    parent.add(this.arm);

    this.flownPoints = [];
    this.flown = line([[0, 0, 0]], COLORS.flown);
    this.flown.geometry.setAttribute("position", new THREE.Float32BufferAttribute(new Float32Array(FLOWN_MAX * 3), 3));
    this.flown.geometry.setDrawRange(0, 0);
    this.flown.frustumCulled = false;
    parent.add(this.flown);

    this.current = new THREE.ArrowHelper(new THREE.Vector3(1, 0, 0), new THREE.Vector3(), 1, COLORS.current, 0.3, 0.15);
    parent.add(this.current);

    // The predictive display's ghost while the vehicle is flown over a delayed link (ghost.js).
    this.ghost = new Ghost(parent, HULL);
  }

  setSelected(selected) {
    this.hullMat.color.setHex(selected ? COLORS.vehicle : COLORS.vehicleOther);
  }

  update(status, layers) {
    if (!status || !status.pose) return;
    this.status = status;
    this.ghost.expire(performance.now() / 1000);
    this.group.position.copy(vec(status.pose.position));
    this.group.quaternion.copy(quat(status.pose.orientation));

    const base = baseInWorld(status);
    const ee = status.ee;
    if (base && ee) {
      const chain = armChain(status.joints);
      // The joint chain is drawn when the default arm model reproduces the reported tool position
      // (within 3 cm); another arm, or no joints, gets the schematic from base to tool.
      const fits = chain && status.ee_base && norm(chain.tool.position.map((c, i) => c - status.ee_base.position[i])) < 0.03;
      if (fits) this.placeChain(chain.points.map((p) => compose(base, { position: p, orientation: [1, 0, 0, 0] }).position), quat(ee.orientation), status.gripper);
      else this.placeArm(vec(base.position), vec(ee.position), quat(status.pose.orientation), quat(ee.orientation), status.gripper);
      this.armFromJoints = !!fits;
    }

    if (ee && layers.flown) this.appendFlown(ee.position);
    this.flown.visible = layers.flown;

    const c = status.current || [0, 0, 0];
    const speed = norm(c);
    this.current.visible = layers.current && speed > 1e-4;
    if (this.current.visible) {
      this.current.position.copy(vec(status.pose.position)).add(new THREE.Vector3(0, 0, -HULL[2]));
      this.current.setDirection(vec(c).normalize());
      // 4 m of arrow per 1 m/s, never shorter than half a metre, so slow currents stay visible.
      this.current.setLength(Math.max(0.5, 4 * speed), 0.3, 0.15);
    }
  }

  /**
   * A two-link schematic from the arm base to the measured end-effector position (an elbow up in the
   * body frame), with the gripper at the measured end-effector orientation. It shows where the tool
   * is, not the real joint chain.
   */
  placeArm(base, ee, bodyQ, eeQ, gripper) {
    const reach = base.distanceTo(ee);
    const link = Math.max(0.45, reach * 0.55);
    const mid = base.clone().add(ee).multiplyScalar(0.5);
    const up = new THREE.Vector3(0, 0, -1).applyQuaternion(bodyQ);
    const along = ee.clone().sub(base);
    const perp = up.clone().addScaledVector(along.clone().normalize(), -up.dot(along.clone().normalize()));
    if (perp.lengthSq() < 1e-9) perp.set(0, 0, -1);
    perp.normalize();
    const lift = Math.sqrt(Math.max(0, link * link - (reach / 2) * (reach / 2)));
    const elbow = mid.addScaledVector(perp, lift);
    const seg = (mesh, a, b) => {
      const d = b.clone().sub(a);
      mesh.position.copy(a).addScaledVector(d, 0.5);
      mesh.scale.set(1, Math.max(d.length(), 1e-3), 1);
      mesh.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), d.normalize());
    };
    seg(this.upper, base, elbow);
    seg(this.fore, elbow, ee);
    this.elbow.position.copy(elbow);
    this.shoulder.position.copy(base);
    if (this.chain) this.chain.visible = false;
    for (const m of [this.upper, this.fore, this.elbow, this.shoulder]) m.visible = true;
    this.placeGripper(ee, eeQ, gripper);
  }

  /** The arm from its joint chain (world points of joints 1..6 and the tool). */
  placeChain(points, eeQ, gripper) {
    if (!this.links) {
      const mat = new THREE.MeshLambertMaterial({ color: COLORS.arm });
      this.links = points.slice(1).map(() => new THREE.Mesh(new THREE.CylinderGeometry(0.045, 0.045, 1, 10), mat));
      this.joints = points.map(() => new THREE.Mesh(new THREE.SphereGeometry(0.065, 12, 8), mat));
      this.chain = new THREE.Group();
      this.chain.add(...this.links, ...this.joints);
      this.arm.add(this.chain);
    }
    this.chain.visible = true;
    for (const m of [this.upper, this.fore, this.elbow, this.shoulder]) m.visible = false;
    const v = points.map(vec);
    for (let i = 0; i + 1 < v.length; i++) {
      const d = v[i + 1].clone().sub(v[i]);
      const link = this.links[i];
      link.visible = d.length() > 1e-3;
      if (!link.visible) continue;
      link.position.copy(v[i]).addScaledVector(d, 0.5);
      link.scale.set(1, d.length(), 1);
      link.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), d.normalize());
    }
    v.slice(0, -1).forEach((p, i) => this.joints[i].position.copy(p));
    this.joints[v.length - 1].visible = false;
    this.placeGripper(v[v.length - 1], eeQ, gripper);
  }

  placeGripper(ee, eeQ, gripper) {
    this.gripper.position.copy(ee);
    this.gripper.quaternion.copy(eeQ);
    const opening = gripper && Number.isFinite(gripper.opening) ? gripper.opening : 0.5;
    const gap = 0.02 + 0.08 * opening;
    this.fingerA.position.set(0.06, gap / 2, 0);
    this.fingerB.position.set(0.06, -gap / 2, 0);
  }

  appendFlown(p) {
    const pts = this.flownPoints;
    const last = pts[pts.length - 1];
    if (last && Math.hypot(p[0] - last[0], p[1] - last[1], p[2] - last[2]) < 0.005) return;
    pts.push(p);
    if (pts.length > FLOWN_MAX) pts.splice(0, pts.length - FLOWN_MAX);
    const attr = this.flown.geometry.getAttribute("position");
    for (let i = 0; i < pts.length; i++) attr.setXYZ(i, pts[i][0], pts[i][1], pts[i][2]);
    attr.needsUpdate = true;
    this.flown.geometry.setDrawRange(0, pts.length);
  }

  clearFlown() {
    this.flownPoints = [];
    this.flown.geometry.setDrawRange(0, 0);
  }
}

export class SceneView {
  constructor(host, { onValvePicked, onVehiclePicked }) {
    this.host = host;
    this.onValvePicked = onValvePicked;
    this.onVehiclePicked = onVehiclePicked;
    this.layers = { demos: true, band: true, preview: true, flown: true, current: true };
    this.vehicles = new Map();
    this.selected = null;
    this.follow = true;

    this.renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    this.budget = new FrameBudget();
    this.applyScale();
    this.renderer.setClearColor(0x0a2233);
    host.appendChild(this.renderer.domElement);

    this.scene = new THREE.Scene();
    this.scene.fog = new THREE.Fog(0x0a2233, 25, 70);
    this.scene.add(new THREE.HemisphereLight(0xbfd9ff, 0x203040, 1.6));
    const sun = new THREE.DirectionalLight(0xffffff, 1.2);
    sun.position.set(5, 20, 8);
    this.scene.add(sun);

    // NED -> three.js (x right = east, y up = -down, z toward the viewer = -north).
    this.world = new THREE.Group();
    this.world.matrixAutoUpdate = false;
    this.world.matrix.set(0, 1, 0, 0, 0, 0, -1, 0, -1, 0, 0, 0, 0, 0, 0, 1);
    this.scene.add(this.world);

    this.camera = new THREE.PerspectiveCamera(50, 1, 0.05, 500);
    this.camera.position.set(6, -90, 8);
    this.controls = new OrbitControls(this.camera, this.renderer.domElement);
    this.controls.enableDamping = true;
    this.controls.addEventListener("start", () => {
      this.follow = false;
    });

    // Skill trajectories in the selected vehicle's manipulator base frame.
    this.base = new THREE.Group();
    this.world.add(this.base);
    this.demoGroup = new THREE.Group();
    this.bandGroup = new THREE.Group();
    this.previewGroup = new THREE.Group();
    this.replayMarker = new THREE.Mesh(new THREE.SphereGeometry(0.05, 12, 8), new THREE.MeshBasicMaterial({ color: COLORS.replay }));
    this.replayMarker.visible = false;
    this.base.add(this.demoGroup, this.bandGroup, this.previewGroup, this.replayMarker);

    this.planGroup = new THREE.Group();
    this.world.add(this.planGroup);

    this.targetMarker = new THREE.Mesh(new THREE.SphereGeometry(0.06, 16, 10), new THREE.MeshBasicMaterial({ color: COLORS.target, wireframe: true }));
    this.targetMarker.visible = false;
    this.world.add(this.targetMarker);

    this.sceneGroup = new THREE.Group();
    this.world.add(this.sceneGroup);
    this.valveMeshes = [];

    this.raycaster = new THREE.Raycaster();
    this.pointer = new THREE.Vector2();
    this.hovered = null;
    this.downAt = null;
    const canvas = this.renderer.domElement;
    canvas.addEventListener("pointermove", (e) => this.hover(e));
    canvas.addEventListener("pointerdown", (e) => {
      this.downAt = [e.clientX, e.clientY];
    });
    canvas.addEventListener("pointerup", (e) => {
      // A click, not the end of an orbit drag.
      if (this.downAt && Math.hypot(e.clientX - this.downAt[0], e.clientY - this.downAt[1]) < 5) this.click(e);
      this.downAt = null;
    });

    new ResizeObserver(() => this.resize()).observe(host);
    this.resize();
    this.renderer.setAnimationLoop(() => this.frame());
  }

  /** Renders when the frame budget allows (see framebudget.js), at the resolution it allows. */
  frame() {
    const now = performance.now();
    if (!this.budget.frame(now)) return;
    if (this.budget.scale !== this.scale) {
      this.applyScale();
      this.resize();
    }
    this.render();
  }

  applyScale() {
    this.scale = this.budget.scale;
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2) * this.scale);
  }

  /** What the view renders at, for the operator: frames per second, resolution, throttled or not. */
  renderRate() {
    const now = performance.now();
    return { fps: this.budget.fps(now), scale: this.scale, throttled: this.budget.throttled(now) };
  }

  resize() {
    const w = Math.max(this.host.clientWidth, 1);
    const h = Math.max(this.host.clientHeight, 1);
    this.renderer.setSize(w, h, false);
    this.renderer.domElement.style.width = `${w}px`;
    this.renderer.domElement.style.height = `${h}px`;
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
  }

  /**
   * The work site (GET /scene, and again on every "scene" live message): seabed, every panel and
   * every valve, with the defaults of shared::scene. A site of the first format (one `panel`, one
   * `valve`) is drawn as a site of one panel and one valve.
   */
  setScene(sceneDef) {
    disposeChildren(this.sceneGroup);
    this.valveMeshes = [];
    this.sceneDef = sceneDef;
    const panels = sceneDef.panels || (sceneDef.panel ? [{ id: "panel-1", ...sceneDef.panel, size_m: sceneDef.panel_size_m }] : []);
    const valves = sceneDef.valves || [{ id: "valve-1", panel: "panel-1", ...sceneDef.valve }];
    const depth = Number.isFinite(sceneDef.depth_m) ? sceneDef.depth_m : sceneDef.valve.position[2];
    const seabedZ = Number.isFinite(sceneDef.seabed_depth_m) ? sceneDef.seabed_depth_m : depth + 2;
    const seabed = new THREE.Mesh(new THREE.PlaneGeometry(80, 80), new THREE.MeshLambertMaterial({ color: 0x2e3b33, side: THREE.DoubleSide }));
    // The plane lies in x-y (north-east) at the seabed depth.
    seabed.position.set(sceneDef.valve.position[0], sceneDef.valve.position[1], seabedZ);
    this.sceneGroup.add(seabed);
    const grid = new THREE.GridHelper(80, 80, 0x4b5d52, 0x3a4a40);
    grid.rotation.x = Math.PI / 2;
    grid.position.set(sceneDef.valve.position[0], sceneDef.valve.position[1], seabedZ - 0.01);
    this.sceneGroup.add(grid);

    const panelMat = new THREE.MeshLambertMaterial({ color: COLORS.panel });
    for (const p of panels) {
      // A plate of size_m (thickness along its x, width y, height z) at its centre, on a post down
      // to the seabed.
      const size = p.size_m || [0.1, 2.0, 1.6];
      const panel = new THREE.Group();
      panel.position.copy(vec(p.position));
      panel.quaternion.copy(quat(p.orientation));
      panel.add(new THREE.Mesh(new THREE.BoxGeometry(size[0], size[1], size[2]), panelMat));
      this.sceneGroup.add(panel);
      const bottom = p.position[2] + size[2] / 2;
      const postLen = seabedZ - bottom;
      if (postLen > 0.05) {
        const post = new THREE.Mesh(new THREE.CylinderGeometry(0.06, 0.08, postLen, 10), panelMat);
        post.rotation.x = Math.PI / 2;
        post.position.set(p.position[0], p.position[1], bottom + postLen / 2);
        this.sceneGroup.add(post);
      }
    }

    const radius = sceneDef.handle_radius_m || 0.025;
    const length = sceneDef.handle_length_m || 0.2;
    for (const v of valves) {
      // The handle at its grasp pose: the bar along the valve's z axis, a stem along its x axis (the
      // approach direction) to its panel's face. An invisible sphere makes it easy to click.
      const valve = new THREE.Group();
      valve.position.copy(vec(v.position));
      valve.quaternion.copy(quat(v.orientation));
      const mat = new THREE.MeshLambertMaterial({ color: COLORS.valve, emissive: 0x331100 });
      const handle = new THREE.Mesh(new THREE.CylinderGeometry(radius, radius, length, 12), mat);
      handle.rotation.x = Math.PI / 2;
      const stemLen = stemLength(v, panels.find((p) => p.id === v.panel));
      const stem = new THREE.Mesh(new THREE.CylinderGeometry(radius * 1.2, radius * 1.2, stemLen, 12), mat);
      stem.rotation.z = -Math.PI / 2;
      stem.position.x = stemLen / 2;
      const pick = new THREE.Mesh(new THREE.SphereGeometry(Math.max(0.15, length), 12, 8), new THREE.MeshBasicMaterial({ visible: false }));
      valve.add(handle, stem, pick);
      for (const m of [handle, stem, pick]) {
        m.userData.valve = v;
        m.userData.material = mat;
        this.valveMeshes.push(m);
      }
      this.sceneGroup.add(valve);
    }
    if (!this.framed) this.frameOn(sceneDef.valve.position);
  }

  frameOn(p) {
    this.framed = true;
    const target = new THREE.Vector3(...p).applyMatrix4(this.world.matrix);
    this.controls.target.copy(target);
    // From starboard and a little above and behind: the vehicle, the arm and the panel side by side.
    this.camera.position.copy(target).add(new THREE.Vector3(6.3, 2.8, 2.6));
    this.controls.update();
  }

  updateVehicle(id, status) {
    let model = this.vehicles.get(id);
    if (!model) {
      model = new VehicleModel(this.world, id);
      this.vehicles.set(id, model);
      model.setSelected(id === this.selected);
    }
    model.update(status, this.layers);
    if (id === this.selected) {
      const base = baseInWorld(status);
      if (base) {
        this.base.position.copy(vec(base.position));
        this.base.quaternion.copy(quat(base.orientation));
      }
      if (this.follow && status.pose) {
        // Keep the middle between the vehicle and its end effector in the centre of the view.
        const centre = status.ee ? status.pose.position.map((c, i) => (c + status.ee.position[i]) / 2) : status.pose.position;
        const target = vec(centre).applyMatrix4(this.world.matrix);
        const delta = target.clone().sub(this.controls.target);
        this.controls.target.add(delta);
        this.camera.position.add(delta);
      }
    }
  }

  /** A prediction from the server (`{"type": "prediction"}`): the vehicle's ghost. */
  updatePrediction(id, msg) {
    const model = this.vehicles.get(id);
    if (model) model.ghost.update(msg, model.status, performance.now() / 1000);
  }

  /** What the vehicle's ghost shows (visible, flying, horizon, disagreement, lead over the live arm). */
  ghostState(id) {
    const model = this.vehicles.get(id);
    return model ? model.ghost.state : null;
  }

  removeVehicle(id) {
    const model = this.vehicles.get(id);
    if (!model) return;
    for (const o of [model.group, model.arm, model.flown, model.current]) this.world.remove(o);
    model.ghost.dispose(this.world);
    this.vehicles.delete(id);
  }

  select(id) {
    this.selected = id;
    for (const [vid, model] of this.vehicles) model.setSelected(vid === id);
  }

  followVehicle() {
    this.follow = true;
    const model = this.vehicles.get(this.selected);
    if (model) {
      const p = model.group.position.toArray();
      const ee = model.gripper.position.toArray();
      this.frameOn(p.map((c, i) => (c + ee[i]) / 2));
    }
  }

  setLayer(name, on) {
    this.layers[name] = on;
    this.demoGroup.visible = this.layers.demos;
    this.bandGroup.visible = this.layers.band;
    this.previewGroup.visible = this.layers.preview;
    this.planGroup.visible = this.layers.preview;
  }

  /** Demonstrations in the base frame: [{id, trajectory}]. */
  setDemos(demos) {
    disposeChildren(this.demoGroup);
    for (const d of demos) {
      if (d.trajectory && d.trajectory.position.length > 1) this.demoGroup.add(line(d.trajectory.position, COLORS.demo, 0.8));
    }
  }

  /** The GMR typical trajectory with a +-2 sigma tube (sigma from the mean positional variance). */
  setBand(band) {
    disposeChildren(this.bandGroup);
    if (!band || !band.position_mean || band.position_mean.length < 2) return;
    const radii = band.position_var.map((v) => 2 * Math.sqrt(Math.max(0, (v[0] + v[1] + v[2]) / 3)));
    this.bandGroup.add(bandTube(band.position_mean, radii, COLORS.band));
    this.bandGroup.add(line(band.position_mean, COLORS.typical));
  }

  setPreview(trajectory) {
    disposeChildren(this.previewGroup);
    if (trajectory && trajectory.position.length > 1) this.previewGroup.add(line(trajectory.position, COLORS.preview));
  }

  /**
   * An execute's plan (POST /vehicles/{id}/plan): the skill's path in the world (orange, red where
   * it would run into a panel) and, when the vehicle repositions, its hull at the standoff.
   */
  setPlan(plan) {
    disposeChildren(this.planGroup);
    disposeChildren(this.previewGroup);
    if (!plan) return;
    const pts = plan.path_world || [];
    const cut = plan.conflict ? Math.max(1, Math.min(pts.length, plan.conflict.sample + 1)) : pts.length;
    if (cut > 1) this.planGroup.add(line(pts.slice(0, cut), COLORS.preview));
    if (plan.conflict && pts.length - cut + 1 > 1) this.planGroup.add(line(pts.slice(cut - 1), 0xff3030));
    if (plan.station) {
      const [sx, sy, sz] = plan.hull_m || [2.3, 1.3, 1.5];
      const hull = new THREE.LineSegments(new THREE.EdgesGeometry(new THREE.BoxGeometry(sx, sy, sz)), new THREE.LineBasicMaterial({ color: COLORS.preview }));
      hull.position.copy(vec(plan.station.position));
      hull.quaternion.copy(quat(plan.station.orientation));
      this.planGroup.add(hull);
    }
  }

  setTarget(pose) {
    this.targetMarker.visible = !!pose;
    if (pose) this.targetMarker.position.copy(vec(pose.position));
  }

  clearFlown() {
    for (const model of this.vehicles.values()) model.clearFlown();
  }

  /** Animates a marker along a demonstration in real time (its own t); resolves when it ends. */
  replay(trajectory) {
    this.replayMarker.visible = true;
    const start = performance.now();
    const t0 = trajectory.t[0];
    const total = trajectory.t[trajectory.t.length - 1] - t0;
    const replayLine = line(trajectory.position, COLORS.replay, 0.9);
    this.base.add(replayLine);
    return new Promise((resolve) => {
      const step = () => {
        const elapsed = (performance.now() - start) / 1000;
        let i = trajectory.t.findIndex((t) => t - t0 >= elapsed);
        if (i < 0) i = trajectory.t.length - 1;
        this.replayMarker.position.copy(vec(trajectory.position[i]));
        if (elapsed < total) requestAnimationFrame(step);
        else {
          this.replayMarker.visible = false;
          this.base.remove(replayLine);
          replayLine.geometry.dispose();
          resolve();
        }
      };
      step();
    });
  }

  ndc(e) {
    const rect = this.renderer.domElement.getBoundingClientRect();
    this.pointer.set(((e.clientX - rect.left) / rect.width) * 2 - 1, -((e.clientY - rect.top) / rect.height) * 2 + 1);
    this.raycaster.setFromCamera(this.pointer, this.camera);
  }

  /** The valve under the pointer, if any (its entry in the site's `valves`, and its material). */
  valveAt(e) {
    this.ndc(e);
    const hit = this.raycaster.intersectObjects(this.valveMeshes, false)[0];
    return hit ? hit.object.userData : null;
  }

  hover(e) {
    if (!this.valveMeshes.length) return;
    const hit = this.valveAt(e);
    for (const m of this.valveMeshes) m.userData.material.color.setHex(COLORS.valve);
    if (hit) hit.material.color.setHex(COLORS.valveHover);
    const canvas = this.renderer.domElement;
    canvas.style.cursor = hit ? "pointer" : "";
    canvas.title = hit ? `${hit.valve.id} on ${hit.valve.panel}: click to make it the target` : "";
  }

  click(e) {
    const hit = this.sceneDef && this.valveAt(e);
    if (hit) {
      this.onValvePicked(hit.valve);
      return;
    }
    const hulls = [...this.vehicles.values()].map((m) => m.group.children[0]);
    const vehicle = this.raycaster.intersectObjects(hulls, false)[0];
    if (vehicle) this.onVehiclePicked(vehicle.object.userData.vehicle);
  }

  /** Screen position (CSS pixels, relative to the canvas) of a world point: used by the end-to-end test. */
  screenOf(p) {
    const v = vec(p).applyMatrix4(this.world.matrix).project(this.camera);
    const rect = this.renderer.domElement.getBoundingClientRect();
    return { x: rect.left + ((v.x + 1) / 2) * rect.width, y: rect.top + ((1 - v.y) / 2) * rect.height };
  }

  render() {
    this.controls.update();
    this.renderer.render(this.scene, this.camera);
  }
}
