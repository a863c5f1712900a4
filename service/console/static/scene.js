// The robot in 3D: base, drives, cranks, rods and platform from GET /v1/geometry and each state's drive angles
// and pose, measured solid and commanded as a ghost; the base and tool frames; orbit, pan and zoom.
//
// Units: the geometry's millimetres and degrees, drawn in millimetres. Frames as in docs/kinematics.md: base
// frame z up; drive i at D = (R cos ξ, R sin ξ, h), its crank in the plane of u = (cos φ, sin φ, 0) and z, its
// tip C = D + l1 (cos θ u + sin θ z); platform joint W = P + M p, p = r (cos ζ, sin ζ, 0),
// M = Rz(yaw)·Ry(pitch)·Rx(roll). Those are the 18 joint points the view draws (6 drives, 6 crank tips, 6
// platform joints); the rod of arm i joins C and W.

import * as THREE from "./vendor/three.module.js";
import { OrbitControls } from "./vendor/OrbitControls.js";

const DEG = Math.PI / 180;

export function webglAvailable() {
  try {
    const canvas = document.createElement("canvas");
    return Boolean(canvas.getContext("webgl2") || canvas.getContext("webgl"));
  } catch {
    return false;
  }
}

function cssColor(name) {
  return new THREE.Color(getComputedStyle(document.documentElement).getPropertyValue(name).trim() || "#888");
}

// A unit cylinder along y, placed between two points by `span`.
const UNIT_ROD = new THREE.CylinderGeometry(1, 1, 1, 10);
const UP = new THREE.Vector3(0, 1, 0);
function span(mesh, a, b, radius) {
  const d = new THREE.Vector3().subVectors(b, a);
  mesh.position.copy(a).addScaledVector(d, 0.5);
  mesh.scale.set(radius, Math.max(d.length(), 1e-6), radius);
  mesh.quaternion.setFromUnitVectors(UP, d.normalize());
}

class Arms {
  // One robot's moving parts: six cranks, six rods, the platform with its tool frame.
  // `thickness` scales the rods: the ghost's are thicker, a translucent sleeve where it coincides with the solid.
  constructor(geometry, scene, color, opacity, thickness = 1) {
    this.g = geometry;
    this.thickness = thickness;
    const material = new THREE.MeshStandardMaterial({ color, transparent: opacity < 1, opacity, depthWrite: opacity >= 1 });
    this.material = material;
    this.cranks = [];
    this.rods = [];
    for (let i = 0; i < 6; i++) {
      this.cranks.push(new THREE.Mesh(UNIT_ROD, material));
      this.rods.push(new THREE.Mesh(UNIT_ROD, material));
      scene.add(this.cranks[i], this.rods[i]);
    }
    this.platform = new THREE.Group();
    const outline = new THREE.Shape(geometry.platform_joint_angles.map((zeta, i) =>
      new THREE.Vector2(geometry.platform_radius[i] * Math.cos(zeta * DEG), geometry.platform_radius[i] * Math.sin(zeta * DEG))));
    const plate = new THREE.Mesh(new THREE.ExtrudeGeometry(outline, { depth: 4, bevelEnabled: false }), material);
    plate.position.z = -4;
    this.platform.add(plate);
    if (opacity >= 1) this.platform.add(new THREE.AxesHelper(40));  // the tool frame, on the measured platform
    scene.add(this.platform);
    this.visible(false);
  }

  visible(on) {
    for (const m of [...this.cranks, ...this.rods, this.platform]) m.visible = on;
  }

  // reading: {pose: {x, y, z, roll, pitch, yaw}, drive_angles: [6]} in mm and degrees.
  update(reading) {
    if (!reading) { this.visible(false); return; }
    const g = this.g;
    const p = reading.pose;
    const rotation = new THREE.Quaternion().setFromEuler(new THREE.Euler(p.roll * DEG, p.pitch * DEG, p.yaw * DEG, "ZYX"));
    const position = new THREE.Vector3(p.x, p.y, p.z);
    this.platform.position.copy(position);
    this.platform.quaternion.copy(rotation);
    for (let i = 0; i < 6; i++) {
      const xi = g.drive_angles[i] * DEG, phi = g.crank_directions[i] * DEG, zeta = g.platform_joint_angles[i] * DEG;
      const theta = reading.drive_angles[i] * DEG;
      const drive = new THREE.Vector3(g.base_radius[i] * Math.cos(xi), g.base_radius[i] * Math.sin(xi), g.base_height[i]);
      const l1 = g.crank_length[i];
      const tip = drive.clone().add(new THREE.Vector3(l1 * Math.cos(theta) * Math.cos(phi), l1 * Math.cos(theta) * Math.sin(phi), l1 * Math.sin(theta)));
      const joint = new THREE.Vector3(g.platform_radius[i] * Math.cos(zeta), g.platform_radius[i] * Math.sin(zeta), 0)
        .applyQuaternion(rotation).add(position);
      span(this.cranks[i], drive, tip, 3 * this.thickness);
      span(this.rods[i], tip, joint, 1.5 * this.thickness);
    }
    this.visible(true);
  }
}

