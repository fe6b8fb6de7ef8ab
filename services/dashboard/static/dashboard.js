// The SBD dashboard page: one SSE stream in (/events: snapshot, live, status), JSON POSTs out (/api/press,
// /api/pose, /api/release). No build step, no library. `window.sbd` holds what the page knows (tests read it).
"use strict";

const $ = (sel) => document.querySelector(sel);
const sbd = (window.sbd = {
  connected: false, config: null, client: null, mode: "idle", status: null,
  poses: {},      // entity -> {x, y, theta, stale, n} (newest live frame)
  trails: {},     // entity -> [[t, x, y], ...] (dashboard clock)
  joints: {},     // entity -> {name: [..], t: [..], position: [[..], ..]}
  seen: {},       // entity -> message count of the last frame (a new count means a new message)
  drag: null,     // {entity, x, y} while a marker is dragged
  frames: 0, snapshots: 0, posted: 0, postErrors: 0, now: 0,
});

// ---- the stream -----------------------------------------------------------------------------------------
let source = null;
function connect() {
  source = new EventSource("/events");
  source.onopen = () => setConnected(true);
  source.onerror = () => {
    setConnected(false);
    // EventSource retries by itself while it can; a refused answer closes it for good: start a new one.
    if (source.readyState === EventSource.CLOSED) setTimeout(connect, 2000);
  };
  source.addEventListener("snapshot", (e) => onSnapshot(JSON.parse(e.data)));
  source.addEventListener("live", (e) => onLive(JSON.parse(e.data)));
  source.addEventListener("status", (e) => onStatus(JSON.parse(e.data)));
}

function setConnected(on) {
  sbd.connected = on;
  showConnection();
}

function showConnection() {
  const el = $("#conn");
  const quiet = sbd.connected && sbd.lastFrame && performance.now() - sbd.lastFrame > 2000;
  el.dataset.connected = sbd.connected && !quiet;
  el.textContent = !sbd.connected ? "dashboard unreachable — reconnecting…" :
    quiet ? "connected, but no data for 2 s…" : `connected to ${sbd.config ? sbd.config.http : "?"}`;
}

function onSnapshot(snap) {
  sbd.config = snap.config;
  sbd.client = snap.client;
  sbd.snapshots += 1;
  sbd.trails = snap.trails;
  sbd.joints = snap.joint_history;
  sbd.seen = {};
  $("#session").textContent = snap.config.session;
  $("#device").textContent = snap.config.device;
  setConnected(true);
  onLive(snap.live);
  onStatus(snap.status);
}

function onLive(live) {
  const cfg = sbd.config;
  sbd.frames += 1;
  sbd.now = live.now;
  sbd.lastFrame = performance.now();
  setMode(live.mode);
  sbd.poses = live.poses;
  for (const [e, p] of Object.entries(live.poses)) {
    const trail = (sbd.trails[e] ||= []);
    if (sbd.seen["pose:" + e] !== p.n) trail.push([live.now, p.x, p.y]);
    sbd.seen["pose:" + e] = p.n;
  }
  for (const e of Object.keys(sbd.trails)) {
    const trail = sbd.trails[e];
    while (trail.length && trail[0][0] < live.now - cfg.trail_s) trail.shift();
    if (!trail.length && !live.poses[e]) delete sbd.trails[e];
  }
  for (const [e, j] of Object.entries(live.joints)) {
    let h = sbd.joints[e];
    if (!h || h.name.join() !== j.name.join()) h = sbd.joints[e] = { name: j.name, t: [], position: [] };
    if (sbd.seen["joints:" + e] !== j.n) { h.t.push(live.now); h.position.push(j.position); }
    sbd.seen["joints:" + e] = j.n;
    while (h.t.length && h.t[0] < live.now - cfg.joints_s) { h.t.shift(); h.position.shift(); }
    h.stale = j.stale;
  }
  for (const e of Object.keys(sbd.joints)) if (!live.joints[e]) delete sbd.joints[e];
}

function setMode(mode) {
  sbd.mode = mode;
  const el = $("#mode");
  el.dataset.mode = mode;
  el.textContent = mode;
}

// ---- the arena ------------------------------------------------------------------------------------------
const arena = $("#arena");
const MARGIN_M = 0.3;
const PALETTE = ["#1565c0", "#c62828", "#2e7d32", "#6a1b9a", "#ef6c00", "#00838f", "#ad1457", "#4e342e"];

const colours = {};  // name -> colour, in the order names first appear (stable for the page's life)
function colour(name) {
  if (!(name in colours)) colours[name] = PALETTE[Object.keys(colours).length % PALETTE.length];
  return colours[name];
}

