"""The context at the chosen instant, from the recorded actual evolution of the motion — pure (docs/TOUCH.md §2).

Seed 002 plays the motion on the robot and records what it actually did; the user then picks an instant and the
touch is interpreted in the context of that instant: the joints, the trunk's orientation and the centre of
gravity's velocity. ``Recorder`` keeps the last samples of ``joints/<robot>`` and ``state/<robot>`` and the
targets each play sent (``target/<robot>`` with ``dataset`` = the program); ``Recorder.evolution`` cuts out the
span of one play and puts it on the program's clock (the first target is program time 0, the last is its
duration), and ``Evolution.at`` interpolates the context at any program time.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .interpreter import Context, TouchError

KEEP_S = 120.0   # wall seconds of samples kept per robot (a play longer than this keeps its last part); ours


@dataclass(frozen=True)
class Evolution:
    """What one play did, on the program's clock: joints (rad, in ``names`` order) and the trunk's state."""

    program: str
    version: int
    names: tuple[str, ...]
    t: np.ndarray              # (n,) program s of the joint samples
    joints: np.ndarray         # (n, J)
    state_t: np.ndarray        # (m,) program s of the state samples (may be empty: a body without a trunk)
    orientation: np.ndarray    # (m, 3)
    cog_velocity: np.ndarray   # (m, 3)

    def at(self, t: float) -> Context:
        """The context at program time ``t`` (linear interpolation, clamped to the recorded span)."""
        joints = np.array([np.interp(t, self.t, self.joints[:, j]) for j in range(self.joints.shape[1])])
        if self.state_t.size:
            o = np.array([np.interp(t, self.state_t, self.orientation[:, k]) for k in range(3)])
            v = np.array([np.interp(t, self.state_t, self.cog_velocity[:, k]) for k in range(3)])
        else:
            o, v = np.zeros(3), np.zeros(3)
        return Context(joints, o, v)


class Recorder:
    """Samples of the robots a program plays on, and the targets of each play."""

    def __init__(self, keep_s: float = KEEP_S) -> None:
        self.keep_s = keep_s
        self._joints: dict[str, deque] = {}    # robot -> (t, names, positions)
        self._state: dict[str, deque] = {}     # robot -> (t, orientation, cog_velocity)
        self._targets: dict[str, deque] = {}   # robot -> (t, dataset)

    def _put(self, table: dict[str, deque], robot: str, item: tuple) -> None:
        q = table.setdefault(robot, deque())
        q.append(item)
        while q and q[0][0] < item[0] - self.keep_s:
            q.popleft()

    def joints(self, robot: str, t: float, names: Sequence[str], position: Sequence[float]) -> None:
        self._put(self._joints, robot, (float(t), tuple(names), np.asarray(position, float)))

    def state(self, robot: str, t: float, orientation: Sequence[float] | None,
              cog_velocity: Sequence[float] | None) -> None:
        if orientation is not None and cog_velocity is not None:
            self._put(self._state, robot, (float(t), np.asarray(orientation, float), np.asarray(cog_velocity, float)))

    def target(self, robot: str, t: float, dataset: str | None) -> None:
        self._put(self._targets, robot, (float(t), dataset))

    def last_play(self, program: str) -> tuple[str, float, float] | None:
        """``(robot, first, last)`` wall times of the newest run of targets of ``program`` (one play)."""
        best = None
        for robot, q in self._targets.items():
            run_end = run_start = None
            for t, name in reversed(q):
                if name != program:
                    if run_end is not None:
                        break
                    continue
                if run_end is None:
                    run_end = t
                elif run_start is not None and run_start - t > 1.0:   # a gap: an earlier play
                    break
                run_start = t
            if run_end is not None and (best is None or run_end > best[2]):
                best = (robot, run_start, run_end)
        return best

    def evolution(self, program: str, version: int, duration: float, names: Sequence[str]) -> Evolution:
        """The newest play of ``program`` mapped onto program time ``[0, duration]``; joints in ``names`` order.
        TouchError when there is none or it recorded no joints."""
        play = self.last_play(program)
        if play is None:
            raise TouchError(f"evolution: no play of {program!r} was seen")
        robot, first, last = play
        span = last - first
        scale = duration / span if span > 0 else 0.0
        rows, ts = [], []
        for t, got, pos in self._joints.get(robot, ()):
            if first <= t <= last:
                index = {n: k for k, n in enumerate(got)}
                if all(n in index for n in names):
                    ts.append((t - first) * scale)
                    rows.append([pos[index[n]] for n in names])
        if not rows:
            raise TouchError(f"evolution: the play of {program!r} on {robot!r} recorded no joints {list(names)}")
        st = [(t, o, v) for t, o, v in self._state.get(robot, ()) if first <= t <= last]
        return Evolution(program, version, tuple(names), np.array(ts), np.array(rows),
                         np.array([(t - first) * scale for t, _, _ in st]),
                         np.array([o for _, o, _ in st]).reshape(-1, 3),
                         np.array([v for _, _, v in st]).reshape(-1, 3))
