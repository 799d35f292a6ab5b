// The 3D view: renderer, camera (z up, the turntable frame), orbit controls, lights; renders on demand.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

export class View {
  constructor(canvas) {
    this.canvas = canvas;
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(window.devicePixelRatio || 1);
    this.scene = new THREE.Scene();
    this.background = new THREE.Color(0x1d2023);
    this.scene.background = this.background;
    this.camera = new THREE.PerspectiveCamera(35, 1, 0.001, 100);
    this.camera.up.set(0, 0, 1);
    this.camera.position.set(0.5, -0.5, 0.4);
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x404040, 1.2));
    this.headlight = new THREE.DirectionalLight(0xffffff, 1.8);
    this.camera.add(this.headlight);
    this.headlight.position.set(0.3, 0.5, 1);
    this.scene.add(this.camera);
    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.enableDamping = false;
    this.controls.screenSpacePanning = true;
    this.controls.addEventListener('change', () => this.render());
    this.listeners = [];
    this.radius = 0.1;
    this._pending = false;
    new ResizeObserver(() => this.resize()).observe(canvas);
    this.resize();
  }

  resize() {
    const w = this.canvas.clientWidth, h = this.canvas.clientHeight;
    if (!w || !h) return;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.render();
  }

  onRender(fn) { this.listeners.push(fn); }

  render() {
    if (this._pending) return;
    this._pending = true;
    requestAnimationFrame(() => this.renderNow());
  }

  renderNow() {
    this._pending = false;
    this.renderer.render(this.scene, this.camera);
    for (const fn of this.listeners) fn();
  }

  // Fit a bounding box (metres) into view, looking from a direction (default: front-left, above).
  fit(box, direction = new THREE.Vector3(0.6, -1.0, 0.55)) {
    if (box.isEmpty()) return;
    const centre = box.getCenter(new THREE.Vector3());
    const sphere = box.getBoundingSphere(new THREE.Sphere());
    this.radius = Math.max(sphere.radius, 1e-4);
    const fov = THREE.MathUtils.degToRad(this.camera.fov);
    const dist = this.radius / Math.sin(Math.min(fov, fov * this.camera.aspect) / 2) * 1.05;
    this.camera.near = dist / 100;
    this.camera.far = dist * 100;
    this.camera.position.copy(centre).add(direction.clone().normalize().multiplyScalar(dist));
    this.camera.updateProjectionMatrix();
    this.controls.target.copy(centre);
    this.controls.update();
    this.render();
  }

  // Metres per CSS pixel at the orbit target's distance.
  metresPerPixel() {
    const d = this.camera.position.distanceTo(this.controls.target);
    return 2 * d * Math.tan(THREE.MathUtils.degToRad(this.camera.fov) / 2) / this.canvas.clientHeight;
  }

  // Client (CSS pixel) coordinates of a point in the scene.
  toScreen(p) {
    const v = new THREE.Vector3(p[0], p[1], p[2]).project(this.camera);
    const r = this.canvas.getBoundingClientRect();
    return { x: r.left + (v.x + 1) / 2 * r.width, y: r.top + (1 - v.y) / 2 * r.height, depth: v.z };
  }

  // The first intersection of the ray through client point (x, y) with `objects`.
  pick(x, y, objects) {
    const r = this.canvas.getBoundingClientRect();
    const ndc = new THREE.Vector2((x - r.left) / r.width * 2 - 1, -((y - r.top) / r.height) * 2 + 1);
    const ray = new THREE.Raycaster();
    ray.setFromCamera(ndc, this.camera);
    const hits = ray.intersectObjects(objects, true);
    return hits.length ? hits[0] : null;
  }
}