function view() {
  const r = arena.getBoundingClientRect();
  const side = (sbd.config ? sbd.config.arena_m : 6) + 2 * MARGIN_M;
  return { w: r.width, h: r.height, s: Math.min(r.width, r.height) / side };
}

// World metres -> CSS pixels of the canvas (y up in the world, down on screen), and back.
sbd.toScreen = (x, y) => { const v = view(); return [v.w / 2 + x * v.s, v.h / 2 - y * v.s]; };
sbd.toWorld = (px, py) => { const v = view(); return [(px - v.w / 2) / v.s, (v.h / 2 - py) / v.s]; };

function isRobot(e) {
  return (sbd.status && sbd.status.robots.includes(e)) || /^robot/.test(e);
}

// In play the robots that matchers drive move by themselves; everything else may be dragged.
function draggable(e) {
  return !(sbd.mode === "play" && sbd.status && sbd.status.robots.includes(e));
}

// Where each marker is drawn: its live pose, the drag in progress, or a puppet's waiting spot.
function markers() {
  const out = {};
  const puppets = sbd.config ? sbd.config.puppets : [];
  puppets.forEach((e, i) => {
    out[e] = { x: (i - (puppets.length - 1) / 2) * 1.5, y: 0, theta: 0, unheard: true };
  });
  for (const [e, p] of Object.entries(sbd.poses)) out[e] = { ...p };
  if (sbd.drag) {
    const m = (out[sbd.drag.entity] ||= { theta: 0 });
    m.x = sbd.drag.x; m.y = sbd.drag.y; m.stale = false; m.unheard = false;
  }
  return out;
}
sbd.markers = markers;

function markerAt(px, py) {
  const v = view();
  let best = null, bestD = Math.max(0.3 * v.s, 16);
  for (const [e, m] of Object.entries(markers())) {
    const [sx, sy] = sbd.toScreen(m.x, m.y);
    const d = Math.hypot(px - sx, py - sy);
    if (d < bestD) { best = e; bestD = d; }
  }
  return best;
}

function drawArena() {
  const v = view();
  const dpr = window.devicePixelRatio || 1;
  if (arena.width !== Math.round(v.w * dpr) || arena.height !== Math.round(v.h * dpr)) {
    arena.width = Math.round(v.w * dpr); arena.height = Math.round(v.h * dpr);
  }
  const g = arena.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.clearRect(0, 0, v.w, v.h);
  const half = (sbd.config ? sbd.config.arena_m : 6) / 2;
  // grid, 1 m
  g.strokeStyle = "#eee"; g.lineWidth = 1; g.beginPath();
  for (let k = Math.ceil(-half); k <= half; k++) {
    let [a, b] = sbd.toScreen(k, -half), [c, d] = sbd.toScreen(k, half);
    g.moveTo(a, b); g.lineTo(c, d);
    [a, b] = sbd.toScreen(-half, k); [c, d] = sbd.toScreen(half, k);
    g.moveTo(a, b); g.lineTo(c, d);
  }
  g.stroke();
  // walls
  const [x0, y0] = sbd.toScreen(-half, half);
  g.strokeStyle = "#555"; g.lineWidth = 3; g.strokeRect(x0, y0, 2 * half * v.s, 2 * half * v.s);
  // origin axes
  const [ox, oy] = sbd.toScreen(0, 0);
  g.lineWidth = 1.5;
  g.strokeStyle = "#e57373"; g.beginPath(); g.moveTo(ox, oy); g.lineTo(ox + 0.4 * v.s, oy); g.stroke();
  g.strokeStyle = "#81c784"; g.beginPath(); g.moveTo(ox, oy); g.lineTo(ox, oy - 0.4 * v.s); g.stroke();
  // trails
  for (const [e, trail] of Object.entries(sbd.trails)) {
    if (trail.length < 2) continue;
    g.strokeStyle = colour(e); g.lineWidth = 2;
    for (let k = 1; k < trail.length; k++) {
      g.globalAlpha = 0.1 + 0.6 * (k / trail.length);
      const [a, b] = sbd.toScreen(trail[k - 1][1], trail[k - 1][2]), [c, d] = sbd.toScreen(trail[k][1], trail[k][2]);
      g.beginPath(); g.moveTo(a, b); g.lineTo(c, d); g.stroke();
    }
    g.globalAlpha = 1;
  }
  // markers
  for (const [e, m] of Object.entries(markers())) drawMarker(g, v, e, m);
}

