// The SBD dashboard page: one SSE stream in (/events: snapshot, live, status), JSON POSTs out (/api/press,
// /api/pose, /api/touch, /api/release), and GET /api/body/<robot> for the 3-D view. No build step, no library. `window.sbd` holds what the page knows (tests read it).
"use strict";

const $ = (sel) => document.querySelector(sel);
const sbd = (window.sbd = {
  connected: false, config: null, client: null, mode: "idle", status: null,
  poses: {},      // entity -> {x, y, theta, stale, n} (newest live frame)
  trails: {},     // entity -> [[t, x, y], ...] (dashboard clock)
  joints: {},     // entity -> {name: [..], t: [..], position: [[..], ..]}
  seen: {},       // entity -> message count of the last frame (a new count means a new message)
  drags: {},      // pointerId -> {entity, x, y, ...}: the markers being dragged, one per pointer
  colours: {},    // entity -> its colour for the session (the dashboard's; kept once told)
  drawn: null,    // what the arena's last frame drew: {entities: {e: {colour, alpha, px, py, trail, ..}}, scale, axes}
  bodies: {},     // robot -> {name, body (GET /api/body/<robot>), trail: [[t, x, y, z]], cam, faces, error}
  targets: {},    // robot -> {position, age, stale}: its effector target (newest live frame)
  touch: {},      // robot -> [sensor, ...] pressed now (touch/<robot> edges)
  touching: null, // {robot, sensor} while the mouse holds a face down
  programs: {},   // robot -> program/<robot> of its motions service (newest live frame)
  recordings: {}, // robot -> {name, n, points}: its recording in progress (state/<robot>.effector)
  overlays: [],   // (g, robot, project, poses, body) => void: drawn over each 3-D view (programs.js)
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
  sbd.actions = live.actions || [];  // action/<robot> of the last seconds: actions.js flashes them
  // each frame repeats the trail's last second at the pose rate: take the points newer than the page's newest
  for (const [e, p] of Object.entries(live.poses)) {
    const trail = (sbd.trails[e] ||= []);
    const newest = trail.length ? trail[trail.length - 1][0] : -Infinity;
    for (const pt of p.trail || []) if (pt[0] > newest) trail.push(pt);
    if (p.colour) sbd.colours[e] = p.colour;
  }
  for (const e of Object.keys(sbd.trails)) {
    const trail = sbd.trails[e];
    while (trail.length && trail[0][0] < live.now - cfg.trail_s) trail.shift();
    if (!trail.length && !live.poses[e]) delete sbd.trails[e];
  }
  for (const [e, j] of Object.entries(live.joints)) {
    let h = sbd.joints[e];
    if (!h || h.name.join() !== j.name.join()) h = sbd.joints[e] = { name: j.name, t: [], position: [] };
    if (sbd.seen["joints:" + e] !== j.n) {
      h.t.push(live.now); h.position.push(j.position);
      if (sbd.bodies[e] && sbd.bodies[e].body) pushTrail(e, live.now, j.name, j.position);
    }
    sbd.seen["joints:" + e] = j.n;
    while (h.t.length && h.t[0] < live.now - cfg.joints_s) { h.t.shift(); h.position.shift(); }
    h.stale = j.stale;
  }
  for (const e of Object.keys(sbd.joints)) if (!live.joints[e]) delete sbd.joints[e];
  sbd.targets = live.targets || {};
  sbd.touch = live.touch || {};
  sbd.programs = live.programs || {};
  sbd.recordings = live.recordings || {};
  for (const b of Object.values(sbd.bodies)) {
    while (b.trail.length && b.trail[0][0] < live.now - cfg.trail_s) b.trail.shift();
  }
}

function setMode(mode) {
  sbd.mode = mode;
  const el = $("#mode");
  el.dataset.mode = mode;
  el.textContent = mode;
}

// ---- the arena ------------------------------------------------------------------------------------------
const arena = $("#arena");
const MARGIN_M = 0.45;  // room outside the walls for the metre labels
const UNHEARD = "#9e9e9e";  // a puppet waiting for its first drag; every heard entity has its own colour
const AXIS_X = "#d32f2f", AXIS_Y = "#388e3c";
// The joint plots' lines and the timeline's datasets: colours in the order names first appear on this page.
const PALETTE = ["#1565c0", "#c62828", "#2e7d32", "#6a1b9a", "#ef6c00", "#00838f", "#ad1457", "#4e342e"];
const plotColours = {};
function plotColour(name) {
  if (!(name in plotColours)) plotColours[name] = PALETTE[Object.keys(plotColours).length % PALETTE.length];
  return plotColours[name];
}

// The dashboard gives each entity its colour for the session (state.py's `colour`); the page keeps the last one
// it was told, so a drag before the entity's first live frame is drawn in it too once known.
function colour(name) {
  const p = sbd.poses[name];
  if (p && p.colour) sbd.colours[name] = p.colour;
  return sbd.colours[name] || UNHEARD;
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

// Where each marker is drawn: its live pose, the drags in progress, or a puppet's waiting spot.
function markers() {
  const out = {};
  const puppets = sbd.config ? sbd.config.puppets : [];
  puppets.forEach((e, i) => {
    out[e] = { x: (i - (puppets.length - 1) / 2) * 1.5, y: 0, theta: 0, unheard: true, fade: 1 };
  });
  for (const [e, p] of Object.entries(sbd.poses)) out[e] = { ...p };
  for (const d of Object.values(sbd.drags)) {
    const m = (out[d.entity] ||= { theta: 0 });
    m.x = d.x; m.y = d.y; m.stale = false; m.unheard = false; m.fade = 1;
  }
  return out;
}
sbd.markers = markers;

// The marker under a point that no other pointer holds yet.
function markerAt(px, py) {
  const v = view();
  const held = new Set(Object.values(sbd.drags).map((d) => d.entity));
  let best = null, bestD = Math.max(0.3 * v.s, 16);
  for (const [e, m] of Object.entries(markers())) {
    if (held.has(e)) continue;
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
  const drawn = { entities: {}, scale: null, axes: null, ticks: [] };  // what this frame shows, for tests
  // grid, 1 m, labelled in metres below and left of the walls
  g.strokeStyle = "#e6e6e6"; g.lineWidth = 1; g.beginPath();
  for (let k = Math.ceil(-half); k <= half; k++) {
    let [a, b] = sbd.toScreen(k, -half), [c, d] = sbd.toScreen(k, half);
    g.moveTo(a, b); g.lineTo(c, d);
    [a, b] = sbd.toScreen(-half, k); [c, d] = sbd.toScreen(half, k);
    g.moveTo(a, b); g.lineTo(c, d);
  }
  g.stroke();
  g.fillStyle = "#777"; g.font = "10px system-ui, sans-serif";
  for (let k = Math.ceil(-half); k <= half; k++) {
    const [bx, by] = sbd.toScreen(k, -half), [lx, ly] = sbd.toScreen(-half, k);
    g.textAlign = "center"; g.fillText(String(k), bx, by + 13);
    g.textAlign = "right"; g.fillText(String(k), lx - 5, ly + 3);
    drawn.ticks.push(k);
  }
  // walls
  const [x0, y0] = sbd.toScreen(-half, half);
  g.strokeStyle = "#555"; g.lineWidth = 3; g.strokeRect(x0, y0, 2 * half * v.s, 2 * half * v.s);
  // the x and y axes through the origin, 1 m long with arrow heads
  const [ox, oy] = sbd.toScreen(0, 0), [xx, xy] = sbd.toScreen(1, 0), [yx, yy] = sbd.toScreen(0, 1);
  g.lineWidth = 3; g.font = "bold 12px system-ui, sans-serif"; g.textAlign = "center";
  for (const [col, ex, ey, dx, dy, name] of [[AXIS_X, xx, xy, 1, 0, "x"], [AXIS_Y, yx, yy, 0, -1, "y"]]) {
    g.strokeStyle = col; g.fillStyle = col;
    g.beginPath(); g.moveTo(ox, oy); g.lineTo(ex, ey); g.stroke();
    g.beginPath(); g.moveTo(ex + 7 * dx, ey + 7 * dy);
    g.lineTo(ex - 4 * dy, ey + 4 * dx); g.lineTo(ex + 4 * dy, ey - 4 * dx); g.closePath(); g.fill();
    g.fillText(name, ex + 16 * dx + (dy ? 9 : 0), ey + 16 * dy + (dx ? 4 : 0));
  }
  drawn.axes = { origin: [ox, oy], x: [xx, xy], y: [yx, yy], colours: [AXIS_X, AXIS_Y] };
  // a 1 m scale bar in the top-left margin
  const [sx0, sy0] = sbd.toScreen(-half, half + MARGIN_M * 0.45), sx1 = sx0 + v.s;
  g.strokeStyle = "#222"; g.fillStyle = "#222"; g.lineWidth = 3;
  g.beginPath(); g.moveTo(sx0, sy0 - 4); g.lineTo(sx0, sy0); g.lineTo(sx1, sy0); g.lineTo(sx1, sy0 - 4); g.stroke();
  g.font = "11px system-ui, sans-serif"; g.textAlign = "left"; g.fillText("1 m", sx1 + 6, sy0 + 1);
  drawn.scale = { metres: 1, from: [sx0, sy0], to: [sx1, sy0] };
  const shown = markers();
  // trails, at the pose rate: only of what is on the arena, fading with it
  for (const [e, trail] of Object.entries(sbd.trails)) {
    const m = shown[e];
    if (!m || trail.length < 2) continue;
    g.strokeStyle = colour(e); g.lineWidth = 2;
    for (let k = 1; k < trail.length; k++) {
      g.globalAlpha = (0.1 + 0.6 * (k / trail.length)) * m.fade;
      const [a, b] = sbd.toScreen(trail[k - 1][1], trail[k - 1][2]), [c, d] = sbd.toScreen(trail[k][1], trail[k][2]);
      g.beginPath(); g.moveTo(a, b); g.lineTo(c, d); g.stroke();
    }
    g.globalAlpha = 1;
  }
  // markers
  for (const [e, m] of Object.entries(shown)) {
    const [px, py] = drawMarker(g, v, e, m);
    drawn.entities[e] = { colour: m.unheard ? UNHEARD : colour(e), alpha: m.fade, stale: !!m.stale,
                          unheard: !!m.unheard, x: m.x, y: m.y, px, py, robot: isRobot(e),
                          trail: shown[e] && sbd.trails[e] ? sbd.trails[e].length : 0 };
  }
  sbd.drawn = drawn;
  showLegend(drawn.entities);
}

function drawMarker(g, v, e, m) {
  const [sx, sy] = sbd.toScreen(m.x, m.y);
  const robot = isRobot(e);
  const r = (robot ? 0.17 : 0.12) * v.s;  // a Create is 0.34 m across; a person's footprint is our choice
  const c = m.unheard ? UNHEARD : colour(e);
  g.save();
  g.globalAlpha = m.fade;  // a stale entity fades out, then the dashboard stops sending it
  g.translate(sx, sy); g.rotate(-m.theta);
  g.fillStyle = m.unheard ? c + "40" : c; g.strokeStyle = m.stale ? UNHEARD : "#222"; g.lineWidth = 1.5;
  if (m.unheard) { g.strokeStyle = c; g.setLineDash([4, 3]); }
  g.beginPath();
  if (robot) g.arc(0, 0, r, 0, 2 * Math.PI);
  else { g.moveTo(r * 1.6, 0); g.arc(0, 0, r, 0.6, 2 * Math.PI - 0.6); g.closePath(); }
  g.fill(); g.stroke();
  g.setLineDash([]);
  g.strokeStyle = "#fff"; g.lineWidth = 2.5;  // heading
  g.beginPath(); g.moveTo(0, 0); g.lineTo(r * (robot ? 1.0 : 1.4), 0); g.stroke();
  g.restore();
  g.save();
  g.globalAlpha = m.fade;
  g.fillStyle = "#333"; g.font = "12px system-ui, sans-serif"; g.textAlign = "center";
  g.fillText(e + (m.unheard ? " (drag me)" : m.stale ? ` (lost ${m.age.toFixed(0)} s)` : ""), sx, sy + r + 14);
  g.restore();
  return [sx, sy];
}

// The legend under the arena: each entity drawn now, in its colour (rebuilt only when it changes).
let legendKey = "";
function showLegend(entities) {
  const rows = Object.entries(entities).sort(([a], [b]) => a.localeCompare(b)).map(([e, d]) => ({
    e, colour: d.colour, robot: d.robot, state: d.unheard ? "unheard" : d.stale ? "fading" : "live" }));
  const key = JSON.stringify(rows);
  if (key === legendKey) return;
  legendKey = key;
  $("#legend").innerHTML = rows.map((r) => `<li data-entity="${esc(r.e)}" data-state="${r.state}"
    data-colour="${r.colour}"><span class="swatch${r.robot ? " robot" : ""}" style="background:${r.colour}"></span>
    ${esc(r.e)}<span class="dim">${r.robot ? "robot" : ""}${r.state === "live" ? "" : ` · ${r.state === "unheard" ?
      "not heard yet" : "lost"}`}</span></li>`).join("");
}

// ---- dragging -------------------------------------------------------------------------------------------
// Each pointer (a mouse, each finger on a touch screen, each pen) drags its own marker, so the person and the
// robot can be moved together as on a tabletop. The page sends where each marker is; the dashboard publishes
// every dragged marker at a steady 40 Hz while its drag lasts, and ends a drag it has not heard of for 0.5 s
// (so the page repeats itself while a pointer rests).
const DRAG_PERIOD_MS = 25, DRAG_KEEPALIVE_MS = 200;
let dragTimer = null;

function eventWorld(ev) {
  const r = arena.getBoundingClientRect();
  const half = sbd.config.arena_m / 2;
  const [x, y] = sbd.toWorld(ev.clientX - r.left, ev.clientY - r.top);
  return [Math.min(Math.max(x, -half), half), Math.min(Math.max(y, -half), half)];
}

function sendDrag(d, end) {
  if (d.posting && !end) return;  // one request in flight per drag; the end always goes
  const moved = d.x !== d.sent.x || d.y !== d.sent.y;
  if (!end && !moved && performance.now() - d.sent.at < DRAG_KEEPALIVE_MS) return;
  d.sent = { x: d.x, y: d.y, at: performance.now() };
  d.posting = true;
  post("/api/pose", { client: sbd.client, entity: d.entity, x: d.x, y: d.y, end }).then((reply) => {
    if (reply && reply.error) $("#drag-note").textContent = reply.error;
  }).finally(() => { d.posting = false; });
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
  const d = (sbd.drags[ev.pointerId] = { entity: e, x, y, posting: false, sent: { x: NaN, y: NaN, at: 0 } });
  arena.setPointerCapture(ev.pointerId);
  arena.classList.add("dragging");
  sendDrag(d, false);
  dragTimer ||= setInterval(() => Object.values(sbd.drags).forEach((dd) => sendDrag(dd, false)), DRAG_PERIOD_MS);
});

arena.addEventListener("pointermove", (ev) => {
  const d = sbd.drags[ev.pointerId];
  if (d) [d.x, d.y] = eventWorld(ev);
});

function endDrag(ev) {
  const d = sbd.drags[ev.pointerId];
  if (!d) return;
  delete sbd.drags[ev.pointerId];
  sendDrag(d, true);
  if (!Object.keys(sbd.drags).length) {
    clearInterval(dragTimer);
    dragTimer = null;
    arena.classList.remove("dragging");
  }
}
arena.addEventListener("pointerup", endDrag);
arena.addEventListener("pointercancel", endDrag);

// ---- the teaching buttons: presses of the virtual box ---------------------------------------------------
// Requests go one after the other: a button's up must never overtake its down (each would otherwise take its
// own connection and its own server thread).
let queue = Promise.resolve();
function post(path, body) {
  if (path === "/api/press" && sbd.device) body = { ...body, device: sbd.device };  // robots.js: a robot's box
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
  // Robots taught alone (mode/<robot>) need no session-wide mode: say theirs instead of a warning.
  const own = Object.entries(st.robot_modes || {});
  $("#mode-note").textContent = st.mode_owned ? "" :
    st.mode_age === null && own.length ? `each robot has its own mode: ${own.map(([r, m]) => `${r} ${m}`).join(", ")}` :
    st.mode_age === null ? "no mode heard yet (is ui-buttons running?)" :
    `nobody has republished the mode for ${st.mode_age.toFixed(0)} s`;
  renderMatchers(st);
  renderDatasets(st);
  renderServices(st);
  loadBodies(st.bodies || {});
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
    g.fillStyle = plotColour(String(s.dataset));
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
  // Joint names side by side at their measured widths, wrapping before the range label (an arm's are long).
  g.font = "10px system-ui";
  let nx = 4, ny = 10;
  h.name.forEach((name, k) => {
    g.strokeStyle = PALETTE[k % PALETTE.length]; g.lineWidth = 1.5; g.globalAlpha = h.stale ? 0.4 : 1;
    g.beginPath();
    h.t.forEach((t, i) => (i ? g.lineTo(X(t), Y(h.position[i][k])) : g.moveTo(X(t), Y(h.position[i][k]))));
    g.stroke();
    const w = g.measureText(name).width;
    if (nx > 4 && nx + w > r.width - 64) { nx = 4; ny += 11; }
    g.fillStyle = g.strokeStyle; g.fillText(name, nx, ny);
    nx += w + 8;
  });
  g.globalAlpha = 1;
  g.fillStyle = "#999"; g.fillText(`${hi.toFixed(2)} rad`, r.width - 60, 10);
  g.fillText(`${lo.toFixed(2)} rad`, r.width - 60, r.height - 2);
}

// ---- arms and humanoids in 3-D --------------------------------------------------------------------------
// Drawn from the body (GET /api/body/<robot>: links with pos, quat w x y z, hinge axis, box) and joints/<robot>,
// with MuJoCo's kinematics: a link's pose = its parent's ∘ (pos, quat) ∘ rotation(axis, joint angle). No 3-D
// library: each link box's six faces are projected (perspective) and painted back to front on a 2-D canvas.
const FACE_AXES = { front: [0, 1], back: [0, -1], left: [1, 1], right: [1, -1], top: [2, 1], bottom: [2, -1] };
const LINK_COLOURS = ["#78909c", "#b0bec5", "#90a4ae", "#cfd8dc"];
const TOUCH_COLOUR = "#ff6d00";

const v3 = {
  add: (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]],
  sub: (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]],
  scale: (a, k) => [a[0] * k, a[1] * k, a[2] * k],
  dot: (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2],
  cross: (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]],
  unit: (a) => { const n = Math.hypot(...a) || 1; return [a[0] / n, a[1] / n, a[2] / n]; },
};
function qmul(a, b) {  // Hamilton product, w x y z
  return [a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3], a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
          a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1], a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]];
}
function qrot(q, v) {  // q v q*
  const u = [q[1], q[2], q[3]], t = v3.scale(v3.cross(u, v), 2);
  return v3.add(v3.add(v, v3.scale(t, q[0])), v3.cross(u, t));
}
function qaxis(axis, angle) {
  const a = v3.unit(axis), s = Math.sin(angle / 2);
  return [Math.cos(angle / 2), a[0] * s, a[1] * s, a[2] * s];
}

