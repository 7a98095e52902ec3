// The labelling page: loads one log's meta and labels, asks the server for min/max envelopes
// of the visible window only (full samples once zoomed in), draws the top view at the cursor,
// and edits segments with the keyboard and mouse. Times are s from the log's start; segment
// bounds are integer ns from the log's start (see labels.js).
import { Labels } from "./labels.js";
import { Timeline } from "./timeline.js";
import { drawTopView } from "./topview.js";

const $ = (id) => document.getElementById(id);
const token = new URLSearchParams(location.search).get("token");
const MIN_SPAN = 0.005;  // s: the narrowest view
const S = {
  index: 0, meta: null, origin: 0n, duration: 1, annotator: "",
  view: { t0: 0, t1: 1 }, cursor: 0, playing: false, speed: 1,
  labels: new Labels(), selected: -1, pending: null, panels: [], frame: null,
  colours: {}, hotkeys: {}, logSegments: [], firstFullDraw: null,
  cursorNs() { return Math.round(this.cursor * 1e9); },
};
const timeline = new Timeline($("timeline"));
window.__labelPage = S;  // for tests and the benchmark

function status(text, kind = "") { $("status").textContent = text; $("status").className = kind; }

async function api(path, opts = {}) {
  const headers = token ? { "X-Replay-Token": token } : {};
  const init = { method: opts.method || "GET", headers, credentials: "same-origin", signal: opts.signal };
  if (opts.body !== undefined) { headers["Content-Type"] = "application/json"; init.body = JSON.stringify(opts.body); }
  const r = await fetch(path, init);
  let data;
  try {
    data = await r.json();
  } catch (e) {  // an abort (a newer request for the same plot) stays an abort
    if (r.ok || e.name === "AbortError") throw e;
    data = { error: r.statusText };
  }
  if (!r.ok) { const e = new Error(data.error || r.statusText); e.status = r.status; throw e; }
  return data;
}
const base = () => `/api/log/${S.index}`;

// ---- drawing and data ---------------------------------------------------------------------
function draw() {
  timeline.draw(S);
  $("time").textContent = `${S.cursor.toFixed(3)} s / ${S.duration.toFixed(3)} s`;
  $("version").textContent = `v${S.labels.version}${S.labels.dirty ? " (unsaved edits)" : ""}`;
  $("play").innerHTML = S.playing ? "&#10074;&#10074;" : "&#9654;";
  showRerun();
}
function drawTop() {
  const c = $("top");
  if (c.width !== c.clientWidth && c.clientWidth) c.width = c.clientWidth;
  drawTopView(c, S.meta && S.meta.top_view, S.frame);
}

function stale(p) {
  const f = p.fetched, v = S.view, w = v.t1 - v.t0, eps = 1e-9;
  if (!f) return true;
  if (v.t0 < f.t0 - eps || v.t1 > f.t1 + eps) return true;
  return f.mode !== "full" && (f.t1 - f.t0) / w > 3.5;  // zoomed in: ask for finer buckets
}

async function fetchPanel(p) {
  const v = S.view, w = v.t1 - v.t0;
  const t0 = Math.max(0, v.t0 - w / 2), t1 = Math.min(S.duration + 1e-6, v.t1 + w / 2);
  const n = Math.min(20000, Math.ceil(timeline.plotWidth() * ((t1 - t0) / w)));
  if (p.ctrl) p.ctrl.abort();
  const ctrl = (p.ctrl = new AbortController());
  const q = new URLSearchParams({ stream: p.stream, columns: p.columns.join(","), t0, t1, n });
  try {
    const data = await api(`${base()}/envelope?${q}`, { signal: ctrl.signal });
    if (p.ctrl !== ctrl) return;  // a newer request has replaced this one
    p.data = data;
    p.fetched = { t0, t1, mode: data.mode };
  } catch (e) {
    if (e.name !== "AbortError") status(`${p.stream}: ${e.message}`, "error");
  }
}
const fetchEnvelopes = () => Promise.all(S.panels.filter(stale).map(fetchPanel));

let fetchTimer = null;
function viewChanged() {
  draw();
  clearTimeout(fetchTimer);
  fetchTimer = setTimeout(() => fetchEnvelopes().then(draw), 25);
}

