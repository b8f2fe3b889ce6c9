// The questmaps viewer: floor plans from the rooms' polygons, a query box, routes, rooms' objects
// and a 3D view of the scan. Plain ES modules; every request goes to this server's /api.

import { $, api, el, showMessage, state } from "./common.js";
import { applyView, drawRoute, markRooms, recolorPlan, setLevel, setupPanZoom } from "./plan.js";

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
setupPanZoom(selectRoom);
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
