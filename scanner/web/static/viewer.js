// The viewer's page: what the server describes (/api/info), drawn with three.js.
import * as THREE from 'three';
import { View } from './scene.js';
import { METRES_PER_UNIT, UNIT_NAMES, loadMesh, boxOf, guessUnits, setShading, rememberFileColours,
  applyErrorMap, cameraMarkers } from './meshes.js';
import { DistanceTool, updateScaleBar } from './measure.js';
import { showReport, showFacts, showFigures, showStations } from './panels.js';
import { LiveView } from './live.js';

const $ = (id) => document.getElementById(id);

class Viewer {
  constructor() {
    this.view = new View($('view'));
    this.info = null;
    this.current = null;          // {entry, group, units}
    this.truth = null;
    this.cameras = null;
    this.report = null;
    this.loads = 0;
    this.tool = new DistanceTool(this.view, { box: $('readout'), distance: $('distance'), points: $('points') });
    this.tool.targets = () => (this.current ? [this.current.group] : []);
    this.view.onRender(() => updateScaleBar(this.view, document.querySelector('#scalebar .bar'),
      document.querySelector('#scalebar .label')));
    this.ready = new Promise((resolve) => { this._ready = resolve; });
    this.wire();
  }

  status(text, error = false) {
    $('status').textContent = text || '';
    $('status').classList.toggle('error', !!error);
  }

  wire() {
    $('mesh-select').addEventListener('change', (e) => this.show(this.info.meshes[+e.target.value]));
    $('shading').addEventListener('change', () => this.applyShading());
    $('units').addEventListener('change', () => this.applyUnits());
    $('show-truth').addEventListener('change', () => this.toggleTruth());
    $('show-cameras').addEventListener('change', () => { if (this.cameras) { this.cameras.visible = $('show-cameras').checked; this.view.render(); } });
    $('measure').addEventListener('click', () => this.setMeasuring(!this.tool.active));
    $('reset-view').addEventListener('click', () => this.fit());
    window.addEventListener('keydown', (e) => {
      if (e.target.tagName === 'SELECT' || e.target.tagName === 'INPUT') return;
      if (e.key === 'm' || e.key === 'M') this.setMeasuring(!this.tool.active);
      if (e.key === 'r' || e.key === 'R') this.fit();
      if (e.key === 'Escape') this.tool.clear();
    });
  }

  setMeasuring(on) {
    this.tool.setActive(on);
    $('measure').classList.toggle('on', on);
    $('hint').hidden = !on;
  }

  async start() {
    try {
      this.info = await (await fetch('/api/info')).json();
    } catch (e) {
      this.status(`cannot reach the viewer's server: ${e}`, true);
      return;
    }
    $('three-version').textContent = `r${THREE.REVISION}`;
    const info = this.info;
    $('title').textContent = `${info.kind}: ${info.name}`;
    document.title = `scanner: ${info.name}`;
    this.fillMeshes();
    await this.panels();
    if (info.live) {
      this.live = new LiveView(this.view, {
        meshWritten: (path, meta) => this.liveMesh(path, meta),
        finished: (outcome) => this.liveFinished(outcome),
        progressed: () => this.refreshSoon(),
        firstSign: () => { if (!this.current && $('status').textContent.startsWith('waiting')) this.status(''); },
      });
      this.live.start();
    }
    if (info.meshes.length) await this.show(info.meshes[0]);
    else if (!info.live) this.status('nothing to show: no mesh in this folder yet');
    else this.status('waiting for the run to produce something…');
    this._ready();
  }

  fillMeshes() {
    const select = $('mesh-select');
    select.replaceChildren(...this.info.meshes.map((m, i) => {
      const o = document.createElement('option');
      o.value = String(i);
      o.textContent = m.label;
      return o;
    }));
    $('show-truth').parentElement.hidden = !this.info.truth;
    $('shading').querySelector('option[value=error]').disabled = !this.info.truth;
  }

