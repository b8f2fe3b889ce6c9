// Shared by the viewer's modules: the page state, DOM helpers and the API client.

export const $ = (id) => document.getElementById(id);
export const SVG_NS = "http://www.w3.org/2000/svg";
export const state = { maps: [], mapId: null, map: null, level: null, query: null, route: null,
                selected: null, view: null, rooms: new Map(), view3d: null };
window.__qm = { state, timings: {} };

export async function api(path, params = {}) {
  const q = new URLSearchParams(params);
  if (state.mapId) q.set("map", state.mapId);
  const res = await fetch(`/api/${path}?${q}`);
  const body = await res.json().catch(() => ({ detail: res.statusText }));
  if (!res.ok) throw new Error(typeof body.detail === "string" ? body.detail : res.statusText);
  return body;
}

export function el(tag, attrs = {}, text) {
  const e = tag.startsWith("svg:") ? document.createElementNS(SVG_NS, tag.slice(4)) : document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}

export function showMessage(text, isError = true) {
  const m = $("message");
  m.textContent = text;
  m.className = isError ? "error" : "";
  m.hidden = !text;
}
