"""``sbd demo --touch [--headless] [--out DIR] [--user NAME] [--seed N]``: a scripted user develops a short crouch
on the simulated humanoid by touch, with teaching corrections (docs/TOUCH.md §8).

The user is the bench's ``primitive`` kind (one touch names a limb's motion: the sole folds the leg, the forearm
swings the arm, the head nods), seeing the robot as the bench's users do (``Eye``), and starts with no examples.
Each pass the motion is played on the simulated OP3 (MuJoCo, the trunk on its stand) and its evolution
recorded; at each keyframe the user presses a face of the robot — a real press of the simulated robot's touch
sensor (``poke``), read back as edges and closed into a pattern as the touch service does (``PatternBuilder``) —
and the interpreter's reading is applied, or, when it is not what was meant, the user teaches the meaning: a new
example in the user's store (``ExampleStore``, ``DIR/examples/<user>.touch``, started afresh). ``DIR``
(out/touch) gets report.json; the text report goes to stdout.
"""
from __future__ import annotations

import argparse
import json
import pathlib
from typing import Sequence

import numpy as np

from bodies import load_body
from bodies.articulated import ArticulatedBody
from services.devices.sim.mujoco_sim import BodySim
from services.motions.touch.examples import ExampleStore
from services.motions.touch.patterns import PatternBuilder

from .touch import Eye, _fold, _posture, develop

# the soles stand on the floor, and the trunk's sides and the upper arms touch one another at rest: never part
# of a pattern (docs/TOUCH.md §6)
IGNORE = ("*ank_roll/bottom", "body_link/*", "*_sho_pitch/*")
CLOSE_AFTER_S = 0.5
STEP_S = 0.01


def crouch(names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The hidden target: stand, half down, crouched with the arms forward and the head down, stand up again (the
    second knee bend reuses what the first taught, in another posture)."""
    rest = _posture(names, {"sho_roll": 0.3})
    half = _posture(names, {**_fold(0.35), "sho_pitch": 0.3, "sho_roll": 0.3})
    low = _posture(names, {**_fold(0.7), "sho_pitch": 0.6, "sho_roll": 0.3, "el": 0.3}, head=(0.0, 0.3))
    return np.array([0.0, 0.8, 1.6, 2.4]), np.array([rest, half, low, rest])


class Pokes:
    """Presses on the simulated robot's faces, measured as the touch service measures them: the sensor's edges
    (read every ``STEP_S`` of simulated time) into a ``PatternBuilder``, the pattern once it closes."""

    def __init__(self, body: ArticulatedBody) -> None:
        self.sim = BodySim(body, fixed_base=True, touch=True)
        self.builder = PatternBuilder(close_after_s=CLOSE_AFTER_S, ignore=IGNORE)
        self._held = {s for s, on in self.sim.touches().items() if on}

    def _step(self) -> None:
        self.sim.step(STEP_S)
        now = self.sim.touches()
        for sensor, on in now.items():
            if on != (sensor in self._held):
                self.builder.edge(sensor, on, self.sim.time)
                (self._held.add if on else self._held.discard)(sensor)

    def press(self, touch: dict[str, float]) -> dict[str, float]:
        """Press each sensor of ``touch`` for its seconds (together), then wait for the pattern to close."""
        for sensor, seconds in touch.items():
            self.sim.poke(sensor, seconds)
        deadline = self.sim.time + max(touch.values()) + CLOSE_AFTER_S + 1.0
        while self.sim.time < deadline:
            self._step()
            pattern = self.builder.poll(self.sim.time)
            if pattern is not None:
                return {s: round(v, 3) for s, v in pattern.durations.items()}
        raise RuntimeError(f"the press {touch} did not close into a pattern")


def run(out: pathlib.Path, user: str = "demo", seed: int = 2) -> dict:
    body = load_body("op3")
    names = tuple(body.names)
    t, target = crouch(names)
    store = ExampleStore(out / "examples", user, names)
    store.path.unlink(missing_ok=True)   # the demo's user starts with no examples: the run can be repeated
    pokes = Pokes(body)
    log: list[dict] = []
    taught = lambda e: store.append(e, pokes.sim.time, program="crouch", source="demo")   # noqa: E731
    s = develop("primitive", (t, target), names, lambda: BodySim(body, fixed_base=True, touch=False),
                np.random.default_rng(seed), eye=Eye(body), sense=pokes.press, log=log, taught=taught)
    stored, _ = store.load()
    err = np.abs(s.keys - target)
    return {"motion": "crouch", "user": user, "names": list(names), "t": t.tolist(),
            "target": np.round(target, 4).tolist(), "result": np.round(s.keys, 4).tolist(),
            "max_error_rad": float(err.max()), "reached": s.reached, "passes": s.passes,
            "interactions": s.interactions, "touches": s.touches, "kept": s.kept, "teachings": s.teachings,
            "sliders": s.sliders, "examples_stored": len(stored), "store": str(store.path), "log": log}


def format_report(r: dict) -> str:
    lines = [f"touch demo: user {r['user']!r} develops a {r['motion']} on sim-humanoid (OP3), keyframes at "
             f"{r['t']} s, from standing, with no examples"]
    for e in r["log"]:
        head = f"pass {e['pass']} t={e['t']:.1f}s "
        fmt = lambda m: ", ".join(f"{j} {v:+.2f}" for j, v in m.items()) or "nothing"   # noqa: E731
        if e["action"] == "touch":
            touch = ", ".join(f"{s} {v:.2f}s" for s, v in e["touch"].items())
            verdict = "kept" if e["kept"] else ("unknown: teach" if not e["known"] else "misread: teach")
            lines.append(f"{head}touch {touch}: meant {fmt(e['meant'])}; read {fmt(e['interpreted'])} "
                         f"(from {e['examples_used']} example{'' if e['examples_used'] == 1 else 's'}) -> {verdict}")
        elif e["action"] == "teach":
            lines.append(f"{head}  teach: shown {fmt(e['shown'])} (a new example)")
        else:
            lines.append(f"{head}slider {e['joint']} -> {e['to']:+.2f}")
    lines.append(f"result: {'within' if r['reached'] else 'NOT within'} 0.05 rad of the target at every keyframe "
                 f"(max error {r['max_error_rad']:.3f} rad) after {r['passes']} passes, {r['interactions']} "
                 f"interactions: {r['touches']} touches ({r['kept']} kept), {r['teachings']} teachings, "
                 f"{r['sliders']} sliders; {r['examples_stored']} examples stored in {r['store']}")
    return "\n".join(lines)


def main(argv: Sequence[str] = ()) -> int:
    p = argparse.ArgumentParser(prog="sbd demo --touch", description=__doc__.split("\n\n")[0])
    p.add_argument("--headless", action="store_true", help="no window (the demo never opens one: accepted)")
    p.add_argument("--out", default="out/touch", help="where report.json and the user's store go (out/touch)")
    p.add_argument("--user", default="demo", help="the user whose store the examples go to (demo)")
    p.add_argument("--seed", type=int, default=2, help="the user's noise (default 2)")
    a = p.parse_args([x for x in argv if x != "--touch"])
    out = pathlib.Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    r = run(out, a.user, a.seed)
    text = format_report(r)
    (out / "report.txt").write_text(text + "\n")
    (out / "report.json").write_text(json.dumps(r, indent=1) + "\n")
    print(text)
    print(f"report: {out / 'report.json'}")
    return 0 if r["reached"] else 1