  async panels() {
    const info = this.info;
    if (info.kind === 'demo' && info.report) {
      try {
        this.report = await (await fetch(`/files/${info.report}`)).json();
        showReport($('summary'), this.report);
        $('summary-panel').hidden = false;
      } catch (e) { /* a report being written */ }
    }
    if (info.kind === 'session') {
      showFacts($('summary'), [['method', info.method], ['stations', info.stations.length],
        ['captured', info.stations.filter((s) => s.captured).length], ['camera', info.camera_size && info.camera_size.join(' x ')],
        ['created', info.created]]);
      $('summary-panel').hidden = false;
    }
    const session = info.kind === 'session' ? info : (info.sessions || [])[0];
    if (session && session.stations.length) {
      this.session = session;
      this.select = showStations($('stations'), $('turntable'), session.stations, (i) => this.selectStation(i));
      $('stations-panel').hidden = false;
    }
    const figures = info.figures || (info.previews || []).map((p) => ({ path: p, label: p.split('/').pop() }));
    if (figures.length) { showFigures($('figures'), figures); $('figures-panel').hidden = false; }
  }

  // While a run goes on: describe the folder again (stations captured, scans made), at most every 2 s.
  refreshSoon() {
    if (this.refreshTimer) return;
    this.refreshTimer = setTimeout(async () => {
      this.refreshTimer = null;
      try {
        const info = await (await fetch('/api/info')).json();
        this.info = { ...info, meshes: this.info.meshes.length >= info.meshes.length ? this.info.meshes : info.meshes };
        await this.panels();
        if (this.selected !== undefined && this.select) this.select(this.selected);
      } catch (e) { /* the next progress event tries again */ }
    }, 2000);
  }

  // A view chosen in the list or on the turntable: highlight it and look at the model from where its camera stood.
  selectStation(index) {
    if (this.select) this.select(index);
    this.selected = index;
    if (this.cameras) {
      for (const c of this.cameras.children) c.material.color.set(c.userData.station === index ? 0xffb000 : 0x6aa9ff);
    }
    const st = this.session && this.session.stations.find((s) => s.index === index);
    if (st && st.pose && this.current) {
      const box = boxOf(this.current.group);
      const eye = new THREE.Vector3(st.pose[0][3], st.pose[1][3], st.pose[2][3]);
      this.fit(eye.sub(box.getCenter(new THREE.Vector3())));
    }
    this.view.render();
  }

  unitsOf(entry, group) {
    const chosen = $('units').value;
    if (chosen !== 'file') return { units: chosen, note: `units: ${UNIT_NAMES[chosen]} (chosen)` };
    if (entry.units) return { units: entry.units, note: `file in ${UNIT_NAMES[entry.units] || entry.units}; shown in mm` };
    const guess = guessUnits(group);
    return { units: guess, note: `units not recorded in the file: taken as ${UNIT_NAMES[guess]}` };
  }

  async show(entry) {
    const n = ++this.loads;
    this.status(`loading ${entry.label}…`);
    let group;
    try {
      group = await loadMesh(`/files/${entry.path}`, entry.path);
    } catch (e) {
      this.status(`cannot load ${entry.path}: ${e.message || e}`, true);
      return;
    }
    if (n !== this.loads) return;          // another mesh was chosen meanwhile
    if (this.current) { this.view.scene.remove(this.current.group); }
    rememberFileColours(group);
    this.current = { entry, group, errorLoaded: false };
    this.view.scene.add(group);
    this.applyUnits(false);
    $('shading').value = group.userData.hasColour ? 'colour' : 'lit';
    $('shading').querySelector('option[value=colour]').disabled = !group.userData.hasColour;
    await this.applyShading();
    if (this.live) this.live.hidePoints();
    this.tool.clear();
    this.fit();
    this.showCameras();
    this.status('');
    document.body.dataset.mesh = entry.path;
    document.body.dataset.vertices = String(group.children.reduce((s, m) => s + m.geometry.getAttribute('position').count, 0));
  }

  applyUnits(refit = true) {
    if (!this.current) return;
    const { units, note } = this.unitsOf(this.current.entry, this.current.group);
    const s = METRES_PER_UNIT[units] || 1;
    this.current.group.scale.setScalar(s);
    this.current.units = units;
    $('units-note').textContent = note;
    if (refit) this.fit(); else this.view.render();
  }

  async applyShading() {
    if (!this.current) return;
    const mode = $('shading').value;
    $('legend').hidden = mode !== 'error';
    if (mode === 'error' && !this.current.errorLoaded) {
      const ok = await this.loadErrorMap();
      if (!ok) { $('shading').value = 'lit'; $('legend').hidden = true; }
    }
    setShading(this.current.group, $('shading').value);
    this.view.render();
  }

