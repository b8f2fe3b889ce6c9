// The floor plan: rooms' polygons over the level's raster, doorways, labels, the route, a scale
// bar, pan and zoom. World metres map to SVG units with y flipped (SVG y grows downwards).
import { $, el, state } from "./common.js";

export function setLevel(k) {
  state.level = k;
  for (const b of $("levels").children) b.classList.toggle("active", Number(b.dataset.level) === k);
  const t0 = performance.now();
  drawPlan();
  window.__qm.timings.draw_ms = performance.now() - t0;
  if (state.view3d) state.view3d.setLevel(k);
}

function ringPath(ring) {
  let d = "";
  for (let i = 0; i < ring.length; i++) d += `${i ? "L" : "M"}${ring[i][0].toFixed(3)} ${(-ring[i][1]).toFixed(3)}`;
  return d + "Z";
}

function geomPath(g) {
  const polys = g.type === "Polygon" ? [g.coordinates] : g.type === "MultiPolygon" ? g.coordinates : [];
  return polys.map((p) => p.map(ringPath).join("")).join("");
}

function roomFill(r) {
  if (state.query) return state.query.colors[r.room_id] || "#d1d1d1";
  return state.map.label_colors[r.label] || "#bdbdbd";
}

export function drawPlan() {
  const m = state.map, k = state.level;
  const rooms = m.rooms.filter((r) => r.level === k);
  const lv = m.levels.find((l) => l.index === k);
  const roomsLayer = $("rooms-layer"), labels = $("labels-layer"), doors = $("doors-layer");
  const roomFrag = document.createDocumentFragment(), labelFrag = document.createDocumentFragment();
  for (const r of rooms) {
    roomFrag.append(el("svg:path", { d: geomPath(r.geometry), class: "room", "data-room-id": r.room_id, fill: roomFill(r) }));
    const [x, y] = r.centroid;
    const ring = r.geometry.type === "Polygon" ? r.geometry.coordinates[0] : [[x, y]];
    let x0 = Infinity, x1 = -Infinity;
    for (const c of ring) { x0 = Math.min(x0, c[0]); x1 = Math.max(x1, c[0]); }
    const t = el("svg:text", { x, y: -y, "data-room-id": r.room_id, "data-w": x1 - x0 });
    t.append(el("svg:tspan", { x, dy: "-0.55em" }, r.label));
    t.append(el("svg:tspan", { x, dy: "1.2em", class: "rid" }, scoreText(r.room_id)));
    labelFrag.append(t);
  }
  const raster = $("raster-layer");
  raster.replaceChildren();
  if (lv && lv.raster) {
    const g = lv.raster, q = new URLSearchParams({ map: state.mapId });
    raster.append(el("svg:image", { href: `/api/levels/${k}/raster.png?${q}`, x: g.x0, y: -(g.y0 + g.height_m),
      width: g.width_m, height: g.height_m, preserveAspectRatio: "none", class: "raster" }));
  }
  roomsLayer.replaceChildren(roomFrag);
  labels.replaceChildren(labelFrag);
  const doorFrag = document.createDocumentFragment();
  for (const d of m.doorways.filter((d) => d.level === k)) {
    if (d.geometry && d.geometry.coordinates && d.geometry.coordinates.length) {
      doorFrag.append(el("svg:path", { d: geomPath(d.geometry), class: "door", "data-door-id": d.transition_id }));
    }
  }
  doors.replaceChildren(doorFrag);
  if (!state.view || state.view.level !== k) {
    const b = lv && lv.bounds ? lv.bounds : [0, 0, 10, 10];
    const pad = 0.05 * Math.max(b[2] - b[0], b[3] - b[1], 1);
    state.view = { level: k, x: b[0] - pad, y: -b[3] - pad, w: b[2] - b[0] + 2 * pad, h: b[3] - b[1] + 2 * pad };
  }
  drawRoute();
  markRooms();
  applyView();
}

function scoreText(id) {
  const s = state.query && state.query.scores[id];
  return `#${id}` + (s !== undefined && s !== null ? ` · ${s.toFixed(2)}` : "");
}

// a new query on the level shown: new fills and scores on the elements already drawn
export function recolorPlan() {
  const t0 = performance.now();
  for (const p of $("rooms-layer").children) p.setAttribute("fill", roomFill(state.rooms.get(Number(p.dataset.roomId))));
  for (const t of $("labels-layer").children) t.lastChild.textContent = scoreText(Number(t.dataset.roomId));
  markRooms();
  window.__qm.timings.recolor_ms = performance.now() - t0;
}

export function markRooms() {
  const best = state.query && state.query.rooms.length ? state.query.rooms[0].room_id : null;
  const onRoute = new Set(state.route && state.route.route ? state.route.route.rooms : []);
  for (const p of $("rooms-layer").children) {
    const id = Number(p.dataset.roomId);
    p.classList.toggle("best", id === best);
    p.classList.toggle("selected", id === state.selected);
    p.classList.toggle("on-route", onRoute.has(id) && id !== best);
  }
}

