"""Teaching by moving the limp robot: when has the user finished showing a change — pure, time injected
(docs/TOUCH.md §6).

The robot goes limp at a posture (the reference); the user moves some joints by hand and lets go. A move is
the joints leaving the reference by more than ``move_tol``; it is finished when, after it began, no joint has
changed by more than ``still_tol`` over ``settle_s``. The joints shown are those that ended more than
``joint_tol`` from the reference (a limp joint the user did not touch stays, within noise, where it was).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

MOVE_TOL = 0.03     # rad: a joint this far from the reference has been moved (ours)
STILL_TOL = 0.005   # rad: joints that changed less than this over settle_s are still (ours)
SETTLE_S = 0.4      # s the joints must stay still for the move to be over (ours)
JOINT_TOL = 0.01    # rad: a joint that ended this far from the reference was part of the move (ours)


@dataclass
class MoveWatcher:
    """Feed it ``update(t, joints)``; it returns the final joints once a move has begun and settled."""

    reference: np.ndarray
    move_tol: float = MOVE_TOL
    still_tol: float = STILL_TOL
    settle_s: float = SETTLE_S
    joint_tol: float = JOINT_TOL
    moved: bool = False
    _window: deque = field(default_factory=deque)

    def __post_init__(self) -> None:
        self.reference = np.asarray(self.reference, float)
        for name in ("move_tol", "still_tol", "settle_s", "joint_tol"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name}: expected a number > 0, got {v!r}")

    def update(self, t: float, joints: np.ndarray) -> np.ndarray | None:
        """The joints where the move ended, or None while none has begun or it is still going on."""
        q = np.asarray(joints, float)
        if q.shape != self.reference.shape:
            raise ValueError(f"joints: expected {self.reference.shape[0]} positions, got {q.shape[0]}")
        if not self.moved:
            if np.max(np.abs(q - self.reference)) <= self.move_tol:
                return None
            self.moved = True
        w = self._window
        w.append((float(t), q))
        while len(w) > 1 and w[1][0] <= t - self.settle_s:   # keep one sample at least settle_s old
            w.popleft()
        if t - w[0][0] < self.settle_s:
            return None
        block = np.array([p for _, p in w])
        if np.max(block.max(axis=0) - block.min(axis=0)) > self.still_tol:
            return None
        return q

    def shown(self, final: np.ndarray) -> np.ndarray:
        """Which joints the move changed (a boolean mask)."""
        return np.abs(np.asarray(final, float) - self.reference) > self.joint_tol