  async loadErrorMap() {
    const entry = this.current.entry;
    this.status('measuring each vertex against the ground truth…');
    try {
      const r = await fetch(`/api/error/${entry.path}`);
      if (!r.ok) throw new Error((await r.json()).error);
      const d = new Float32Array(await r.arrayBuffer());
      const threshold = this.report && this.report.accuracy ? this.report.accuracy.threshold_m : null;
      const sorted = Float32Array.from(d).sort();
      const p95 = sorted[Math.floor(sorted.length * 0.95)] || 1e-3;
      const max = threshold || p95;
      if (!applyErrorMap(this.current.group, d, max)) throw new Error('the error map does not match the mesh');
      this.current.errorLoaded = true;
      const median = sorted[Math.floor(sorted.length / 2)];
      document.querySelector('#legend .lo').textContent = '0';
      document.querySelector('#legend .hi').textContent = `${(max * 1000).toFixed(2)} mm`;
      document.querySelector('#legend .what').textContent =
        `distance of each vertex to the true surface (median ${(median * 1000).toFixed(3)} mm)`;
      $('legend').dataset.medianMm = String(median * 1000);
      this.status('');
      return true;
    } catch (e) {
      this.status(`no error map: ${e.message || e}`, true);
      return false;
    }
  }

  async toggleTruth() {
    if ($('show-truth').checked && !this.truth) {
      const group = await loadMesh(`/files/${this.info.truth}`, this.info.truth);
      for (const m of group.children) {
        m.material = new THREE.MeshBasicMaterial({ color: 0xff66cc, wireframe: true, transparent: true, opacity: 0.25 });
      }
      this.truth = group;
      this.view.scene.add(group);
    }
    if (this.truth) this.truth.visible = $('show-truth').checked;
    this.view.render();
  }

  showCameras() {
    if (this.cameras || !this.session) return;
    const box = boxOf(this.current.group);
    const size = Math.max(box.getSize(new THREE.Vector3()).length() / 40, 0.002);
    this.cameras = cameraMarkers(this.session.stations, size);
    this.cameras.visible = $('show-cameras').checked;
    this.view.scene.add(this.cameras);
  }

  fit(direction) {
    if (!this.current) return;
    this.view.fit(boxOf(this.current.group), direction);
  }

  // Named views for people and tests: 'front' looks along +y, 'top' down the axis.
  setView(name) {
    const dirs = { front: new THREE.Vector3(0, -1, 0), back: new THREE.Vector3(0, 1, 0), left: new THREE.Vector3(-1, 0, 0),
      right: new THREE.Vector3(1, 0, 0), top: new THREE.Vector3(0, -1e-3, 1), default: undefined };
    this.fit(dirs[name]);
  }

  liveMesh(path, meta) {
    const other = meta && meta.calibration && meta.calibration !== 'session';
    const entry = { path, label: `${path}${other ? ` (with the ${meta.calibration} calibration)` : ''}`, role: 'live', units: 'm' };
    $('title').textContent = `${this.info.kind}: ${this.info.name}, latest mesh ${entry.label}`;
    this.show(entry);
  }

  async liveFinished(outcome) {
    this.info = { ...(await (await fetch('/api/info')).json()) };
    $('title').textContent = `${this.info.kind}: ${this.info.name}`;
    this.fillMeshes();
    await this.panels();
    if (outcome === 'finished' && this.info.meshes.length) await this.show(this.info.meshes[0]);
    document.body.dataset.finished = outcome;
  }
}

const viewer = new Viewer();
window.scannerViewer = {
  viewer,
  ready: viewer.ready,
  toScreen: (p) => viewer.view.toScreen(p),
  setView: (name) => { viewer.setView(name); viewer.view.renderNow(); },
  measurement: () => viewer.tool.last,
  metresPerPixel: () => viewer.view.metresPerPixel(),
  boundsMetres: () => {
    if (!viewer.current) return null;
    const b = boxOf(viewer.current.group);
    return { min: b.min.toArray(), max: b.max.toArray() };
  },
};
viewer.start();