// World pose {q, p} of every link for joint angles `q` (name -> rad; a joint not given is at its rest angle).
function linkPoses(body, q) {
  const poses = {};
  for (const link of body.links) {
    const parent = poses[link.parent] ||
      { q: [1, 0, 0, 0], p: [0, 0, body.floating ? body.start_height : 0] };  // the root (a humanoid's trunk hangs)
    let rot = qmul(parent.q, link.quat);
    if (link.joint) rot = qmul(rot, qaxis(link.axis, q[link.joint] ?? body.rest[link.joint] ?? 0));
    poses[link.name] = { q: rot, p: v3.add(parent.p, qrot(parent.q, link.pos)) };
  }
  return poses;
}
sbd.linkPoses = linkPoses;
sbd.jointMap = (names, positions) => jointMap(names, positions);
sbd.tcpOf = (body, poses) => tcpOf(body, poses);

function jointMap(names, positions) {
  const q = {};
  names.forEach((n, k) => { q[n] = positions[k]; });
  return q;
}

function tcpOf(body, poses) {
  if (!body.tcp) return null;
  const pose = poses[body.tcp.link];
  return v3.add(pose.p, qrot(pose.q, body.tcp.pos));
}

// The robot's joints now: the newest joints/<robot> (the body's rest pose before any is heard).
function currentJoints(robot) {
  const h = sbd.joints[robot];
  return h && h.position.length ? jointMap(h.name, h.position[h.position.length - 1]) : {};
}
sbd.tcp = (robot) => { const b = sbd.bodies[robot].body; return tcpOf(b, linkPoses(b, currentJoints(robot))); };