export class RobotView {
  constructor(container, geometry) {
    this.container = container;
    this.renderer = new THREE.WebGLRenderer({ antialias: true });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
    container.appendChild(this.renderer.domElement);
    this.scene = new THREE.Scene();
    const reach = Math.max(...geometry.base_radius) * 1.6 + geometry.home.z;
    this.camera = new THREE.PerspectiveCamera(40, 4 / 3, 1, reach * 20);
    this.camera.up.set(0, 0, 1);
    this.camera.position.set(reach * 1.3, -reach * 1.5, reach * 1.0);
    this.controls = new OrbitControls(this.camera, this.renderer.domElement);
    this.controls.target.set(0, 0, geometry.home.z * 0.5);
    this.controls.enableDamping = false;
    this.controls.addEventListener("change", () => { this.dirty = true; });
    this.controls.update();
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x444444, 2.2));
    const sun = new THREE.DirectionalLight(0xffffff, 1.5);
    sun.position.set(200, -300, 500);
    this.scene.add(sun);
    this.base(geometry);
    this.ghost = new Arms(geometry, this.scene, cssColor("--commanded"), 0.4, 1.8);
    this.measured = new Arms(geometry, this.scene, cssColor("--measured"), 1);
    this.dirty = true;
    this.frames = 0;
    new ResizeObserver(() => this.resize()).observe(container);
    matchMedia("(prefers-color-scheme: dark)").addEventListener("change", () => this.recolor());
    this.resize();
  }

  base(g) {
    const radius = Math.max(...g.base_radius) * 1.2;
    this.plate = new THREE.Mesh(new THREE.CylinderGeometry(radius, radius, 4, 48),
      new THREE.MeshStandardMaterial({ color: cssColor("--base"), transparent: true, opacity: 0.5 }));
    this.plate.rotation.x = Math.PI / 2;
    this.plate.position.z = -2;
    this.scene.add(this.plate);
    this.grid = new THREE.GridHelper(radius * 4, 16, cssColor("--line"), cssColor("--line"));
    this.grid.rotation.x = Math.PI / 2;
    this.grid.position.z = -4.5;
    this.scene.add(this.grid);
    this.scene.add(new THREE.AxesHelper(radius * 0.8));  // the base frame: x red, y green, z blue
    const box = new THREE.BoxGeometry(14, 14, 14);
    this.drives = new THREE.MeshStandardMaterial({ color: cssColor("--platform") });
    for (let i = 0; i < 6; i++) {
      const xi = g.drive_angles[i] * DEG;
      const m = new THREE.Mesh(box, this.drives);
      m.position.set(g.base_radius[i] * Math.cos(xi), g.base_radius[i] * Math.sin(xi), g.base_height[i]);
      this.scene.add(m);
    }
  }

  recolor() {
    this.scene.background = cssColor("--bg");
    this.plate.material.color = cssColor("--base");
    this.drives.color = cssColor("--platform");
    this.ghost.material.color = cssColor("--commanded");
    this.measured.material.color = cssColor("--measured");
    this.dirty = true;
  }

  resize() {
    const w = Math.max(this.container.clientWidth, 1), h = Math.max(this.container.clientHeight, 1);
    this.renderer.setSize(w, h, false);
    this.renderer.domElement.style.width = "100%";
    this.renderer.domElement.style.height = "100%";
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.dirty = true;
  }

  update(state) {
    this.measured.update(state.measured);
    this.ghost.update(state.commanded);
    this.dirty = true;
  }

  // Called once per animation frame; renders only when something changed.
  render() {
    if (!this.dirty) return false;
    if (!this.scene.background) this.scene.background = cssColor("--bg");
    this.renderer.render(this.scene, this.camera);
    this.dirty = false;
    this.frames++;
    return true;
  }
}