let frameBusy = false, frameAgain = false;
async function fetchFrame() {
  if (frameBusy) { frameAgain = true; return; }
  frameBusy = true;
  try {
    do {
      frameAgain = false;
      S.frame = await api(`${base()}/frame?t=${S.cursor}`);
      drawTop();
    } while (frameAgain);
  } catch (e) { status(`frame: ${e.message}`, "error"); } finally { frameBusy = false; }
}

// ---- view, cursor, playback ---------------------------------------------------------------
function setView(t0, span) {
  span = Math.min(Math.max(span, MIN_SPAN), S.duration);
  t0 = Math.min(Math.max(t0, 0), S.duration - span);
  S.view = { t0, t1: t0 + span };
  viewChanged();
}
function zoom(factor, centre = S.cursor) {
  const v = S.view, span = v.t1 - v.t0, next = Math.min(Math.max(span * factor, MIN_SPAN), S.duration);
  setView(centre - (centre - v.t0) * (next / span), next);
}
function setCursor(t) {
  S.cursor = Math.min(Math.max(t, 0), S.duration);
  const v = S.view, span = v.t1 - v.t0;
  if (S.cursor < v.t0 || S.cursor > v.t1) setView(S.cursor - 0.1 * span, span);
  else draw();
  fetchFrame();
}
let lastTick = null;
function tick(now) {
  if (!S.playing) return;
  if (lastTick !== null) setCursor(S.cursor + ((now - lastTick) / 1000) * S.speed);
  lastTick = now;
  if (S.cursor >= S.duration) { S.playing = false; draw(); return; }
  requestAnimationFrame(tick);
}
function playPause() {
  S.playing = !S.playing;
  lastTick = null;
  if (S.playing) requestAnimationFrame(tick);
  draw();
}
function setSpeed(step) {
  const sel = $("speed"), i = Math.min(Math.max(sel.selectedIndex + step, 0), sel.options.length - 1);
  sel.selectedIndex = i; S.speed = Number(sel.value); status(`speed ×${S.speed}`);
}

// ---- editing ------------------------------------------------------------------------------
function changed(message, kind = "") { if (message !== undefined) status(message, kind); draw(); }
function editSelected(patch) {
  const [why, index] = S.labels.update(S.selected, patch);
  if (why) return changed(`not changed: ${why}`, "error");
  S.selected = index;
  changed(`segment changed (unsaved)`);
}
function markStart() {
  if (S.selected >= 0) return editSelected({ start: S.cursorNs() });
  S.pending = { start: S.cursorNs(), end: null, label: null };
  changed(`segment started at ${S.cursor.toFixed(3)} s: ] ends it, a label key picks its label`);
}
function markEnd() {
  if (S.selected >= 0) return editSelected({ end: S.cursorNs() });
  if (!S.pending) return changed("press [ (or a label key) first to start a segment", "error");
  S.pending.end = S.cursorNs();
  commit();
}
function pickLabel(name) {
  if (S.selected >= 0) return editSelected({ label: name });
  if (!S.pending) S.pending = { start: S.cursorNs(), end: null, label: name };
  else S.pending.label = name;
  commit();
}
function commit() {
  const p = S.pending;
  if (p.end === null || p.label === null) {
    return changed(p.label ? `${p.label} from ${(p.start / 1e9).toFixed(3)} s: ] ends it` : "pick a label");
  }
  S.pending = null;
  const why = S.labels.add({ start: p.start, end: p.end, label: p.label });
  changed(why ? `not added: ${why}` : `added ${p.label} (unsaved)`, why ? "error" : "");
}
function removeSelected() {
  if (S.selected < 0) return changed("select a segment first (click it, or Tab)", "error");
  S.labels.remove(S.selected);
  S.selected = -1;
  changed("segment deleted (unsaved)");
}
function selectNext(step) {
  const segs = S.labels.segments;
  if (!segs.length) return;
  let i = S.selected;
  if (i < 0) i = step > 0 ? segs.findIndex((s) => s.end > S.cursorNs()) : segs.findLastIndex((s) => s.start < S.cursorNs());
  else i += step;
  S.selected = ((i % segs.length) + segs.length) % segs.length;
  const s = segs[S.selected];
  changed(`selected ${s.label} ${(s.start / 1e9).toFixed(3)}–${(s.end / 1e9).toFixed(3)} s`);
}

