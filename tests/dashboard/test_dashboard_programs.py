"""The dashboard's programs panel in a real headless Chromium: a motions service (served in this process) behind
the dashboard process; the list, the selected program drawn over the arm's 3-D view (planned, performed after a
play on the simulated twin, the live recording in red), the timeline's chosen time, the edit, undo, play and
keyframe buttons, and the refusal to play on the robot before the twin. Screenshot: out/test-artifacts/."""
import time

import numpy as np
import pytest

from common.config import parse
from services.motions.service import MotionsOptions, MotionsService
from support import Collector, wait_for, wait_status
from test_dashboard import Dash, new_page, screenshot
from test_dashboard_body import BENT, SO101, JointsStream, mujoco_tcp, next_frames

PANEL = '.programs[data-robot="arm1"]'


def pixels(page, view, points):
    """[r, g, b, a] of robot ``view``'s 3-D canvas at each CSS pixel (x, y, ...) of ``points``, in one call."""
    return page.evaluate("""([view, points]) => {
        const c = document.querySelector(`.body3d[data-robot="${view}"] canvas`), k = window.devicePixelRatio || 1;
        const g = c.getContext('2d');
        return points.map(([x, y]) => Array.from(g.getImageData(Math.round(x * k), Math.round(y * k), 1, 1).data));
    }""", [view, [p[:2] for p in points]])


def near(rgba, hex_colour, tol=40):
    want = [int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)]
    return all(abs(a - b) <= tol for a, b in zip(rgba[:3], want))


def coloured_somewhere(page, view, points, hex_colour):
    """Whether any of the drawn ``points`` (a path's vertices) shows the colour (a path may be overdrawn)."""
    return any(near(rgba, hex_colour) for rgba in pixels(page, view, points))


def click(page, selector):
    page.click(f"{PANEL} {selector}")