function drawMarker(g, v, e, m) {
  const [sx, sy] = sbd.toScreen(m.x, m.y);
  const robot = isRobot(e);
  const r = (robot ? 0.17 : 0.12) * v.s;  // a Create is 0.34 m across; a person's footprint is our choice
  const c = m.stale || m.unheard ? "#9e9e9e" : colour(e);
  g.save();
  g.translate(sx, sy); g.rotate(-m.theta);
  g.fillStyle = c + (m.unheard ? "40" : "cc"); g.strokeStyle = c; g.lineWidth = 2;
  if (m.unheard) g.setLineDash([4, 3]);
  g.beginPath();
  if (robot) g.arc(0, 0, r, 0, 2 * Math.PI);
  else { g.moveTo(r * 1.6, 0); g.arc(0, 0, r, 0.6, 2 * Math.PI - 0.6); g.closePath(); }
  g.fill(); g.stroke();
  g.setLineDash([]);
  g.strokeStyle = "#fff"; g.lineWidth = 2.5;  // heading
  g.beginPath(); g.moveTo(0, 0); g.lineTo(r * (robot ? 1.0 : 1.4), 0); g.stroke();
  g.restore();
  g.fillStyle = "#333"; g.font = "12px system-ui, sans-serif"; g.textAlign = "center";
  g.fillText(e + (m.unheard ? " (drag me)" : m.stale ? " (stale)" : ""), sx, sy + r + 14);
}

// ---- dragging -------------------------------------------------------------------------------------------
// The page sends where the marker is; the dashboard publishes it at a steady 40 Hz while the drag lasts, and ends
// a drag it has not heard of for 0.5 s (so the page repeats itself while the mouse rests).
const DRAG_PERIOD_MS = 25, DRAG_KEEPALIVE_MS = 200;
let dragTimer = null, posting = false, lastSent = { x: NaN, y: NaN, at: 0 };

function eventWorld(ev) {
  const r = arena.getBoundingClientRect();
  const half = sbd.config.arena_m / 2;
  const [x, y] = sbd.toWorld(ev.clientX - r.left, ev.clientY - r.top);
  return [Math.min(Math.max(x, -half), half), Math.min(Math.max(y, -half), half)];
}

function sendDrag(end) {
  const d = sbd.drag;
  if (!d || (posting && !end)) return;  // one request in flight at a time; the end always goes
  const moved = d.x !== lastSent.x || d.y !== lastSent.y;
  if (!end && !moved && performance.now() - lastSent.at < DRAG_KEEPALIVE_MS) return;
  lastSent = { x: d.x, y: d.y, at: performance.now() };
  posting = true;
  post("/api/pose", { client: sbd.client, entity: d.entity, x: d.x, y: d.y, end }).then((reply) => {
    if (reply && reply.error) $("#drag-note").textContent = reply.error;
  }).finally(() => { posting = false; });
}

arena.addEventListener("pointerdown", (ev) => {
  if (!sbd.config) return;
  const r = arena.getBoundingClientRect();
  const e = markerAt(ev.clientX - r.left, ev.clientY - r.top);
  if (!e) return;
  if (!draggable(e)) {
    $("#drag-note").textContent = `${e} moves by itself in play: drag its leader and watch it react`;
    return;
  }
  $("#drag-note").textContent = "";
  const [x, y] = eventWorld(ev);
  sbd.drag = { entity: e, x, y };
  arena.setPointerCapture(ev.pointerId);
  arena.classList.add("dragging");
  sendDrag(false);
  dragTimer = setInterval(() => sendDrag(false), DRAG_PERIOD_MS);
});

arena.addEventListener("pointermove", (ev) => {
  if (!sbd.drag) return;
  [sbd.drag.x, sbd.drag.y] = eventWorld(ev);
});

function endDrag() {
  if (!sbd.drag) return;
  clearInterval(dragTimer);
  sendDrag(true);
  sbd.drag = null;
  arena.classList.remove("dragging");
}
arena.addEventListener("pointerup", endDrag);
arena.addEventListener("pointercancel", endDrag);

// ---- the teaching buttons: presses of the virtual box ---------------------------------------------------
// Requests go one after the other: a button's up must never overtake its down (each would otherwise take its
// own connection and its own server thread).
let queue = Promise.resolve();
function post(path, body) {
  const send = async () => {
    try {
      const res = await fetch(path, { method: "POST", headers: { "Content-Type": "application/json" },
                                      body: JSON.stringify(body) });
      sbd.posted += 1;
      return await res.json();
    } catch (err) {
      sbd.postErrors += 1;
      return null;
    }
  };
  const reply = queue.then(send);
  queue = reply;
  return reply;
}

