// The questmaps viewer: floor plans from the rooms' polygons, a query box, routes, rooms' objects
// and a 3D view of the scan. Plain ES modules; every request goes to this server's /api.

const $ = (id) => document.getElementById(id);
const SVG_NS = "http://www.w3.org/2000/svg";
const state = { maps: [], mapId: null, map: null, level: null, query: null, route: null,
                selected: null, view: null, rooms: new Map(), view3d: null };
window.__qm = { state, timings: {} };

async function api(path, params = {}) {
  const q = new URLSearchParams(params);
  if (state.mapId) q.set("map", state.mapId);
  const res = await fetch(`/api/${path}?${q}`);
  const body = await res.json().catch(() => ({ detail: res.statusText }));
  if (!res.ok) throw new Error(typeof body.detail === "string" ? body.detail : res.statusText);
  return body;
}

function el(tag, attrs = {}, text) {
  const e = tag.startsWith("svg:") ? document.createElementNS(SVG_NS, tag.slice(4)) : document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}

function showMessage(text, isError = true) {
  const m = $("message");
  m.textContent = text;
  m.className = isError ? "error" : "";
  m.hidden = !text;
}

// ---- maps -------------------------------------------------------------------------------------
async function start() {
  const t0 = performance.now();
  try {
    const res = await fetch("/api/maps");
    state.maps = await res.json();
  } catch (err) {
    showMessage(`cannot reach the server: ${err.message}`);
    return;
  }
  const wanted = new URLSearchParams(location.search).get("map");
  const ok = state.maps.filter((m) => m.ok);
  const sel = $("map-select");
  if (state.maps.length > 1) {
    sel.hidden = false;
    sel.append(el("option", { value: "" }, "choose a map ..."));
    for (const m of state.maps) {
      const o = el("option", { value: m.map_id }, m.ok ? `${m.map_id} (${m.rooms} rooms)` : `${m.map_id} (unreadable)`);
      if (!m.ok) o.disabled = true;
      sel.append(o);
    }
    sel.addEventListener("change", () => {
      if (sel.value) location.search = `?map=${encodeURIComponent(sel.value)}`;
    });
  }
  const chosen = state.maps.length === 1 ? ok[0] : state.maps.find((m) => m.map_id === wanted && m.ok);
  if (!chosen) {
    showMapList(wanted);
    document.body.dataset.ready = "1";
    return;
  }
  sel.value = chosen.map_id;
  state.mapId = chosen.map_id;
  await loadMap();
  window.__qm.timings.ready_ms = performance.now();
  window.__qm.timings.start_to_ready_ms = performance.now() - t0;
  document.body.dataset.ready = "1";
}

function showMapList(wanted) {
  $("maps-list").hidden = false;
  document.querySelector("aside").hidden = true;
  $("views").hidden = true;
  $("plan-view").hidden = true;
  const ul = $("maps");
  for (const m of state.maps) {
    const li = el("li", m.ok ? {} : { class: "broken" });
    if (m.ok) {
      const a = el("a", { href: `?map=${encodeURIComponent(m.map_id)}` }, m.map_id);
      li.append(a, document.createTextNode(` — ${m.scene_id}: ${m.rooms} rooms, ${m.levels} level(s), ${m.objects} objects`));
    } else {
      li.textContent = `${m.map_id} — cannot be read: ${m.error}`;
    }
    ul.append(li);
  }
  if (wanted) showMessage(`no readable map called "${wanted}"; choose one below`);
}

async function loadMap() {
  try {
    state.map = await api("map");
  } catch (err) {
    showMessage(err.message);
    return;
  }
  const m = state.map;
  document.title = `${m.scene_id} · questmaps`;
  $("scene").textContent = `${m.scene_id} · ${m.counts.rooms} rooms · ${m.counts.doorways} doorways · ${m.counts.objects} objects`
    + (m.segmenter ? ` · segmenter ${m.segmenter}` : "");
  for (const r of m.rooms) state.rooms.set(r.room_id, r);
  const levels = $("levels");
  for (const lv of m.levels) {
    const b = el("button", { "data-level": lv.index }, `${lv.index}` + (lv.floor_z != null ? ` (${lv.floor_z.toFixed(1)} m)` : ""));
    b.addEventListener("click", () => setLevel(lv.index));
    levels.append(b);
  }
  $("levels-panel").hidden = m.levels.length < 2;
  fillRouteSelects();
  const stops = m.similarity_scale;
  $("legend-bar").style.background = `linear-gradient(to right, ${stops.join(", ")})`;
  const queryable = m.rooms.some((r) => r.queryable);
  $("query").disabled = $("query-go").disabled = !queryable;
  if (!queryable) $("query-note").textContent = "no room of this map has an embedding: it cannot be queried (map it with objects)";
  setLevel(m.levels.length ? m.levels[0].index : 0);
}