// ---- saving -------------------------------------------------------------------------------
function loadDoc(doc, keepHistory) {
  const history = S.labels.history;
  S.labels.load(doc);
  S.labels.history = keepHistory ? history : [];
  S.selected = -1;
}
async function save() {
  try {
    loadDoc(await api(`${base()}/labels`, { method: "PUT", body: S.labels.body(S.origin) }), true);
    changed(`saved version ${S.labels.version}`, "ok");
  } catch (e) {
    changed(e.status === 409 ? `conflict, not saved: ${e.message}` : `not saved: ${e.message}`, "error");
  }
}
async function undoSave() {
  if (S.labels.dirty) return changed("save or undo your edits first", "error");
  try {
    loadDoc(await api(`${base()}/undo`, { method: "POST", body: { based_on_version: S.labels.version } }), false);
    changed(`restored the previous version as version ${S.labels.version}`, "ok");
  } catch (e) { changed(`not undone: ${e.message}`, "error"); }
}
async function reloadLabels() {
  loadDoc(await api(`${base()}/labels`), false);
  changed(`loaded version ${S.labels.version}`, "ok");
}

function showRerun() {
  const q = token ? `?token=${encodeURIComponent(token)}` : "";
  $("rrd").href = `${base()}/rrd${q}`;
  $("rerun-cmd").value = `rerun "${location.origin}${base()}/recording.rrd${q}"`;
  const abs = S.origin + BigInt(S.cursorNs());
  const iso = new Date(Number(abs / 1000000n)).toISOString().slice(0, 19);
  $("rerun-time").textContent = `log_time ${iso}.${(abs % 1000000000n).toString().padStart(9, "0")}Z (t = ${S.cursor.toFixed(3)} s)`;
}

// ---- opening a log ------------------------------------------------------------------------
async function openLog(i) {
  S.index = i; S.pending = null; S.selected = -1; S.frame = null;
  const [meta, doc] = await Promise.all([api(`${base()}/meta`), api(`${base()}/labels`)]);
  S.meta = meta; S.origin = BigInt(meta.origin_ns); S.duration = Math.max(meta.duration_s, MIN_SPAN);
  S.annotator = meta.annotator; S.logSegments = meta.log_segments;
  S.labels = new Labels(); S.labels.load(doc);
  S.colours = {}; S.hotkeys = {};
  for (const lb of meta.label_set.labels) { S.colours[lb.name] = lb.colour; S.hotkeys[lb.hotkey] = lb.name; }
  $("legend").innerHTML = "";
  for (const lb of meta.label_set.labels) {
    const span = document.createElement("span"), swatch = document.createElement("i");
    const key = document.createElement("kbd");
    swatch.style.background = lb.colour;  // CSSOM, which the page's CSP allows (inline styles it does not)
    key.textContent = lb.hotkey;
    span.append(swatch, key, ` ${lb.name}: ${lb.description}`);
    $("legend").append(span);
  }
  S.panels = meta.panels.map((p) => ({ ...p, data: null, fetched: null, ctrl: null }));
  S.view = { t0: 0, t1: S.duration }; S.cursor = 0;
  timeline.layout(S.panels.length);
  await Promise.all([fetchEnvelopes(), fetchFrame()]);
  draw();
  status(`${meta.file}: ${meta.log_id}, label set ${meta.label_set.name}, annotator ${meta.annotator}`);
}

// ---- input --------------------------------------------------------------------------------
document.addEventListener("keydown", (e) => {
  if (e.target.closest && e.target.closest("input, textarea")) return;
  const k = e.key, mod = e.ctrlKey || e.metaKey;
  const span = S.view.t1 - S.view.t0;
  const act = {
    " ": playPause, ArrowLeft: () => setCursor(S.cursor - span * (e.shiftKey ? 0.1 : 0.01)),
    ArrowRight: () => setCursor(S.cursor + span * (e.shiftKey ? 0.1 : 0.01)),
    Home: () => setCursor(0), End: () => setCursor(S.duration),
    "+": () => zoom(0.5), "=": () => zoom(0.5), "-": () => zoom(2), "0": () => setView(0, S.duration),
    ",": () => setSpeed(-1), ".": () => setSpeed(1), "[": markStart, "]": markEnd,
    Delete: removeSelected, Backspace: removeSelected, Tab: () => selectNext(e.shiftKey ? -1 : 1),
    Escape: () => { S.pending = null; S.selected = -1; changed("cancelled"); },
  }[k];
  if (mod && k.toLowerCase() === "z") { e.preventDefault(); return S.labels.undo() ? changed("edit undone") : changed("nothing to undo"); }
  if (mod && k.toLowerCase() === "s") { e.preventDefault(); return save(); }
  if (mod || e.altKey) return;
  if (e.target.closest && e.target.closest("select") && k.startsWith("Arrow")) return;
  if (act) { e.preventDefault(); act(); }
  else if (S.hotkeys[k] || S.hotkeys[k.toLowerCase()]) { e.preventDefault(); pickLabel(S.hotkeys[k] || S.hotkeys[k.toLowerCase()]); }
});