export function applyView() {
  const svg = $("plan"), v = state.view;
  const W = svg.clientWidth || 800, H = svg.clientHeight || 600;
  // keep the aspect ratio: grow the view box along the short side
  const s = Math.max(v.w / W, v.h / H);
  const w = W * s, h = H * s, x = v.x + (v.w - w) / 2, y = v.y + (v.h - h) / 2;
  svg.setAttribute("viewBox", `${x} ${y} ${w} ${h}`);
  state.pxPerM = 1 / s;
  // labels only where a room is wide enough on screen
  const labels = $("labels-layer");
  labels.setAttribute("font-size", 13 / state.pxPerM);
  labels.setAttribute("stroke-width", 3 / state.pxPerM);
  for (const t of labels.children) t.classList.toggle("small", Number(t.dataset.w) * state.pxPerM < 64);
  svg.classList.add("hide-labels");
  drawScaleBar();
}

function drawScaleBar() {
  const target = 120 / state.pxPerM; // metres under ~120 px
  const pow = Math.pow(10, Math.floor(Math.log10(target)));
  const nice = [1, 2, 5, 10].map((f) => f * pow).filter((v) => v <= target).pop() || pow;
  $("scalebar-bar").style.width = `${nice * state.pxPerM}px`;
  $("scalebar-text").textContent = nice >= 1 ? `${nice} m` : `${Math.round(nice * 100)} cm`;
}

function svgPoint(evt) {
  const svg = $("plan"), vb = svg.viewBox.baseVal, r = svg.getBoundingClientRect();
  return [vb.x + (evt.clientX - r.left) / r.width * vb.width, vb.y + (evt.clientY - r.top) / r.height * vb.height];
}

// one tooltip for the whole plan (a <title> per room costs thousands of nodes on big maps)
function tooltipText(target) {
  if (target.classList.contains("room")) {
    const r = state.rooms.get(Number(target.dataset.roomId));
    const s = state.query && state.query.scores[r.room_id];
    return `#${r.room_id} ${r.label} · ${r.area_m2.toFixed(1)} m² · ${r.num_objects} objects` + (s != null ? ` · similarity ${s.toFixed(3)}` : "");
  }
  if (target.classList.contains("door")) {
    const d = state.map.doorways.find((x) => x.transition_id === Number(target.dataset.doorId));
    return `doorway ${d.transition_id}: rooms ${d.room_a ?? "-"} / ${d.room_b ?? "-"}`;
  }
  return "";
}

export function setupPanZoom(onRoomClick) {
  const svg = $("plan"), tip = $("tip");
  svg.addEventListener("pointermove", (e) => {
    const text = e.target.classList ? tooltipText(e.target) : "";
    tip.hidden = !text;
    if (!text) return;
    tip.textContent = text;
    const box = svg.getBoundingClientRect();
    const x = e.clientX - box.left, y = e.clientY - box.top;  // keep the tip inside the plan
    tip.style.left = `${x + 14 + tip.offsetWidth > box.width ? x - 14 - tip.offsetWidth : x + 14}px`;
    tip.style.top = `${y + 14 + tip.offsetHeight > box.height ? y - 14 - tip.offsetHeight : y + 14}px`;
  });
  svg.addEventListener("pointerleave", () => { tip.hidden = true; });
  let drag = null;
  svg.addEventListener("wheel", (e) => {
    e.preventDefault();
    const f = Math.exp(e.deltaY * 0.0015), [px, py] = svgPoint(e), vb = svg.viewBox.baseVal;
    state.view = { level: state.level, x: px - (px - vb.x) * f, y: py - (py - vb.y) * f, w: vb.width * f, h: vb.height * f };
    applyView();
  }, { passive: false });
  svg.addEventListener("pointerdown", (e) => { drag = { x: e.clientX, y: e.clientY, moved: false }; });
  window.addEventListener("pointermove", (e) => {
    if (!drag) return;
    const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    if (!drag.moved && Math.hypot(dx, dy) < 4) return;
    drag.moved = true;
    svg.classList.add("dragging");
    const vb = svg.viewBox.baseVal, r = svg.getBoundingClientRect();
    state.view = { level: state.level, x: vb.x - dx / r.width * vb.width, y: vb.y - dy / r.height * vb.height, w: vb.width, h: vb.height };
    drag.x = e.clientX; drag.y = e.clientY;
    applyView();
  });
  window.addEventListener("pointerup", (e) => {
    const wasDrag = drag && drag.moved;
    drag = null;
    svg.classList.remove("dragging");
    if (!wasDrag && e.target.classList && e.target.classList.contains("room")) onRoomClick(Number(e.target.dataset.roomId));
  });
  window.addEventListener("resize", () => state.view && applyView());
}

export function drawRoute() {
  const layer = $("route-layer");
  layer.replaceChildren();
  const r = state.route && state.route.route;
  if (!r || !r.polyline.length) return;
  // the parts of the walk on this level: runs of consecutive points on it
  const runs = [];
  let run = [];
  for (const p of r.polyline) {
    if (p[2] === state.level) run.push(p);
    else { if (run.length) runs.push(run); run = []; }
  }
  if (run.length) runs.push(run);
  for (const pts of runs) {
    layer.append(el("svg:polyline", { points: pts.map(([x, y]) => `${x},${-y}`).join(" "), class: "route" }));
  }
  const rad = 6 / (state.pxPerM || 40);
  const [a, b] = [r.polyline[0], r.polyline[r.polyline.length - 1]];
  if (a[2] === state.level) layer.append(el("svg:circle", { cx: a[0], cy: -a[1], r: rad, class: "route-end" }));
  if (b[2] === state.level) layer.append(el("svg:circle", { cx: b[0], cy: -b[1], r: rad * 1.4, class: "route-end" }));
}