function fillRouteSelects() {
  const rooms = [...state.map.rooms].sort((a, b) => a.level - b.level || a.room_id - b.room_id);
  for (const id of ["route-from", "route-to"]) {
    const s = $(id);
    s.replaceChildren();
    for (const r of rooms) s.append(el("option", { value: r.room_id }, `#${r.room_id} ${r.label}`));
  }
  if (rooms.length > 1) $("route-to").value = rooms[rooms.length - 1].room_id;
}

// ---- the plan ---------------------------------------------------------------------------------
function setLevel(k) {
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

function drawPlan() {
  const m = state.map, k = state.level;
  const rooms = m.rooms.filter((r) => r.level === k);
  const lv = m.levels.find((l) => l.index === k);
  const roomsLayer = $("rooms-layer"), labels = $("labels-layer"), doors = $("doors-layer");
  const roomFrag = document.createDocumentFragment(), labelFrag = document.createDocumentFragment();
  for (const r of rooms) {
    const p = el("svg:path", { d: geomPath(r.geometry), class: "room", "data-room-id": r.room_id, fill: roomFill(r) });
    p.append(el("svg:title", {}, `#${r.room_id} ${r.label} · ${r.area_m2.toFixed(1)} m² · ${r.num_objects} objects`));
    roomFrag.append(p);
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
      const p = el("svg:path", { d: geomPath(d.geometry), class: "door", "data-door-id": d.transition_id });
      p.append(el("svg:title", {}, `doorway ${d.transition_id}: rooms ${d.room_a ?? "-"} / ${d.room_b ?? "-"}`));
      doorFrag.append(p);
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
function recolorPlan() {
  const t0 = performance.now();
  for (const p of $("rooms-layer").children) p.setAttribute("fill", roomFill(state.rooms.get(Number(p.dataset.roomId))));
  for (const t of $("labels-layer").children) t.lastChild.textContent = scoreText(Number(t.dataset.roomId));
  markRooms();
  window.__qm.timings.recolor_ms = performance.now() - t0;
}

function markRooms() {
  const best = state.query && state.query.rooms.length ? state.query.rooms[0].room_id : null;
  const onRoute = new Set(state.route && state.route.route ? state.route.route.rooms : []);
  for (const p of $("rooms-layer").children) {
    const id = Number(p.dataset.roomId);
    p.classList.toggle("best", id === best);
    p.classList.toggle("selected", id === state.selected);
    p.classList.toggle("on-route", onRoute.has(id) && id !== best);
  }
}

function applyView() {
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

function setupPanZoom() {
  const svg = $("plan");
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
    if (!wasDrag && e.target.classList && e.target.classList.contains("room")) selectRoom(Number(e.target.dataset.roomId));
  });
  window.addEventListener("resize", () => state.view && applyView());
}

// ---- rooms ------------------------------------------------------------------------------------
async function selectRoom(id) {
  state.selected = id;
  markRooms();
  const panel = $("room-panel");
  panel.hidden = false;
  try {
    const r = await api(`rooms/${id}`);
    if (state.selected !== id) return;
    const sw = el("span", { class: "swatch" });
    sw.style.background = state.map.label_colors[r.label] || "#bdbdbd";
    $("room-title").replaceChildren(sw, document.createTextNode(`#${r.room_id} ${r.label}`));
    const conf = r.label_score == null ? "" : ` · label confidence ${r.label_score.toFixed(2)}`;
    const score = state.query && state.query.scores[id] !== undefined ? ` · similarity ${state.query.scores[id].toFixed(3)}` : "";
    $("room-facts").textContent = `level ${r.level} · ${r.area_m2.toFixed(1)} m²${conf}${score} · doorways to ${r.neighbours.length ? r.neighbours.map((n) => "#" + n).join(", ") : "no room"}`;
    const ul = $("room-objects");
    ul.replaceChildren(...(r.objects.length ? r.objects.map((o) => el("li", {}, o.caption)) : [el("li", {}, "no objects")]));
  } catch (err) {
    $("room-facts").textContent = err.message;
  }
}

// ---- queries ----------------------------------------------------------------------------------
async function runQuery(text) {
  const note = $("query-note");
  note.className = "note";
  if (!text.trim()) { state.query = null; $("results").replaceChildren(); $("legend").hidden = true; note.textContent = ""; recolorPlan(); return; }
  note.textContent = "asking ...";
  const t0 = performance.now();
  let res;
  try {
    res = await api("query", { q: text, top_k: 5 });
  } catch (err) {
    note.textContent = err.message; note.className = "note error"; return;
  }
  window.__qm.timings.query_roundtrip_ms = performance.now() - t0;
  state.query = res;
  const ol = $("results");
  ol.replaceChildren();
  res.rooms.forEach((r, i) => {
    const li = el("li", { "data-room-id": r.room_id, class: i === 0 ? "best" : "" });
    const sw = el("span", { class: "swatch" });
    sw.style.background = res.colors[r.room_id];
    li.append(sw, el("strong", {}, r.label), document.createTextNode(` #${r.room_id}`),
      el("span", { class: "score" }, r.score.toFixed(3)));
    const more = r.num_objects - r.objects.length;
    li.append(el("span", { class: "objs" }, (r.objects.map((o) => o.caption).join(", ") || "no objects") + (more > 0 ? ` (+${more} more)` : "")));
    li.addEventListener("click", () => { if (state.rooms.get(r.room_id).level !== state.level) setLevel(state.rooms.get(r.room_id).level); selectRoom(r.room_id); });
    ol.append(li);
  });
  const [lo, hi] = res.score_range || [0, 0];
  $("legend-lo").textContent = lo.toFixed(2);
  $("legend-hi").textContent = hi.toFixed(2);
  $("legend").hidden = false;
  note.textContent = res.rooms.length ? `best: ${res.rooms[0].label} #${res.rooms[0].room_id} (level ${res.rooms[0].level})` : "no room ranked";
  const best = res.rooms[0];
  if (best && state.rooms.get(best.room_id).level !== state.level) setLevel(state.rooms.get(best.room_id).level); else recolorPlan();
  if (state.view3d) state.view3d.recolor();
}

// ---- routes -----------------------------------------------------------------------------------
async function runRoute(from, to) {
  const text = $("route-text");
  text.className = "note";
  $("route-from").value = from; $("route-to").value = to;
  try {
    state.route = await api("route", { from, to });
  } catch (err) {
    state.route = null; text.textContent = err.message; text.className = "note error"; drawRoute(); markRooms(); return;
  }
  const r = state.route.route;
  if (!r) { text.textContent = state.route.note; drawRoute(); markRooms(); return; }
  const levels = new Set(r.levels);
  text.textContent = r.rooms.map((id, i) => `${r.labels[i]} #${id}`).join(" → ") + `  (${r.transitions.length} doorway${r.transitions.length === 1 ? "" : "s"}, ~${r.length_m.toFixed(1)} m` + (levels.size > 1 ? `, levels ${[...levels].join(", ")}` : "") + ")";
  const startLevel = r.levels[0];
  if (startLevel !== state.level) setLevel(startLevel); else { drawRoute(); markRooms(); }
}

function drawRoute() {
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

// ---- 3D ---------------------------------------------------------------------------------------
async function showView(which) {
  const is3d = which === "3d";
  $("tab-plan").setAttribute("aria-selected", String(!is3d));
  $("tab-3d").setAttribute("aria-selected", String(is3d));
  $("plan-view").hidden = is3d;
  $("view3d").hidden = !is3d;
  if (!is3d || !state.map) return;
  if (!state.view3d) {
    const note = $("view3d-note");
    if (!state.map.has_cloud) { note.textContent = "this bundle stores no point cloud"; return; }
    note.textContent = "loading the scan ...";
    try {
      const mod = await import("./view3d.js");
      state.view3d = await mod.create3d($("view3d"), { api, state });
      note.textContent = `${state.view3d.count.toLocaleString()} points coloured by room · drag to orbit · wheel to zoom`;
    } catch (err) {
      note.textContent = `3D view unavailable: ${err.message}`;
    }
  } else {
    state.view3d.resize();
  }
}

// ---- wiring -----------------------------------------------------------------------------------
$("query-form").addEventListener("submit", (e) => { e.preventDefault(); runQuery($("query").value); });
$("route-go").addEventListener("click", () => runRoute($("route-from").value, $("route-to").value));
$("room-from").addEventListener("click", () => { $("route-from").value = state.selected; });
$("room-to").addEventListener("click", () => runRoute($("route-from").value, state.selected));
$("tab-plan").addEventListener("click", () => showView("plan"));
$("tab-3d").addEventListener("click", () => showView("3d"));
setupPanZoom();
// timing hooks (benchmarks): redraw the plan / zoom once, resolve after the frame is painted
const painted = (t0) => new Promise((res) => requestAnimationFrame(() => requestAnimationFrame(() => res(performance.now() - t0))));
window.__qm.redraw = () => { const t0 = performance.now(); setLevel(state.level); return painted(t0); };
window.__qm.zoom = (f = 0.8) => {
  const t0 = performance.now(), v = state.view;
  state.view = { ...v, x: v.x + v.w * (1 - f) / 2, y: v.y + v.h * (1 - f) / 2, w: v.w * f, h: v.h * f };
  applyView();
  return painted(t0);
};
window.__qm.ask = async (text) => { const t0 = performance.now(); $("query").value = text; await runQuery(text); return painted(t0); };
start();
