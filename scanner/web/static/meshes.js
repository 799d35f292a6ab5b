// Loading meshes with three's own loaders, units, materials (lit, normals, colour, error map).
import * as THREE from 'three';
import { PLYLoader } from 'three/addons/loaders/PLYLoader.js';
import { STLLoader } from 'three/addons/loaders/STLLoader.js';
import { OBJLoader } from 'three/addons/loaders/OBJLoader.js';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';

export const METRES_PER_UNIT = { m: 1, mm: 0.001, cm: 0.01, in: 0.0254 };
export const UNIT_NAMES = { m: 'metres', mm: 'millimetres', cm: 'centimetres', in: 'inches' };

function extension(path) { return path.split('.').pop().toLowerCase(); }

// A THREE.Group of meshes in file units, with `userData.hasColour`.
export async function loadMesh(url, path) {
  const ext = extension(path);
  const group = new THREE.Group();
  let hasColour = false;
  if (ext === 'ply' || ext === 'stl') {
    const loader = ext === 'ply' ? new PLYLoader() : new STLLoader();
    const geometry = await loader.loadAsync(url);
    hasColour = !!geometry.getAttribute('color');
    group.add(new THREE.Mesh(geometry));
  } else if (ext === 'obj') {
    const obj = await new OBJLoader().loadAsync(url);
    obj.traverse((o) => { if (o.isMesh) { hasColour ||= !!o.geometry.getAttribute('color'); group.add(o.clone()); } });
  } else if (ext === 'glb') {
    const gltf = await new GLTFLoader().loadAsync(url);
    gltf.scene.updateMatrixWorld(true);
    gltf.scene.traverse((o) => {
      if (o.isMesh) {
        const geometry = o.geometry.clone().applyMatrix4(o.matrixWorld);
        hasColour ||= !!geometry.getAttribute('color');
        group.add(new THREE.Mesh(geometry));
      }
    });
  } else {
    throw new Error(`cannot show .${ext} files`);
  }
  for (const m of group.children) {
    if (m.geometry.index === null && ext !== 'glb') m.geometry.computeVertexNormals();   // STL: facets
    if (!m.geometry.getAttribute('normal')) m.geometry.computeVertexNormals();
  }
  group.userData.hasColour = hasColour;
  return group;
}

// The bounding box of a group in scene units (metres).
export function boxOf(object) {
  object.updateMatrixWorld(true);
  return new THREE.Box3().setFromObject(object);
}

// Guess the units of a file that does not say: a scan in metres is under 5 m across.
export function guessUnits(group) {
  const size = boxOf(group).getSize(new THREE.Vector3()).length();
  return size > 5 ? 'mm' : 'm';
}

const materials = {
  lit: (colour) => new THREE.MeshStandardMaterial({ color: 0xc8c8c8, roughness: 0.65, metalness: 0.0,
    side: THREE.DoubleSide, vertexColors: false }),
  normals: () => new THREE.MeshNormalMaterial({ side: THREE.DoubleSide }),
  colour: () => new THREE.MeshStandardMaterial({ vertexColors: true, roughness: 0.8, side: THREE.DoubleSide }),
  error: () => new THREE.MeshBasicMaterial({ vertexColors: true, side: THREE.DoubleSide }),
};

export function setShading(group, mode) {
  for (const m of group.children) {
    if (m.material && m.material.dispose) m.material.dispose();
    const geometry = m.geometry;
    if (mode === 'error' && geometry.getAttribute('errorColour')) geometry.setAttribute('color', geometry.getAttribute('errorColour'));
    else if (geometry.userData.fileColour) geometry.setAttribute('color', geometry.userData.fileColour);
    m.material = (materials[mode] || materials.lit)();
  }
}

export function rememberFileColours(group) {
  for (const m of group.children) {
    const c = m.geometry.getAttribute('color');
    if (c) m.geometry.userData.fileColour = c;
  }
}

// Turbo-like ramp, t in [0, 1].
const STOPS = [[0.19, 0.07, 0.23], [0.27, 0.53, 0.98], [0.10, 0.89, 0.71], [0.64, 0.99, 0.24],
  [0.98, 0.73, 0.22], [0.89, 0.27, 0.04], [0.48, 0.02, 0.01]];
export function ramp(t) {
  const x = Math.min(Math.max(t, 0), 1) * (STOPS.length - 1);
  const i = Math.min(Math.floor(x), STOPS.length - 2), f = x - i;
  return STOPS[i].map((a, k) => a + (STOPS[i + 1][k] - a) * f);
}

// Per-vertex error colours (distances in metres, one per vertex of the first mesh); returns false if they do not fit.
export function applyErrorMap(group, distances, maxM) {
  const mesh = group.children[0];
  if (!mesh || mesh.geometry.getAttribute('position').count !== distances.length) return false;
  const colours = new Float32Array(distances.length * 3);
  const c = new THREE.Color();
  for (let i = 0; i < distances.length; i++) {
    c.setRGB(...ramp(distances[i] / maxM), THREE.SRGBColorSpace);   // the legend's colours, in working space
    colours.set([c.r, c.g, c.b], 3 * i);
  }
  const attr = new THREE.BufferAttribute(colours, 3);
  mesh.geometry.setAttribute('errorColour', attr);
  return true;
}

// Small pyramids showing where the camera stood for each view (poses: turntable_from_camera, 4x4 rows).
export function cameraMarkers(stations, size) {
  const group = new THREE.Group();
  for (const st of stations) {
    if (!st.pose) continue;
    const m = new THREE.Matrix4();
    m.set(...st.pose.flat());
    const s = size, d = size * 1.6;
    const corners = [[-s, -s * 0.75, d], [s, -s * 0.75, d], [s, s * 0.75, d], [-s, s * 0.75, d]];
    const pts = [];
    for (const c of corners) pts.push(0, 0, 0, ...c);
    for (let i = 0; i < 4; i++) pts.push(...corners[i], ...corners[(i + 1) % 4]);
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute('position', new THREE.Float32BufferAttribute(pts, 3));
    const lines = new THREE.LineSegments(geometry, new THREE.LineBasicMaterial({ color: 0x6aa9ff }));
    lines.applyMatrix4(m);
    lines.userData.station = st.index;
    group.add(lines);
  }
  return group;
}