function pushTrail(robot, now, names, positions) {
  const b = sbd.bodies[robot];
  const p = tcpOf(b.body, linkPoses(b.body, jointMap(names, positions)));
  if (p) b.trail.push([now, ...p]);
}

// The boxes' corners in their link's frame, and where the camera looks: the rest pose's middle.
function boxCorners(link, sign) {
  return link.geom_pos.map((c, i) => c + sign[i] * link.size[i]);
}
function framing(body) {
  const poses = linkPoses(body, {}), pts = [];
  for (const link of body.links) {
    if (!link.size) { pts.push(poses[link.name].p); continue; }
    for (const sx of [-1, 1]) for (const sy of [-1, 1]) for (const sz of [-1, 1]) {
      const pose = poses[link.name];
      pts.push(v3.add(pose.p, qrot(pose.q, boxCorners(link, [sx, sy, sz]))));
    }
  }
  const lo = [0, 1, 2].map((i) => Math.min(...pts.map((p) => p[i])));
  const hi = [0, 1, 2].map((i) => Math.max(...pts.map((p) => p[i])));
  const centre = lo.map((l, i) => (l + hi[i]) / 2);
  // the arm may reach anywhere around its base: frame a sphere of its whole length, not only the rest pose
  const reach = Math.max(0.05, ...pts.map((p) => Math.hypot(...v3.sub(p, centre))));
  return { centre, reach, yaw: -2.3, pitch: 0.45 };
}