const canvas = $("timeline");
let drag = null;
canvas.addEventListener("mousedown", (e) => {
  const x = e.offsetX, y = e.offsetY, seg = S.labels.segments[S.selected];
  if (timeline.region(y) === "labels" && seg) {
    for (const which of ["start", "end"]) {
      if (Math.abs(timeline.x(seg[which] / 1e9, S.view) - x) < 6) {
        drag = { mode: "edge", which, original: S.labels.segments };
        return;
      }
    }
  }
  drag = { mode: "press", x0: x, view: { ...S.view }, y };
});
window.addEventListener("mousemove", (e) => {
  if (!drag) return;
  const x = e.clientX - canvas.getBoundingClientRect().left;
  if (drag.mode === "edge") {
    const ns = Math.round(timeline.t(x, S.view) * 1e9);
    S.labels.segments = drag.original.map((s, j) => (j === S.selected ? { ...s, [drag.which]: ns } : s));
    drag.ns = ns;
    return draw();
  }
  if (drag.mode === "press" && Math.abs(x - drag.x0) > 3) drag.mode = "pan";
  if (drag.mode === "pan") {
    const span = drag.view.t1 - drag.view.t0;
    setView(drag.view.t0 - ((x - drag.x0) / timeline.plotWidth()) * span, span);
  }
});
window.addEventListener("mouseup", (e) => {
  const d = drag;
  drag = null;
  if (!d) return;
  if (d.mode === "edge") {
    S.labels.segments = d.original;
    if (d.ns !== undefined) editSelected({ [d.which]: d.ns });
  } else if (d.mode === "press") {
    const t = timeline.t(d.x0, S.view);
    if (timeline.region(d.y) === "labels") {
      S.selected = S.labels.at(Math.round(t * 1e9));
      changed(S.selected >= 0 ? `selected ${S.labels.segments[S.selected].label}` : "");
    } else setCursor(t);
  }
});
canvas.addEventListener("wheel", (e) => {
  e.preventDefault();
  zoom(Math.exp(e.deltaY * 0.002), timeline.t(e.offsetX, S.view));
}, { passive: false });

const buttons = {
  play: playPause, zoomin: () => zoom(0.5), zoomout: () => zoom(2), fit: () => setView(0, S.duration),
  undo: () => (S.labels.undo() ? changed("edit undone") : changed("nothing to undo")),
  delete: removeSelected, save, undosave: undoSave, reload: reloadLabels,
};
for (const [id, fn] of Object.entries(buttons)) $(id).addEventListener("click", (e) => { e.currentTarget.blur(); fn(); });
$("speed").addEventListener("change", (e) => { S.speed = Number(e.target.value); e.target.blur(); });
$("log").addEventListener("change", (e) => {
  if (S.labels.dirty && !window.confirm("Unsaved edits will be lost. Open the other log?")) {
    e.target.value = String(S.index);
    return;
  }
  e.target.blur();
  openLog(Number(e.target.value)).catch((err) => status(err.message, "error"));
});
window.addEventListener("beforeunload", (e) => { if (S.labels.dirty) e.preventDefault(); });
window.addEventListener("resize", () => { timeline.layout(S.panels.length); S.panels.forEach((p) => (p.fetched = null)); viewChanged(); drawTop(); });

async function start() {
  const { logs } = await api("/api/logs");
  for (const l of logs) {
    const o = document.createElement("option");
    o.value = String(l.index); o.textContent = `${l.index}: ${l.file} (${l.log_id})`;
    $("log").append(o);
  }
  const wanted = Number(new URLSearchParams(location.search).get("log") || 0);
  await openLog(wanted >= 0 && wanted < logs.length ? wanted : 0);
  $("log").value = String(S.index);
  S.firstFullDraw = performance.now();  // ms from navigation start: the benchmark's figure
  document.body.dataset.ready = "1";
}
start().catch((e) => status(`could not open the page: ${e.message}`, "error"));