for (const btn of document.querySelectorAll("button[data-button]")) {
  const name = btn.dataset.button;
  if (name === "undo") {  // the approve+disapprove chord, pressed by the server in one go
    btn.addEventListener("click", () => post("/api/press", { client: sbd.client, button: "undo" }));
    continue;
  }
  // Down and up mirror the page's button, so ui-buttons sees holds (reset) as from the real box.
  const up = () => {
    if (!btn.classList.contains("down")) return;
    btn.classList.remove("down");
    post("/api/press", { client: sbd.client, button: name, pressed: false });
  };
  btn.addEventListener("pointerdown", (ev) => {
    btn.setPointerCapture(ev.pointerId);
    btn.classList.add("down");
    post("/api/press", { client: sbd.client, button: name, pressed: true });
  });
  btn.addEventListener("pointerup", up);
  btn.addEventListener("pointercancel", up);
  btn.addEventListener("lostpointercapture", up);
  // Enter or Space on a focused button: a tap (a click with no pointer behind it)
  btn.addEventListener("click", (ev) => {
    if (ev.detail === 0) post("/api/press", { client: sbd.client, button: name });
  });
}

// A page that goes away lets go of what it holds (the server also does when the stream ends).
window.addEventListener("pagehide", () => {
  if (sbd.client) navigator.sendBeacon("/api/release", JSON.stringify({ client: sbd.client }));
});

// ---- status panels --------------------------------------------------------------------------------------
const fmt = (v, d = 2) => (v === null || v === undefined ? "–" : typeof v === "number" ? v.toFixed(d) : String(v));
const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));

function onStatus(st) {
  sbd.status = st;
  if (st.mode) setMode(st.mode);
  $("#mode-note").textContent = st.mode_owned ? "" :
    st.mode_age === null ? "no mode heard yet (is ui-buttons running?)" :
    `nobody has republished the mode for ${st.mode_age.toFixed(0)} s`;
  renderMatchers(st);
  renderDatasets(st);
  renderServices(st);
}

function renderMatchers(st) {
  const rows = Object.entries(st.matchers).map(([id, m]) => {
    const match = m.match || {};
    const mode = `${m.mode || "?"}${m.role && m.role !== "active" ? " (" + m.role + ")" : ""}`;
    const who = esc(id) + (m.robot && m.robot !== id ? " → " + esc(m.robot) : "");
    return `<tr data-matcher="${esc(id)}" data-answering="${m.answering}"><td>${who}</td>
      <td>${esc(mode)}</td><td class="ds">${esc(fmt(match.dataset))}</td><td class="num">${fmt(match.frame, 0)}</td>
      <td class="num">${fmt(match.cost, 3)}</td><td class="num">${fmt(match.patch_age_s, 1)} s</td>
      <td class="num">${fmt(m.patch_switches, 0)}</td></tr>`;
  });
  $("#matchers tbody").innerHTML = rows.join("") || `<tr><td colspan="7" class="dim">no matcher answers</td></tr>`;
  $("#switches").innerHTML = st.timeline.slice(-20).reverse().map((s) =>
    `<li>${new Date(s.t * 1000).toLocaleTimeString()} ${esc(s.matcher)} → ${esc(fmt(s.dataset))} @ ${fmt(s.frame, 0)}
     (cost ${fmt(s.cost, 3)}${s.count > 1 ? `, ${s.count} switches` : ""})</li>`).join("");
  drawTimeline(st);
}

const TIMELINE_S = 60;
function drawTimeline(st) {
  const c = $("#timeline"), r = c.getBoundingClientRect(), dpr = window.devicePixelRatio || 1;
  c.width = Math.round(r.width * dpr); c.height = Math.round(r.height * dpr);
  const g = c.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.fillStyle = "#fafafa"; g.fillRect(0, 0, r.width, r.height);
  const ids = Object.keys(st.matchers);
  const lane = r.height / Math.max(ids.length, 1);
  g.fillStyle = "#aaa"; g.font = "10px system-ui"; g.fillText(`${TIMELINE_S} s`, 2, r.height - 3);
  for (const s of st.timeline) {
    const age = st.now - s.t;
    if (age > TIMELINE_S) continue;
    const x = r.width * (1 - age / TIMELINE_S), k = Math.max(ids.indexOf(s.matcher), 0);
    g.fillStyle = colour(String(s.dataset));
    g.fillRect(x - 1.5, k * lane + 2, 3, lane - 4);
  }
}