function loadBodies(bodies) {
  for (const [robot, name] of Object.entries(bodies)) {
    const have = sbd.bodies[robot];
    if (have && have.name === name) continue;
    sbd.bodies[robot] = { name, body: null, trail: [], cam: null, faces: [], error: null };
    fetch(`/api/body/${encodeURIComponent(robot)}`).then((r) => r.json()).then((reply) => {
      const b = sbd.bodies[robot];
      if (!b || b.name !== name) return;  // it changed meanwhile: the newer fetch wins
      if (reply.error) { b.error = reply.error; return; }
      b.body = reply;
      b.cam = framing(reply);
      const h = sbd.joints[robot];  // the trail of the history the page already has
      if (h) h.t.forEach((t, k) => pushTrail(robot, t, h.name, h.position[k]));
    }).catch((err) => { if (sbd.bodies[robot]) sbd.bodies[robot].error = String(err); });
  }
}

// Camera: orbiting `cam.centre` at (yaw, pitch), z up; perspective with the whole reach in view.
function camera(cam, w, h) {
  const d = [Math.cos(cam.pitch) * Math.cos(cam.yaw), Math.cos(cam.pitch) * Math.sin(cam.yaw), Math.sin(cam.pitch)];
  const dist = cam.reach * 3.2 * (cam.zoom || 1);
  const eye = v3.add(cam.centre, v3.scale(d, dist));
  const f = v3.scale(d, -1), r = v3.unit(v3.cross(f, [0, 0, 1])), u = v3.cross(r, f);
  const focal = Math.min(w, h) * 1.25;
  const project = (p) => {
    const v = v3.sub(p, eye), z = Math.max(v3.dot(v, f), 1e-3);
    return [w / 2 + focal * v3.dot(v, r) / z, h / 2 - focal * v3.dot(v, u) / z, z];
  };
  return { eye, project };
}

