// The programs panel: one block per robot whose motions service publishes program/<robot> (live.programs). Its
// list and the selected program come from the service's queryables through POST /api/motions ({robot, op,
// request}: list, get with performed, select, edit, undo, redo, play, stop, record, delete); the program is
// drawn over the robot's 3-D view (and its simulated twin's): planned in purple, the last performance in green,
// the recording in progress in red (state/<robot>.effector, live.recordings), the chosen time in orange (and a
// joint or keyframe program's posture then, as a skeleton).
// A joint or keyframe program is drawn as the path of the tool centre point, by the page's own kinematics.
"use strict";

(() => {
  const COLOURS = { planned: "#6a1b9a", performed: "#2e7d32", recording: "#c62828", cursor: "#ef6c00" };
  const EDITS = ["up", "down", "left", "right", "forward", "back", "bigger", "smaller", "roll", "pitch", "yaw",
                 "faster", "slower", "smooth", "resample"];
  const REFRESH_MS = 3000;  // the list is read again at least this often (the service has no change stream)
  const minJerk = (u) => u * u * u * (10 - 15 * u + 6 * u * u);  // the player's easing between keyframes

  // robot -> {list, sim_robot, selected, loaded: {name, version, program, performed}, scrub, key, busy, note}
  const motions = (sbd.motions = {});
  sbd.programColours = COLOURS;

  const call = (robot, op, request = {}) => post("/api/motions", { client: sbd.client, robot, op, request });

  function entry(robot) {
    return (motions[robot] ||= { list: [], sim_robot: null, selected: null, loaded: null, scrub: 0, key: "",
                                 busy: false, fetched: 0, note: "", error: false, paths: {}, drawn: {} });
  }

  // The list, every REFRESH_MS; and the selected program with what its plays performed, when program/<robot>
  // says something changed (another program or version, a play that ended, a recording) or after an operation.
  async function refresh(robot, whole = true) {
    const m = entry(robot);
    if (m.busy) return;
    m.busy = true;
    try {
      const st = sbd.programs[robot] || {};
      m.key = `${st.program}:${st.version}:${st.playing}:${st.recording}`;
      m.fetched = performance.now();
      const list = await call(robot, "list");
      if (!list || list.error) { setNote(robot, list ? list.error : "the dashboard did not answer", true); return; }
      const selectedBefore = m.selected;
      m.list = list.programs; m.sim_robot = list.sim_robot; m.selected = list.selected;
      if (!whole && m.selected === selectedBefore && m.loaded) { render(robot); return; }
      if (m.selected) {
        const got = await call(robot, "get", { name: m.selected, performed: true });
        if (got && !got.error) {
          const p = got.program, changed = !m.loaded || m.loaded.name !== p.name || m.loaded.version !== got.version;
          m.loaded = { name: p.name, version: got.version, program: p, performed: got.performed || [],
                       played: got.played || [] };
          if (changed) { m.paths = {}; m.scrub = Math.min(m.scrub, p.t[p.t.length - 1]); }
          else m.paths = {};  // performances may have been added
        }
      } else {
        m.loaded = null;
      }
      render(robot);
    } finally {
      m.busy = false;
    }
  }
  sbd.refreshPrograms = refresh;

  function setNote(robot, text, error) {
    const m = entry(robot);
    m.note = text; m.error = !!error;
    const el = document.querySelector(`.programs[data-robot="${CSS.escape(robot)}"] .note`);
    if (el) { el.textContent = text; el.classList.toggle("error", !!error); }
  }

  async function op(robot, name, request, label) {
    const reply = await call(robot, name, request);
    if (!reply || reply.error) setNote(robot, `${label}: ${reply ? reply.error : "no answer"}`, true);
    else setNote(robot, `${label}: ${summary(reply)}`, false);
    await refresh(robot);
    return reply;
  }

  function summary(reply) {
    if (reply.playing) return `playing ${reply.playing} v${reply.version} on ${reply.on} (${reply.robot}, ` +
      `${reply.duration.toFixed(2)} s, ${reply.clock} time)`;
    if (reply.recording) return `recording ${reply.recording}` + (reply.starts_in ? ` in ${reply.starts_in.toFixed(1)} s` : "");
    if (reply.stopped !== undefined) return reply.stopped ? "stopped" : "nothing to stop";
    if (reply.trash) return `moved to the trash (${reply.trash})`;
    if (reply.version !== undefined) return `${reply.name} v${reply.version} of ${reply.versions}`;
    return "ok";
  }

  // The posture to store at the chosen time: the robot's joints now (joint programs) or its tool centre point.
  function keyframeHere(robot) {
    const m = entry(robot), p = m.loaded && m.loaded.program;
    if (!p) return setNote(robot, "keyframe: no program selected", true);
    let position;
    if (p.kind === "effector") {
      const b = sbd.bodies[robot];
      if (!b || !b.body || !b.body.tcp) return setNote(robot, "keyframe: this robot's tool centre point is not known", true);
      position = sbd.tcp(robot);
    } else {
      const h = sbd.joints[robot];
      if (!h || !h.position.length) return setNote(robot, "keyframe: no joints/" + robot + " heard", true);
      const q = sbd.jointMap(h.name, h.position[h.position.length - 1]);
      const missing = p.names.filter((n) => q[n] === undefined);
      if (missing.length) return setNote(robot, `keyframe: ${robot} has no joint ${missing.join(", ")}`, true);
      position = p.names.map((n) => q[n]);
    }
    return op(robot, "edit", { name: p.name, edit: "set_keyframe", args: { t: m.scrub, position } },
              `keyframe at ${m.scrub.toFixed(2)} s`);
  }

  // ---- the panel --------------------------------------------------------------------------------------------
  function block(robot) {
    const box = document.querySelector("#programs");
    let el = box.querySelector(`.programs[data-robot="${CSS.escape(robot)}"]`);
    if (el) return el;
    el = document.createElement("div");
    el.className = "programs"; el.dataset.robot = robot;
    const edits = EDITS.map((e) => `<button data-op="edit" data-edit="${e}">${e}</button>`).join("");
    el.innerHTML = `<h3>${esc(robot)} <span class="dim state"></span></h3>
      <ul class="list"></ul>
      <div>
        <div class="timeline"><input type="range" class="scrub" min="0" max="1" step="0.01" value="0">
          <span class="at">0.00 s</span></div>
        <canvas class="track" title="the program's points in time; the chosen time; the play's progress"></canvas>
        <div class="ops">
          <button data-op="record">● record</button><button data-op="stop">■ stop</button>
          <button data-op="play-sim">▶ play on sim</button><button data-op="play-robot">▶ play on robot</button>
          <button data-op="undo">undo</button><button data-op="redo">redo</button>
          <button data-op="keyframe" title="the robot's posture now, at the chosen time">keyframe here</button>
          <button data-op="delete">delete</button>
        </div>
        <div class="ops edits">${edits}</div>
        <p class="note dim"></p>
      </div>`;
    box.appendChild(el);
    el.querySelector(".scrub").addEventListener("input", (ev) => {
      entry(robot).scrub = Number(ev.target.value);
      el.querySelector(".at").textContent = `${entry(robot).scrub.toFixed(2)} s`;
    });
    el.querySelector(".list").addEventListener("click", (ev) => {
      const li = ev.target.closest("li[data-name]");
      if (li) op(robot, "select", { name: li.dataset.name }, `select ${li.dataset.name}`);
    });
    for (const btn of el.querySelectorAll("button[data-op]")) {
      btn.addEventListener("click", () => {
        const m = entry(robot), name = m.selected, what = btn.dataset.op;
        const named = name ? { name } : {};
        if (what === "edit") op(robot, "edit", { ...named, edit: btn.dataset.edit }, btn.dataset.edit);
        else if (what === "play-sim") op(robot, "play", { ...named, on: "sim" }, "play on sim");
        else if (what === "play-robot") op(robot, "play", { ...named, on: "robot" }, "play on robot");
        else if (what === "keyframe") keyframeHere(robot);
        else if (what === "record") op(robot, "record", {}, "record");
        else op(robot, what, what === "stop" ? {} : named, what);
      });
    }
    return el;
  }

  function render(robot) {
    const m = entry(robot), el = block(robot);
    const sig = JSON.stringify([m.list, m.selected]);
    if (el.dataset.sig !== sig) {
      el.dataset.sig = sig;
      el.querySelector(".list").innerHTML = m.list.length ? m.list.map((p) =>
        `<li data-name="${esc(p.name)}" class="${p.name === m.selected ? "selected" : ""}">${esc(p.name)}
         <span class="dim">${esc(p.kind)} v${p.version}/${p.versions} · ${p.points} pts · ${p.duration.toFixed(2)} s` +
        `${p.sim_played ? " · sim ✓" : ""}</span></li>`).join("") : `<li class="dim">no programs</li>`;
    }
    const p = m.loaded && m.loaded.program, scrub = el.querySelector(".scrub");
    const duration = p ? p.t[p.t.length - 1] : 0;
    if (Number(scrub.max) !== duration) { scrub.max = String(duration || 1); scrub.disabled = !p; }
  }

  function drawTrack(robot, el) {
    const c = el.querySelector("canvas.track"), m = entry(robot), p = m.loaded && m.loaded.program;
    const r = c.getBoundingClientRect(), dpr = window.devicePixelRatio || 1;
    if (c.width !== Math.round(r.width * dpr)) { c.width = Math.round(r.width * dpr); c.height = Math.round(r.height * dpr); }
    const g = c.getContext("2d");
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.clearRect(0, 0, r.width, r.height);
    if (!p) return;
    const dur = p.t[p.t.length - 1] || 1, x = (t) => 2 + (r.width - 4) * t / dur;
    const st = sbd.programs[robot] || {};
    if (st.playing) { g.fillStyle = "#c8e6c9"; g.fillRect(2, 0, (r.width - 4) * st.progress, r.height); }
    g.strokeStyle = COLOURS.planned; g.lineWidth = 1; g.beginPath();
    const step = Math.max(1, Math.floor(p.t.length / 400));
    for (let k = 0; k < p.t.length; k += step) {
      const h = p.kind === "keyframes" ? r.height : r.height / 2;
      g.moveTo(x(p.t[k]), r.height - h); g.lineTo(x(p.t[k]), r.height);
    }
    g.stroke();
    g.strokeStyle = COLOURS.cursor; g.lineWidth = 2.5; g.beginPath();
    g.moveTo(x(m.scrub), 0); g.lineTo(x(m.scrub), r.height); g.stroke();
  }

  function frame() {
    const robots = Object.keys(sbd.programs);
    document.querySelector("#programs-panel").hidden = !robots.length;
    for (const el of document.querySelectorAll(".programs")) if (!sbd.programs[el.dataset.robot]) el.remove();
    for (const robot of robots) {
      const m = entry(robot), st = sbd.programs[robot], el = block(robot);
      const key = `${st.program}:${st.version}:${st.playing}:${st.recording}`;
      if (!m.busy && key !== m.key) refresh(robot);
      else if (!m.busy && performance.now() - m.fetched > REFRESH_MS) refresh(robot, false);
      const rec = sbd.recordings[robot];
      el.querySelector(".state").textContent = `— ${st.mode}` + (st.program ? `, ${st.program} v${st.version}` : "") +
        (st.playing ? `, playing ${(100 * st.progress).toFixed(0)} %` : "") +
        (st.recording ? (st.starts_in > 0 ? `, recording in ${st.starts_in.toFixed(1)} s` :
                         `, recording ${st.recording} (${rec ? rec.n : 0} points)`) : "") +
        (st.stale ? " (not republished: is the motions service running?)" : "");
      drawTrack(robot, el);
    }
    requestAnimationFrame(frame);
  }
  requestAnimationFrame(frame);

  // ---- over the 3-D view -------------------------------------------------------------------------------------
  // The tool centre point's path of a program (base frame): an effector program's points as they are, a joint
  // or keyframe program's postures through the body's kinematics (keyframes eased in between as the player does).
  function tcpPath(body, kind, names, points) {
    if (kind === "effector") return points;
    if (!body.tcp) return [];
    const rows = [];
    for (let k = 0; k < points.length; k++) {
      if (kind === "keyframes" && k > 0) {
        for (let s = 1; s < 8; s++) {  // eased between two keys, as the player samples them
          const w = minJerk(s / 8);
          rows.push(points[k - 1].map((a, j) => a + (points[k][j] - a) * w));
        }
      }
      rows.push(points[k]);
    }
    return rows.map((row) => sbd.tcpOf(body, sbd.linkPoses(body, sbd.jointMap(names, row))));
  }

  function pointAt(p, t) {  // the program's point at time t (keyframes eased, samples linearly), base frame
    const ts = p.t;
    let k = 0;
    while (k < ts.length - 1 && ts[k + 1] < t) k++;
    if (k >= ts.length - 1) return p.points[ts.length - 1];
    let u = Math.min(1, Math.max(0, (t - ts[k]) / (ts[k + 1] - ts[k] || 1)));
    if (p.kind === "keyframes") u = minJerk(u);
    return p.points[k].map((a, j) => a + (p.points[k + 1][j] - a) * u);
  }

  function stroke(g, pts, colour, width, dash) {
    if (pts.length < 2) return;
    g.strokeStyle = colour; g.lineWidth = width; g.setLineDash(dash || []);
    g.beginPath();
    pts.forEach(([x, y], k) => (k ? g.lineTo(x, y) : g.moveTo(x, y)));
    g.stroke(); g.setLineDash([]);
  }

  sbd.overlays.push((g, view, P, poses, body) => {
    const root = poses[body.links[0].name];  // programs are in the robot's base frame
    const world = (p) => v3.add(root.p, qrot(root.q, p));
    for (const [robot, m] of Object.entries(motions)) {
      if (robot !== view && m.sim_robot !== view) continue;
      const drawn = (m.drawn[view] = { planned: [], performed: [], recording: [], cursor: null, skeleton: [] });
      const L = m.loaded;
      if (L) {
        const p = L.program, key = `${view}:${body.name}`;
        const paths = (m.paths[key] ||= {
          planned: tcpPath(body, p.kind, p.names, p.points),
          performed: (() => {
            const last = L.performed[L.performed.length - 1];
            if (!last || !last.points.length) return [];
            const kind = p.kind === "effector" ? "effector" : "joints";
            return tcpPath(body, kind, last.names || p.names, last.points);
          })(),
        });
        drawn.planned = paths.planned.filter(Boolean).map((q) => P(world(q)));
        drawn.performed = paths.performed.filter(Boolean).map((q) => P(world(q)));
        stroke(g, drawn.planned, COLOURS.planned, 2.5);
        stroke(g, drawn.performed, COLOURS.performed, 2, [5, 3]);
        let at = pointAt(p, m.scrub);
        if (p.kind !== "effector") {
          // the posture at the chosen time, as a skeleton of the links' origins (seed 002 edits it there)
          const posed = sbd.linkPoses(body, sbd.jointMap(p.names, at));
          at = sbd.tcpOf(body, posed);
          drawn.skeleton = body.links.filter((k) => posed[k.parent]).map((k) =>
            [P(v3.add(root.p, qrot(root.q, posed[k.parent].p))), P(v3.add(root.p, qrot(root.q, posed[k.name].p)))]);
          g.strokeStyle = COLOURS.cursor; g.lineWidth = 3; g.globalAlpha = 0.8; g.beginPath();
          for (const [[x0, y0], [x1, y1]] of drawn.skeleton) { g.moveTo(x0, y0); g.lineTo(x1, y1); }
          g.stroke(); g.globalAlpha = 1;
        }
        if (at) {
          const [x, y] = P(world(at));
          drawn.cursor = [x, y];
          g.fillStyle = COLOURS.cursor; g.beginPath(); g.arc(x, y, 5, 0, 2 * Math.PI); g.fill();
        }
      }
      const rec = robot === view ? sbd.recordings[robot] : null;
      if (rec) {
        drawn.recording = rec.points.map((q) => P(world(q)));
        stroke(g, drawn.recording, COLOURS.recording, 3);
      }
    }
  });
})();
