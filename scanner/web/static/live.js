// Live progress: server-sent events from the running scan or demo update the page without reloading.
import * as THREE from 'three';

function fmt(t) {
  const count = t.total != null ? `${t.done}/${t.total}` : `${t.elapsed_s.toFixed(0)} s`;
  const info = Object.entries(t.info || {}).map(([k, v]) => (k === 'step' ? v : `${k} ${typeof v === 'number' ? +v.toFixed(2) : v}`)).join(', ');
  const unit = t.total != null && t.unit ? ` ${t.unit}s` : '';
  return `${t.label}: ${count}${unit}${info ? ` (${info})` : ''}`;
}

export class LiveView {
  constructor(view, hooks) {
    this.view = view;
    this.hooks = hooks;          // {meshWritten(path, info), finished(outcome), progressed(), firstSign()}
    this.versions = {};
    this.points = null;
    this.pointsBusy = false;
    this.snapshots = 0;
    this.el = {
      panel: document.getElementById('live-panel'), state: document.getElementById('live-state'),
      tasks: document.getElementById('live-tasks'), station: document.getElementById('live-station'),
      frame: document.getElementById('live-frame'), decoded: document.getElementById('live-decoded'),
      model: document.getElementById('live-model'), notes: document.getElementById('live-notes'),
    };
    this.el.panel.hidden = false;
  }

  start() {
    this.source = new EventSource('/live/events');
    this.source.onmessage = (e) => this.update(JSON.parse(e.data));
    this.source.onerror = () => { if (!this.finished) this.el.state.textContent = '(connection lost; retrying)'; };
  }

  update(s) {
    this.snapshots += 1;
    document.body.dataset.liveSeq = String(s.seq);
    this.el.state.textContent = s.finished ? `(${s.outcome})` : `(running, ${s.elapsed_s.toFixed(0)} s)`;
    const tasks = this.el.tasks;
    tasks.replaceChildren();
    for (const t of s.tasks) {
      const div = document.createElement('div');
      div.className = 'task';
      div.dataset.stage = t.stage;
      const label = document.createElement('span');
      label.className = 'label';
      label.textContent = fmt(t);
      const bar = document.createElement('progress');
      if (t.total) { bar.max = t.total; bar.value = t.done; }
      div.append(label, bar);
      div.style.marginLeft = `${t.depth * 10}px`;
      tasks.append(div);
    }
    for (const t of s.finished_tasks.slice(-4).reverse()) {
      const div = document.createElement('div');
      div.className = 'task done';
      div.textContent = `${t.failed ? 'failed' : 'done'}: ${t.label} (${t.elapsed_s.toFixed(1)} s)`;
      tasks.append(div);
    }
    const station = s.tasks.map((t) => t.info && t.info.station).filter((v) => v !== undefined).pop();
    const angle = s.tasks.map((t) => t.info && t.info.angle_deg).filter((v) => v !== undefined).pop();
    this.el.station.textContent = station !== undefined ? `station ${station}${angle !== undefined ? ` at ${angle.toFixed(1)}°` : ''}` : '';
    this.el.station.dataset.station = station !== undefined ? String(station) : '';
    this.el.notes.replaceChildren(...s.notes.map((n) => { const li = document.createElement('li'); li.textContent = n; return li; }));
    const a = s.artifacts || {};
    const progress = s.finished_tasks.length + s.tasks.map((t) => t.done).join(',');
    if (progress !== this.lastProgress) { this.lastProgress = progress; this.hooks.progressed(); }
    if (Object.keys(a).length) this.hooks.firstSign();
    if (this.changed(a, 'frame')) this.el.frame.src = `/live/frame.png?v=${a.frame.version}`;
    if (this.changed(a, 'decoded_map')) this.el.decoded.src = `/live/decoded_map.png?v=${a.decoded_map.version}`;
    if (this.changed(a, 'points')) this.loadPoints(a.points);
    if (this.changed(a, 'mesh')) this.hooks.meshWritten(a.mesh.path, a.mesh.info);
    if (s.finished && !this.finished) {
      this.finished = true;
      this.source.close();
      this.hooks.finished(s.outcome);
    }
  }

  changed(artifacts, name) {
    const a = artifacts[name];
    if (!a || this.versions[name] === a.version) return false;
    this.versions[name] = a.version;
    return true;
  }

  async loadPoints(info) {
    if (this.pointsBusy) { this.pointsAgain = info; return; }
    this.pointsBusy = true;
    try {
      const buf = await (await fetch(`/live/points.bin?v=${info.version}`)).arrayBuffer();
      const xyz = new Float32Array(buf);
      if (this.points) { this.view.scene.remove(this.points); this.points.geometry.dispose(); }
      const geometry = new THREE.BufferGeometry();
      geometry.setAttribute('position', new THREE.BufferAttribute(xyz, 3));
      this.points = new THREE.Points(geometry, new THREE.PointsMaterial({ color: 0x7fd4ff, size: 2, sizeAttenuation: false }));
      this.view.scene.add(this.points);
      this.el.model.textContent = `growing model: ${xyz.length / 3} points`;
      this.el.model.dataset.points = String(xyz.length / 3);
      if (!this.fitted && xyz.length > 300) { this.fitted = true; geometry.computeBoundingBox(); this.view.fit(geometry.boundingBox); }
      this.view.render();
    } finally {
      this.pointsBusy = false;
      if (this.pointsAgain) { const again = this.pointsAgain; this.pointsAgain = null; this.loadPoints(again); }
    }
  }

  hidePoints() {
    if (this.points) { this.points.visible = false; this.view.render(); }
  }
}
