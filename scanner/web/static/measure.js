// The distance tool: click two points on the surface, read the distance between them in millimetres.
import * as THREE from 'three';

export class DistanceTool {
  constructor(view, readout) {
    this.view = view;
    this.readout = readout;        // {distance, points, box}
    this.active = false;
    this.points = [];
    this.targets = () => [];
    this.group = new THREE.Group();
    this.group.renderOrder = 10;
    view.scene.add(this.group);
    this.last = null;              // {a, b, mm} of the latest measurement (metres, scene frame)
    let down = null;
    const canvas = view.canvas;
    canvas.addEventListener('pointerdown', (e) => { down = { x: e.clientX, y: e.clientY }; });
    canvas.addEventListener('pointerup', (e) => {
      if (!this.active || !down || e.button !== 0) return;
      const moved = Math.hypot(e.clientX - down.x, e.clientY - down.y);
      down = null;
      if (moved <= 3) this.click(e.clientX, e.clientY);
    });
  }

  setActive(on) {
    this.active = on;
    if (!on) this.clear();
  }

  clear() {
    this.points = [];
    this.group.clear();
    this.readout.box.hidden = true;
    this.view.render();
  }

  // Pick the surface under client point (x, y); the second pick completes a measurement.
  click(x, y) {
    const hit = this.view.pick(x, y, this.targets());
    if (!hit) return null;
    if (this.points.length === 2) this.clear();
    this.points.push(hit.point.clone());
    const size = this.view.radius / 120;
    const dot = new THREE.Mesh(new THREE.SphereGeometry(size, 12, 8),
      new THREE.MeshBasicMaterial({ color: 0xffb000, depthTest: false }));
    dot.position.copy(hit.point);
    this.group.add(dot);
    if (this.points.length === 2) {
      const [a, b] = this.points;
      const line = new THREE.Line(new THREE.BufferGeometry().setFromPoints([a, b]),
        new THREE.LineBasicMaterial({ color: 0xffb000, depthTest: false }));
      this.group.add(line);
      const mm = a.distanceTo(b) * 1000;
      this.last = { a: a.toArray(), b: b.toArray(), mm };
      this.readout.distance.textContent = `${mm.toFixed(2)} mm`;
      this.readout.distance.dataset.mm = String(mm);
      const f = (p) => p.toArray().map((v) => (v * 1000).toFixed(1)).join(', ');
      this.readout.points.textContent = `from (${f(a)}) to (${f(b)}) mm`;
      this.readout.box.hidden = false;
    }
    this.view.render();
    return hit.point.toArray();
  }
}

// A scale bar of a round length (1, 2 or 5 x 10^k mm) about 120 px long, at the orbit target's depth.
export function updateScaleBar(view, bar, label) {
  const mPerPx = view.metresPerPixel();
  if (!isFinite(mPerPx) || mPerPx <= 0) return;
  const want = mPerPx * 120 * 1000;            // mm
  const p = Math.pow(10, Math.floor(Math.log10(want)));
  const nice = [5, 2, 1].map((k) => k * p).find((v) => v <= want) || p;
  bar.style.width = `${nice / 1000 / mPerPx}px`;
  label.textContent = nice >= 10 ? `${nice.toFixed(0)} mm` : `${+nice.toPrecision(3)} mm`;
  label.dataset.mm = String(nice);
}