function bodyPanel(robot) {
  const box = $("#bodies");
  let el = box.querySelector(`.body3d[data-robot="${CSS.escape(robot)}"]`);
  if (!el) {
    el = document.createElement("div");
    el.className = "body3d"; el.dataset.robot = robot;
    el.innerHTML = `<h3>${esc(robot)} <span class="dim name"></span></h3><canvas></canvas>
      <div class="dim touching">drag to turn · wheel to zoom · hold a face down to touch it</div>`;
    box.appendChild(el);
    setupBodyCanvas(robot, el.querySelector("canvas"));
  }
  return el;
}

function drawBodies() {
  const robots = Object.keys(sbd.bodies);
  $("#bodies-panel").hidden = !robots.length;
  for (const el of document.querySelectorAll(".body3d")) if (!sbd.bodies[el.dataset.robot]) el.remove();
  for (const robot of robots) {
    const el = bodyPanel(robot), b = sbd.bodies[robot];
    el.querySelector(".name").textContent = b.body ? `${b.name} (${b.body.kind})` : b.error || `${b.name}…`;
    if (b.body) drawBody(el.querySelector("canvas"), robot, b);
    const lit = sbd.touch[robot] || [];
    el.querySelector(".touching").textContent = lit.length ? `touched: ${lit.join(", ")}` :
      "drag to turn · wheel to zoom · hold a face down to touch it";
  }
}

