// Discrete actions you can see (seed 000's happy/sad sounds): every action/<robot> the matcher (or a wizard in
// imitate) sends a robot flashes over the arena for a moment, named and coloured by the action. Reads
// `sbd.actions` ([{robot, action, age, n}] of the last seconds), which dashboard.js keeps from the live frames;
// counts what it showed in `sbd.flashed` (tests read it). Its own file so that the rest of the page does not
// change for it.
"use strict";

(() => {
  const sbd = window.sbd;
  const FLASH_MS = 1500;  // how long a badge stays (our choice: long enough to read, short enough not to pile up)
  const COLOURS = { happy: "#f2b705", sad: "#3b6fd6" };
  sbd.flashed = 0;
  sbd.lastFlash = null;
  let seen = 0;  // the highest action number shown (the dashboard numbers them as they arrive)

  const panel = document.querySelector("#arena-panel");
  if (!panel) return;
  panel.style.position = "relative";
  const box = document.createElement("div");
  box.id = "actions";
  box.setAttribute("aria-live", "polite");
  box.style.cssText = "position:absolute;top:2.4em;right:1em;display:flex;flex-direction:column;gap:.3em;" +
    "align-items:flex-end;pointer-events:none;z-index:2";
  panel.appendChild(box);

  function flash(a) {
    const el = document.createElement("div");
    el.className = "action-flash";
    el.dataset.robot = a.robot;
    el.dataset.action = a.action;
    el.textContent = `${a.robot}: ${a.action} ♪`;
    el.style.cssText = `background:${COLOURS[a.action] || "#888"};color:#fff;font-weight:600;padding:.3em .7em;` +
      "border-radius:1em;box-shadow:0 1px 4px rgba(0,0,0,.3);transition:opacity .4s;opacity:1";
    box.appendChild(el);
    setTimeout(() => { el.style.opacity = "0"; }, FLASH_MS - 400);
    setTimeout(() => el.remove(), FLASH_MS);
    sbd.flashed += 1;
    sbd.lastFlash = { robot: a.robot, action: a.action };
  }

  setInterval(() => {
    const fresh = (sbd.actions || []).filter((a) => a.n > seen).sort((a, b) => a.n - b.n);
    for (const a of fresh) {
      seen = a.n;
      if (a.age * 1000 < FLASH_MS) flash(a);  // one heard long ago (a page that just connected) is not news
    }
  }, 100);
})();