function renderDatasets(st) {
  const parts = Object.entries(st.datasets).map(([id, d]) => {
    const rec = d.recording ? ` <span class="warn">recording ${esc(d.recording)}</span>` : "";
    const items = d.datasets.map((x) => `<li data-dataset="${esc(x.name)}">${esc(x.name)} <span class="dim">
      ${x.frames} frames, ${fmt(x.seconds, 1)} s, ${esc(x.features)}${x.actions ? `, ${x.actions} actions` : ""}
      ${x.weighted ? ", weighted" : ""}</span></li>`).join("");
    return `<div><b>${esc(id)}</b>${rec}<ul>${items || '<li class="dim">none yet</li>'}</ul></div>`;
  });
  $("#datasets").innerHTML = parts.join("") || '<span class="dim">no matcher answers</span>';
}

function renderServices(st) {
  const ago = (t) => `${Math.max(0, st.now - t).toFixed(0)} s`;
  $("#services").innerHTML = st.services.map((s) =>
    `<li data-service="${esc(s.service)}/${esc(s.id)}" data-alive="${s.alive}">${esc(s.service)}/${esc(s.id)}
     ${s.alive ? "" : `— missing for ${ago(s.since)}`}</li>`).join("") || '<li class="dim">none</li>';
  const dev = sbd.config ? sbd.config.device : "box";
  const ui = st.services.find((s) => s.service === "ui-buttons" && s.id === dev);
  $("#buttons-note").textContent = ui && ui.alive ? "" :
    `no ui-buttons for the box '${dev}' is running: the buttons do nothing until it is`;
}

// ---- joint plots ----------------------------------------------------------------------------------------
function drawJoints() {
  const box = $("#joints");
  const names = Object.keys(sbd.joints);
  if (!names.length) {
    if (!box.querySelector(".dim")) box.innerHTML = '<span class="dim">no joints/* heard</span>';
    return;
  }
  box.querySelector(":scope > .dim")?.remove();
  for (const el of box.querySelectorAll(".plot")) if (!sbd.joints[el.dataset.entity]) el.remove();
  for (const e of names) {
    let el = box.querySelector(`.plot[data-entity="${CSS.escape(e)}"]`);
    if (!el) {
      el = document.createElement("div");
      el.className = "plot"; el.dataset.entity = e;
      el.innerHTML = `<h3>${esc(e)}</h3><canvas></canvas>`;
      box.appendChild(el);
    }
    drawPlot(el.querySelector("canvas"), sbd.joints[e]);
  }
}

function drawPlot(c, h) {
  const r = c.getBoundingClientRect(), dpr = window.devicePixelRatio || 1;
  if (c.width !== Math.round(r.width * dpr)) {
    c.width = Math.round(r.width * dpr); c.height = Math.round(r.height * dpr);
  }
  const g = c.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.clearRect(0, 0, r.width, r.height);
  let lo = Infinity, hi = -Infinity;
  for (const pos of h.position) for (const p of pos) { lo = Math.min(lo, p); hi = Math.max(hi, p); }
  if (!isFinite(lo)) return;
  if (hi - lo < 0.2) { lo -= 0.1; hi += 0.1; }
  const span = sbd.config.joints_s, t1 = sbd.now;
  const X = (t) => r.width * (1 - (t1 - t) / span), Y = (p) => r.height - 12 - (r.height - 24) * (p - lo) / (hi - lo);
  g.strokeStyle = "#ddd"; g.beginPath(); g.moveTo(0, Y(0)); g.lineTo(r.width, Y(0)); g.stroke();
  h.name.forEach((name, k) => {
    g.strokeStyle = PALETTE[k % PALETTE.length]; g.lineWidth = 1.5; g.globalAlpha = h.stale ? 0.4 : 1;
    g.beginPath();
    h.t.forEach((t, i) => (i ? g.lineTo(X(t), Y(h.position[i][k])) : g.moveTo(X(t), Y(h.position[i][k]))));
    g.stroke();
    g.fillStyle = g.strokeStyle; g.font = "10px system-ui"; g.fillText(name, 4 + 60 * k, 10);
  });
  g.globalAlpha = 1;
  g.fillStyle = "#999"; g.fillText(`${hi.toFixed(2)} rad`, r.width - 60, 10);
  g.fillText(`${lo.toFixed(2)} rad`, r.width - 60, r.height - 2);
}

// ---- main loop ------------------------------------------------------------------------------------------
function frame() {
  showConnection();
  drawArena();
  drawJoints();
  requestAnimationFrame(frame);
}
connect();
requestAnimationFrame(frame);