function drawBody(c, robot, b) {
  const r = c.getBoundingClientRect(), dpr = window.devicePixelRatio || 1;
  if (c.width !== Math.round(r.width * dpr) || c.height !== Math.round(r.height * dpr)) {
    c.width = Math.round(r.width * dpr); c.height = Math.round(r.height * dpr);
  }
  const g = c.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.fillStyle = "#fbfbf8"; g.fillRect(0, 0, r.width, r.height);
  const body = b.body, cam = camera(b.cam, r.width, r.height), P = cam.project;
  const stale = sbd.joints[robot] ? sbd.joints[robot].stale : true;
  // the floor: a grid every 5 cm around the base, and the base frame's axes (x red, y green, z blue)
  const step = 0.05, n = Math.ceil(b.cam.reach * 1.2 / step);
  g.strokeStyle = "#e4e4e0"; g.lineWidth = 1; g.beginPath();
  for (let k = -n; k <= n; k++) {
    for (const [a, bb] of [[[k * step, -n * step, 0], [k * step, n * step, 0]], [[-n * step, k * step, 0], [n * step, k * step, 0]]]) {
      const [x0, y0] = P(a), [x1, y1] = P(bb);
      g.moveTo(x0, y0); g.lineTo(x1, y1);
    }
  }
  g.stroke();
  const o = P([0, 0, 0]);
  [["#e57373", [1, 0, 0]], ["#81c784", [0, 1, 0]], ["#64b5f6", [0, 0, 1]]].forEach(([col, a]) => {
    const e = P(v3.scale(a, b.cam.reach * 0.4));
    g.strokeStyle = col; g.lineWidth = 2; g.beginPath(); g.moveTo(o[0], o[1]); g.lineTo(e[0], e[1]); g.stroke();
  });
  // the links' faces: the ones facing the camera, far to near
  const poses = linkPoses(body, currentJoints(robot));
  const lit = new Set(sbd.touch[robot] || []);
  const held = sbd.touching && sbd.touching.robot === robot ? sbd.touching.sensor : null;
  const faces = [];
  body.links.forEach((link, li) => {
    if (!link.size) return;
    const pose = poses[link.name];
    for (const [face, [axis, sign]] of Object.entries(FACE_AXES)) {
      const [i, j] = [0, 1, 2].filter((a) => a !== axis);
      const corners = [[-1, -1], [1, -1], [1, 1], [-1, 1]].map(([si, sj]) => {
        const s = [0, 0, 0]; s[axis] = sign; s[i] = si; s[j] = sj;
        return v3.add(pose.p, qrot(pose.q, boxCorners(link, s)));
      });
      const normal = qrot(pose.q, [0, 1, 2].map((a) => (a === axis ? sign : 0)));
      const mid = v3.scale(corners.reduce(v3.add), 0.25);
      if (v3.dot(normal, v3.sub(cam.eye, mid)) <= 0) continue;  // facing away
      const pts = corners.map(P);
      faces.push({ sensor: `${link.name}/${face}`, pts, depth: P(mid)[2], normal, li });
    }
  });
  faces.sort((a, b2) => b2.depth - a.depth);
  const light = v3.unit(v3.add(v3.sub(cam.eye, b.cam.centre), [0, 0, b.cam.reach * 2]));
  for (const f of faces) {
    const shade = 0.55 + 0.45 * Math.max(0, v3.dot(f.normal, light));
    const base = lit.has(f.sensor) ? TOUCH_COLOUR : LINK_COLOURS[f.li % LINK_COLOURS.length];
    g.fillStyle = shadeColour(base, lit.has(f.sensor) ? 1 : shade);
    g.globalAlpha = stale ? 0.5 : 1;
    g.beginPath(); f.pts.forEach(([x, y], k) => (k ? g.lineTo(x, y) : g.moveTo(x, y))); g.closePath();
    g.fill();
    g.strokeStyle = f.sensor === held ? "#e65100" : "#455a64"; g.lineWidth = f.sensor === held ? 2.5 : 0.8;
    g.stroke();
  }
  g.globalAlpha = 1;
  b.faces = faces;  // near last: hit tests go from the end
  // the effector's trail, the tool centre point and the current target, over the body
  if (b.trail.length > 1) {
    g.strokeStyle = "#1565c0"; g.lineWidth = 2;
    for (let k = 1; k < b.trail.length; k++) {
      const [x0, y0] = P(b.trail[k - 1].slice(1)), [x1, y1] = P(b.trail[k].slice(1));
      g.globalAlpha = 0.15 + 0.75 * (k / b.trail.length);
      g.beginPath(); g.moveTo(x0, y0); g.lineTo(x1, y1); g.stroke();
    }
    g.globalAlpha = 1;
  }
  const tcp = tcpOf(body, poses);
  if (tcp) {
    const [x, y] = P(tcp);
    g.fillStyle = "#1565c0"; g.beginPath(); g.arc(x, y, 4, 0, 2 * Math.PI); g.fill();
  }
  const target = sbd.targets[robot];
  if (target) {
    const root = poses[body.links[0].name];  // the target is in the robot's base frame
    const wp = v3.add(root.p, qrot(root.q, target.position));
    const [x, y] = P(wp), d = 7, col = target.stale ? "#9e9e9e" : "#c62828";
    g.strokeStyle = col; g.lineWidth = 2;
    g.beginPath(); g.moveTo(x - d, y); g.lineTo(x + d, y); g.moveTo(x, y - d); g.lineTo(x, y + d); g.stroke();
    g.beginPath(); g.arc(x, y, d, 0, 2 * Math.PI); g.stroke();
    if (tcp) {
      const [tx, ty] = P(tcp);
      g.setLineDash([4, 3]); g.lineWidth = 1;
      g.beginPath(); g.moveTo(tx, ty); g.lineTo(x, y); g.stroke(); g.setLineDash([]);
    }
    g.fillStyle = col; g.font = "11px system-ui, sans-serif"; g.textAlign = "left";
    g.fillText(target.stale ? `target, ${target.age.toFixed(0)} s old` : "target", x + d + 3, y + 4);
  }
  for (const overlay of sbd.overlays) overlay(g, robot, P, poses, body);
  g.fillStyle = "#999"; g.font = "11px system-ui, sans-serif"; g.textAlign = "left";
  g.fillText(stale ? "no joints heard (rest pose)" : "", 6, r.height - 6);
}

