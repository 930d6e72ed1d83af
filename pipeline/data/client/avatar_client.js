// The real-client side of pipeline.client: three.js set up the way a web avatar viewer is
// (GLTFLoader with KTX2Loader, MeshoptDecoder and DRACOLoader, a key/fill/ambient rig), shared
// by the benchmark/test harness and report.html's viewer so both measure and show the same
// thing.  Written by this project; three.js itself is inlined from its npm package at run time.
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { KTX2Loader } from 'three/addons/loaders/KTX2Loader.js';
import { DRACOLoader } from 'three/addons/loaders/DRACOLoader.js';
import { MeshoptDecoder } from 'three/addons/libs/meshopt_decoder.module.js';

export { THREE };

// Blob URLs of the decoder files (basis transcoder, Draco decoder) the page inlined: loaders
// fetch them by path, and a page opened from file:// may fetch blob: URLs only.
export function assetManager(assets) {
  const manager = new THREE.LoadingManager();
  manager.setURLModifier((url) => assets[url] || url);
  return manager;
}

// One loader for every encoding the pipeline writes: KTX2 (Basis), meshopt, Draco.
export function makeLoader(renderer, assets) {
  const manager = assetManager(assets);
  const loader = new GLTFLoader(manager);
  const ktx2 = new KTX2Loader(manager).setTranscoderPath('basis/').detectSupport(renderer);
  const draco = new DRACOLoader(manager).setDecoderPath('draco/');
  loader.setKTX2Loader(ktx2).setMeshoptDecoder(MeshoptDecoder).setDRACOLoader(draco);
  return loader;
}

export function parseGLB(loader, buffer) {
  return new Promise((resolve, reject) => loader.parse(buffer, '', resolve, reject));
}

export function makeRenderer(canvas, width, height) {
  const renderer = new THREE.WebGLRenderer({ canvas, antialias: false, preserveDrawingBuffer: true });
  renderer.setPixelRatio(1);
  renderer.setSize(width, height, false);
  renderer.setClearColor(0xe8ebef, 1);
  return renderer;
}

// The scene a viewer shows: the avatar, three lights (key, fill, ambient), a camera framing it.
export function makeStage(gltf, aspect) {
  const scene = new THREE.Scene();
  scene.add(gltf.scene);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x554433, 0.9));
  const key = new THREE.DirectionalLight(0xffffff, 2.2);
  key.position.set(1.5, 2.5, 3);
  const fill = new THREE.DirectionalLight(0xdde6ff, 0.8);
  fill.position.set(-2.5, 1, 2);
  scene.add(key, fill);
  gltf.scene.updateMatrixWorld(true);
  const box = new THREE.Box3().setFromObject(gltf.scene);
  const size = box.getSize(new THREE.Vector3());
  const center = box.getCenter(new THREE.Vector3());
  const camera = new THREE.PerspectiveCamera(30, aspect, size.y / 100, size.y * 20);
  const dist = (0.55 * Math.max(size.y, size.x / aspect)) / Math.tan(THREE.MathUtils.degToRad(15));
  camera.position.set(center.x, center.y, center.z + dist);
  camera.lookAt(center);
  return { scene, camera, center, height: size.y };
}

// Waits until the GPU has finished the frame (a 1-pixel readPixels cannot return earlier), so
// a frame's time is its real cost and not only the time to queue its commands.
export function syncFrame(renderer) {
  const gl = renderer.getContext();
  const px = new Uint8Array(4);
  gl.finish();
  gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
}

export function readPixels(renderer) {
  const gl = renderer.getContext();
  const w = gl.drawingBufferWidth, h = gl.drawingBufferHeight;
  const px = new Uint8Array(w * h * 4);
  gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, px);
  return px;
}

// glTF node index -> Object3D, so poses baked per node index (by the Python animation
// runtime, from each avatar's own skeleton) land on the right bones whatever three.js named them.
export function nodeObjects(gltf) {
  const out = new Map();
  gltf.scene.traverse((o) => {
    const a = gltf.parser.associations.get(o);
    if (a && a.nodes !== undefined && !out.has(a.nodes)) out.set(a.nodes, o);
  });
  return out;
}

const WAVE_BONES = [/upper_?arm|upperarm01|shoulder/i, /lower_?arm|forearm|lowerarm01/i, /spine|chest/i, /neck|head$/i];

// Arm, spine and neck bones of the avatar's skeletons, for the built-in wave: the same joints
// on every version of an avatar, found by name (gltfpack and our ops keep joint names).
export function waveBones(gltf) {
  const bones = new Set();
  gltf.scene.traverse((o) => { if (o.isSkinnedMesh) o.skeleton.bones.forEach((b) => bones.add(b)); });
  const picked = [...bones].filter((b) => WAVE_BONES.some((re) => re.test(b.name)));
  return picked.map((b) => ({ bone: b, rest: b.quaternion.clone() }));
}

const _q = new THREE.Quaternion();
const _axis = new THREE.Vector3();

// A simple built-in motion: every picked bone swings about its local x and z by up to ~25 degrees.
export function wave(bones, t) {
  bones.forEach(({ bone, rest }, i) => {
    const a = 0.45 * Math.sin(2.0 * t + i * 0.7);
    _axis.set(Math.cos(i), 0.3, Math.sin(i)).normalize();
    bone.quaternion.copy(rest).multiply(_q.setFromAxisAngle(_axis, a));
  });
}

// What a frame's cost depends on, per model: material features three.js pays for (BLEND,
// double-sided BLEND drawn in two passes, transmission), texture sizes, vertices (and how many
// carry morph targets: three.js morphs every vertex of a mesh that has any), bones.
export function describe(gltf) {
  const mats = new Map(), texs = new Map();
  let morphs = 0, bones = new Set(), meshes = 0, vertices = 0, morphVertices = 0;
  gltf.scene.traverse((o) => {
    if (!o.isMesh) return;
    meshes += 1;
    const ms = Array.isArray(o.material) ? o.material : [o.material];
    ms.forEach((m) => {
      mats.set(m.uuid, { name: m.name, type: m.type, transparent: m.transparent, alphaTest: m.alphaTest,
        side: m.side === THREE.DoubleSide ? 'double' : 'front', transmission: m.transmission || 0 });
      for (const k of ['map', 'normalMap', 'roughnessMap', 'metalnessMap', 'emissiveMap', 'aoMap', 'alphaMap']) {
        const t = m[k];
        if (t && t.image) texs.set(t.uuid, { slot: k, width: t.image.width, height: t.image.height });
      }
    });
    const ma = o.geometry.morphAttributes.position, n = o.geometry.attributes.position.count;
    morphs = Math.max(morphs, ma ? ma.length : 0);
    vertices += n;
    if (ma && ma.length) morphVertices += n;
    if (o.isSkinnedMesh) o.skeleton.bones.forEach((b) => bones.add(b.uuid));
  });
  const tex = [...texs.values()];
  return { meshes, materials: [...mats.values()], textures: tex, texels: tex.reduce((s, t) => s + t.width * t.height, 0),
    max_morph_targets: morphs, vertices, morph_vertices: morphVertices, bones: bones.size };
}
