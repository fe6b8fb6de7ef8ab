"""A guard on the smoothing of a demonstration (docs/IMITATION.md §4), pure.

The motions service's ``smooth`` edit chooses its spline's strength by generalised cross-validation, which now
and then chooses far too strong a one on one axis (an ``s`` written sideways lost its sideways strokes: 6.6 mm RMS
off the true path). The residual tells: a spline that only removes noise leaves residuals about as large as the
noise, which the second differences of the raw path measure (white noise of σ has second differences of variance
6σ²; their median keeps the path's own curvature out). Over ``factor`` times that on any axis, the smoothing took
the movement with the noise, and the learning resamples the program (the ``resample`` edit, 50 Hz) before
smoothing again, where cross-validation behaves (measured in docs/IMITATION.md §4).
"""
from __future__ import annotations

import numpy as np

CHI2_MEDIAN = 0.4549   # the median of χ² with one degree of freedom
FACTOR = 2.0           # residual over noise that counts as oversmoothed (ours: 1.17 at most when it is not)


def noise_rms(points: np.ndarray) -> np.ndarray:
    """Per axis, the white noise's σ estimated from the second differences of ``points`` (n, d)."""
    d2 = np.diff(np.asarray(points, dtype=float), 2, axis=0)
    if len(d2) == 0:
        return np.zeros(np.asarray(points).shape[1])
    return np.sqrt(np.median(d2 ** 2, axis=0) / (6.0 * CHI2_MEDIAN))


def oversmoothed(raw: np.ndarray, smooth: np.ndarray, factor: float = FACTOR, floor_m: float = 1e-4) -> bool:
    """Whether ``smooth`` left residuals over ``factor`` times the noise of ``raw`` on some axis (one that moves;
    ``floor_m``: the least noise assumed, so that an axis held still is not judged by nothing)."""
    raw, smooth = np.asarray(raw, dtype=float), np.asarray(smooth, dtype=float)
    residual = np.sqrt(np.mean((smooth - raw) ** 2, axis=0))
    return bool(np.any(residual > factor * np.maximum(noise_rms(raw), floor_m)))