function shadeColour(hex, k) {
  const n = parseInt(hex.slice(1), 16);
  const c = [(n >> 16) & 255, (n >> 8) & 255, n & 255].map((v) => Math.round(Math.min(255, v * k)));
  return `rgb(${c[0]},${c[1]},${c[2]})`;
}

// The nearest face under a point (CSS px in the canvas), as last drawn; null for none.
function faceAt(robot, px, py) {
  const faces = (sbd.bodies[robot] && sbd.bodies[robot].faces) || [];
  for (let k = faces.length - 1; k >= 0; k--) {
    const pts = faces[k].pts;
    let inside = true, side = 0;
    for (let i = 0; i < 4 && inside; i++) {
      const [x0, y0] = pts[i], [x1, y1] = pts[(i + 1) % 4];
      const z = (x1 - x0) * (py - y0) - (y1 - y0) * (px - x0);
      if (Math.abs(z) < 1e-9) continue;
      if (!side) side = Math.sign(z); else if (Math.sign(z) !== side) inside = false;
    }
    if (inside && side) return faces[k].sensor;
  }
  return null;
}
sbd.faceAt = faceAt;
// Where a face is drawn (its middle, CSS px in the canvas), if it faces the camera; for tests.
sbd.faceCentre = (robot, sensor) => {
  const f = (sbd.bodies[robot].faces || []).find((x) => x.sensor === sensor);
  return f ? [f.pts.reduce((s, p) => s + p[0], 0) / 4, f.pts.reduce((s, p) => s + p[1], 0) / 4] : null;
};

