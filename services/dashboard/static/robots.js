// Several robots in one session (docs/WIRE.md §10.1): a selector of the teaching box the buttons press — the
// session's box (every robot) or a box that teaches one robot alone (ui-buttons --robot) — and each robot's
// mode. Reads `sbd.status` (robot_modes, boxes), which dashboard.js keeps; sets `sbd.device`, which its
// /api/press posts carry. Its own file so that the rest of the page does not change for it.
"use strict";

(() => {
  const sbd = window.sbd;
  sbd.device = null;  // the box the teaching buttons press; null: the dashboard's own --device
  const root = document.querySelector("#robots");
  const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));
  let shown = "";

  function choices(st) {
    const own = sbd.config ? sbd.config.device : "box";
    const out = [{ device: own, label: `every robot (${own})` }];
    for (const b of st.boxes || []) {
      if (b.robot) out.push({ device: b.device, label: `${b.robot} (${b.device})`, robot: b.robot });
      else if (b.device !== own) out.push({ device: b.device, label: `every robot (${b.device})` });
    }
    return out;
  }

  function render() {
    const st = sbd.status;
    if (!root || !st || !st.robot_modes) return;
    const list = choices(st);
    const key = JSON.stringify([st.robot_modes, list, sbd.device]);
    if (key === shown) return;
    shown = key;
    if (sbd.device && !list.some((c) => c.device === sbd.device)) sbd.device = null;  // its box went away
    const current = sbd.device || list[0].device;
    const options = list.map((c) => `<option value="${esc(c.device)}"${c.device === current ? " selected" : ""}>` +
                                    `${esc(c.label)}</option>`).join("");
    const modes = Object.entries(st.robot_modes).map(([robot, mode]) =>
      `<li data-robot="${esc(robot)}"><span class="mode" data-mode="${esc(mode)}">${esc(mode)}</span> ` +
      `${esc(robot)}</li>`).join("");
    root.innerHTML = `<label>teach <select id="robot-select">${options}</select></label>` +
                     `<ul id="robot-modes">${modes}</ul>`;
    root.querySelector("#robot-select").addEventListener("change", (ev) => {
      sbd.device = ev.target.value === (sbd.config && sbd.config.device) ? null : ev.target.value;
      const dev = document.querySelector("#device");
      if (dev) dev.textContent = ev.target.value;
      render();
    });
  }

  setInterval(render, 250);
})();