@pytest.mark.slow  # spawns the dashboard and drives a browser
def test_the_programs_panel_draws_edits_plays_and_records(spawn, serve, buses, browser, tmp_path):
    motions = MotionsService(parse(MotionsOptions, ["--robot", "arm1", "--sim-robot", "arm1-sim", "--countdown", "0",
                                                    "--data-dir", str(tmp_path)]))
    served = serve(motions)
    if True:
        wait_status(served.bus, "motions", "arm1")
        dash = Dash(spawn, buses, extra=("--body", "arm1=so101", "--body", "arm1-sim=so101",
                                         "--connect", served.endpoint))
        bus = buses([served.endpoint, dash.endpoint])
        rest = np.array(mujoco_tcp([0.0] * 6))
        a = np.linspace(0, 2 * np.pi, 61)[:60]
        t = np.arange(60) * 0.02   # 1.2 s
        circle = rest + 0.06 * np.column_stack([np.zeros(60), np.cos(a) - 1, np.sin(a)])
        motions.store.put({"name": "circle", "kind": "effector", "t": t.tolist(), "points": circle.tolist()}, 1.0)
        motions.selected = "circle"
        streams = [JointsStream(bus, r, SO101, [0.0] * 6) for r in ("arm1", "arm1-sim")]
        state, sim_state = bus.publisher("state", "arm1"), bus.publisher("state", "arm1-sim")
        # the twin: its effector 2 cm above where each target put it (a performance beside the plan)
        bus.subscribe("target", lambda key, msg: sim_state.put(
            {"t": time.time(), "ok": True, "effector": (np.array(msg["position"]) + [0, 0, 0.02]).tolist()}),
            "arm1-sim")
        wait_for(lambda: state.matched and sim_state.matched, 10, "the motions service and the dashboard hear state")
        page, errors = new_page(browser)
        try:
            page.goto(dash.url)
            page.wait_for_function("sbd.motions.arm1 && sbd.motions.arm1.loaded && sbd.motions.arm1.loaded.name "
                                   "=== 'circle' && sbd.bodies.arm1.body && sbd.bodies['arm1-sim'].body")
            assert "circle" in page.inner_text(f"{PANEL} ul.list li.selected")
            next_frames(page)
            drawn = page.evaluate("sbd.motions.arm1.drawn")
            assert len(drawn["arm1"]["planned"]) == 60 and len(drawn["arm1-sim"]["planned"]) == 60  # and the twin's
            planned = drawn["arm1"]["planned"]
            assert coloured_somewhere(page, "arm1", planned[10:50], "#6a1b9a")

            # an edit from its button: a new version, drawn 5 cm higher; undo goes back
            click(page, 'button[data-edit="up"]')
            page.wait_for_function("sbd.motions.arm1.loaded.version === 2")
            assert motions.store.get("circle").current == 2
            next_frames(page, 1)
            moved = page.evaluate("sbd.motions.arm1.drawn.arm1.planned")
            assert moved[30][1] < planned[30][1] - 5   # up on the screen
            click(page, 'button[data-op="undo"]')
            page.wait_for_function("sbd.motions.arm1.loaded.version === 1")

            # simulation first: refused on the robot, then played on the twin; what it did is drawn
            click(page, 'button[data-op="play-robot"]')
            page.wait_for_function(f"document.querySelector('{PANEL} .note').textContent.includes('simulation first')")
            sim_targets = Collector()
            bus.subscribe("target", sim_targets, "arm1-sim")
            click(page, 'button[data-op="play-sim"]')
            page.wait_for_function("sbd.motions.arm1.loaded.performed.length === 1", timeout=15_000)
            # its 60 targets went to the twin; `target` is a state stream that drops under load (docs/ZENOH.md §2:
            # a loaded CI machine lost 4 of 60 once), so most of them, not every one, reach this test
            assert len(sim_targets.items) >= 48
            next_frames(page)
            performed = page.evaluate("sbd.motions.arm1.drawn.arm1.performed")
            assert len(performed) >= 30
            assert coloured_somewhere(page, "arm1", performed[5:-5], "#2e7d32")

            # the timeline: a chosen time puts the cursor on the plan there; a keyframe stores the posture now
            page.evaluate(f"""() => {{ const s = document.querySelector('{PANEL} .scrub');
                s.value = '0.6'; s.dispatchEvent(new Event('input')); }}""")
            next_frames(page, 1)
            cursor = page.evaluate("sbd.motions.arm1.drawn.arm1.cursor")
            assert cursor == pytest.approx(planned[30][:2], abs=0.5)
            assert "0.60 s" in page.inner_text(f"{PANEL} .at")
            click(page, 'button[data-op="keyframe"]')
            page.wait_for_function("sbd.motions.arm1.loaded.version === 3")
            prog = motions.store.get("circle").program
            assert prog.points[30] == pytest.approx(rest, abs=1e-6) and prog.edits[-1]["edit"] == "set_keyframe"

            # record: the robot's effector drawn live in red, then the new program in the list
            click(page, 'button[data-op="record"]')
            page.wait_for_function("sbd.programs.arm1 && sbd.programs.arm1.recording")
            base = time.time()
            for k in range(12):
                state.put({"t": base + 0.05 * k, "ok": True,
                           "effector": (rest + [0.0, -0.01 * k, 0.004 * k]).tolist()})
            page.wait_for_function("sbd.recordings.arm1 && sbd.recordings.arm1.n >= 12")
            next_frames(page)
            recording = page.evaluate("sbd.motions.arm1.drawn.arm1.recording")
            assert len(recording) == 12 and coloured_somewhere(page, "arm1", recording[2:-2], "#c62828")
            screenshot(page, "dashboard-programs.png")
            click(page, 'button[data-op="stop"]')
            page.wait_for_function("sbd.motions.arm1.loaded && sbd.motions.arm1.loaded.name.startsWith('rec-')")
            assert len(page.evaluate("sbd.motions.arm1.loaded.program.t")) == 12

            # a keyframe program (seed 002) is drawn as its tool centre point's path, eased between the keys
            motions.store.put({"name": "bow", "kind": "keyframes", "names": SO101, "t": [0.0, 1.0],
                               "points": [[0.0] * 6, BENT]}, 5.0)
            # selected elsewhere (a spoken "next", another page): the page follows program/arm1
            bus.call(bus.keys.srv("motions", "arm1", "select"), {"name": "bow"}, timeout=5)
            page.wait_for_function("sbd.motions.arm1.loaded.name === 'bow'")
            next_frames(page, 1)
            path = page.evaluate("sbd.motions.arm1.paths['arm1:so101'].planned")
            assert len(path) == 9 and path[0] == pytest.approx(rest, abs=1e-6)
            assert path[-1] == pytest.approx(mujoco_tcp(BENT), abs=1e-6)
            assert len(page.evaluate("sbd.motions.arm1.drawn.arm1.skeleton")) == len(SO101)  # the posture at 0.6 s
            screenshot(page, "dashboard-programs-keyframes.png")
            click(page, 'li[data-name="circle"]')   # and a click on the list selects
            page.wait_for_function("sbd.motions.arm1.loaded.name === 'circle'")
            assert motions.selected == "circle"
            assert errors == []
        finally:
            page.close()
            for s in streams:
                s.stop()