// Press on a face: touch/<robot> pressed until the mouse is let go (the press's length is the touch's);
// press elsewhere and drag: turn the view.
function setupBodyCanvas(robot, c) {
  let orbit = null;
  const release = () => {
    orbit = null;
    c.classList.remove("turning");
    const t = sbd.touching;
    if (!t || t.robot !== robot) return;
    sbd.touching = null;
    post("/api/touch", { client: sbd.client, robot, sensor: t.sensor, pressed: false });
  };
  c.addEventListener("pointerdown", (ev) => {
    const b = sbd.bodies[robot];
    if (!b || !b.body) return;
    const r = c.getBoundingClientRect();
    c.setPointerCapture(ev.pointerId);
    const sensor = faceAt(robot, ev.clientX - r.left, ev.clientY - r.top);
    if (sensor) {
      sbd.touching = { robot, sensor };
      post("/api/touch", { client: sbd.client, robot, sensor, pressed: true }).then((reply) => {
        if (reply && reply.error) c.parentElement.querySelector(".touching").textContent = reply.error;
      });
    } else {
      orbit = { x: ev.clientX, y: ev.clientY };
      c.classList.add("turning");
    }
  });
  c.addEventListener("pointermove", (ev) => {
    const b = sbd.bodies[robot];
    if (!orbit || !b || !b.cam) return;
    b.cam.yaw -= (ev.clientX - orbit.x) * 0.01;
    b.cam.pitch = Math.min(1.5, Math.max(-1.5, b.cam.pitch + (ev.clientY - orbit.y) * 0.01));
    orbit = { x: ev.clientX, y: ev.clientY };
  });
  c.addEventListener("pointerup", release);
  c.addEventListener("pointercancel", release);
  c.addEventListener("lostpointercapture", release);
  c.addEventListener("wheel", (ev) => {
    const b = sbd.bodies[robot];
    if (!b || !b.cam) return;
    ev.preventDefault();
    b.cam.zoom = Math.min(4, Math.max(0.3, (b.cam.zoom || 1) * Math.exp(ev.deltaY * 0.001)));
  }, { passive: false });
}

// ---- main loop ------------------------------------------------------------------------------------------
function frame() {
  showConnection();
  drawArena();
  drawJoints();
  drawBodies();
  requestAnimationFrame(frame);
}
connect();
requestAnimationFrame(frame);
