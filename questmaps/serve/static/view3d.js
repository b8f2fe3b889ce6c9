// The 3D view: the bundle's stored cloud, coloured by room (label colours, or the query's
// similarity colours), with the current level brought forward. three.js is vendored.
import * as THREE from "three";
import { OrbitControls } from "./vendor/OrbitControls.js";

function hexToRgb(hex) {
  const v = parseInt(hex.slice(1), 16);
  return [((v >> 16) & 255) / 255, ((v >> 8) & 255) / 255, (v & 255) / 255];
}

export async function create3d(container, { state }) {
  const res = await fetch(`/api/cloud?map=${encodeURIComponent(state.mapId)}`);
  if (!res.ok) throw new Error((await res.json()).detail || res.statusText);
  const n = Number(res.headers.get("X-Point-Count"));
  const buf = await res.arrayBuffer();
  const pos = new Float32Array(buf, 0, 3 * n);
  const rid = new Int32Array(buf, 12 * n, n);

  const renderer = new THREE.WebGLRenderer({ antialias: true });
  renderer.setPixelRatio(window.devicePixelRatio);
  renderer.setClearColor(0xf4f4f2);
  container.append(renderer.domElement);
  const scene = new THREE.Scene();
  const camera = new THREE.PerspectiveCamera(50, 1, 0.05, 500);
  camera.up.set(0, 0, 1);

  const geom = new THREE.BufferGeometry();
  geom.setAttribute("position", new THREE.BufferAttribute(pos, 3));
  const colors = new Float32Array(3 * n);
  geom.setAttribute("color", new THREE.BufferAttribute(colors, 3));
  geom.computeBoundingBox();
  const mat = new THREE.PointsMaterial({ size: 0.06, vertexColors: true });
  scene.add(new THREE.Points(geom, mat));

  const box = geom.boundingBox, c = new THREE.Vector3(), size = new THREE.Vector3();
  box.getCenter(c); box.getSize(size);
  const r = Math.max(size.x, size.y, size.z, 1);
  camera.position.set(c.x - 0.6 * r, c.y - 0.9 * r, c.z + 0.9 * r);
  const controls = new OrbitControls(camera, renderer.domElement);
  controls.target.copy(c);
  controls.update();

  const levelOfRoom = new Map(state.map.rooms.map((x) => [x.room_id, x.level]));
  function recolor() {
    const byRoom = new Map();
    for (const room of state.map.rooms) {
      const hex = state.query ? state.query.colors[room.room_id] || "#d1d1d1" : state.map.label_colors[room.label] || "#bdbdbd";
      byRoom.set(room.room_id, hexToRgb(hex));
    }
    const grey = [0.62, 0.62, 0.62];
    for (let i = 0; i < n; i++) {
      let rgb = byRoom.get(rid[i]) || grey;
      const lv = levelOfRoom.get(rid[i]);
      if (lv !== undefined && lv !== state.level) rgb = [0.5 + 0.5 * rgb[0], 0.5 + 0.5 * rgb[1], 0.5 + 0.5 * rgb[2]];
      colors[3 * i] = rgb[0]; colors[3 * i + 1] = rgb[1]; colors[3 * i + 2] = rgb[2];
    }
    geom.attributes.color.needsUpdate = true;
  }
  function resize() {
    const w = container.clientWidth || 800, h = container.clientHeight || 600;
    renderer.setSize(w, h);
    camera.aspect = w / h;
    camera.updateProjectionMatrix();
  }
  recolor();
  resize();
  window.addEventListener("resize", resize);
  renderer.setAnimationLoop(() => { controls.update(); renderer.render(scene, camera); });
  return { count: n, recolor, resize, setLevel: recolor };
}
