"""How noisy a sampled path is, from the path alone, and a smoothing spline held to that noise (pure).

White noise of σ on a sampled path gives second differences of variance 6σ²; their median keeps the path's own
curvature out of the estimate (``noise_rms``). A smoothing spline whose strength generalised cross-validation
chose now and then smooths one axis far too hard (an ``s`` written sideways lost its sideways strokes:
docs/IMITATION.md §4); its residual then is several times the noise. ``smoothing_spline`` keeps cross-validation's
choice when the residual is about the noise and otherwise takes the discrepancy principle's: the strongest
smoothing that leaves residuals no larger than the noise.
"""
from __future__ import annotations

import numpy as np

CHI2_MEDIAN = 0.4549   # the median of χ² with one degree of freedom
FACTOR = 2.0           # residual over noise that counts as oversmoothed (1.17 at most when it is not, measured)
FLOOR = 1e-4           # the least noise assumed (m or rad): an axis held still is not judged by nothing


def noise_rms(points: np.ndarray) -> np.ndarray:
    """Per axis, the white noise's σ estimated from the second differences of ``points`` (n, d)."""
    d2 = np.diff(np.asarray(points, dtype=float), 2, axis=0)
    if len(d2) == 0:
        return np.zeros(np.asarray(points).shape[1])
    return np.sqrt(np.median(d2 ** 2, axis=0) / (6.0 * CHI2_MEDIAN))


def residual_rms(raw: np.ndarray, smooth: np.ndarray) -> np.ndarray:
    """Per axis, the RMS of what a smoothing took away."""
    return np.sqrt(np.mean((np.asarray(smooth, dtype=float) - np.asarray(raw, dtype=float)) ** 2, axis=0))


def oversmoothed(raw: np.ndarray, smooth: np.ndarray, factor: float = FACTOR, floor: float = FLOOR) -> bool:
    """Whether ``smooth`` left residuals over ``factor`` times the noise of ``raw`` on some axis."""
    return bool(np.any(residual_rms(raw, smooth) > factor * np.maximum(noise_rms(raw), floor)))


def smoothing_spline(t: np.ndarray, points: np.ndarray, factor: float = FACTOR, floor: float = FLOOR,
                     steps: int = 20) -> np.ndarray:
    """``points`` (n, d) smoothed per axis by a cubic smoothing spline over ``t``: cross-validation's strength
    where its residual is within ``factor`` times the axis's noise, else the strongest whose residual is at most
    the noise (bisection over log λ in ``steps`` fits; the residual grows with λ)."""
    from scipy.interpolate import make_smoothing_spline

    t, points = np.asarray(t, dtype=float), np.asarray(points, dtype=float)
    noise = np.maximum(noise_rms(points), floor)
    span = float(t[-1] - t[0]) or 1.0
    out = np.empty_like(points)
    for j in range(points.shape[1]):
        y = points[:, j]
        rms = lambda f: float(np.sqrt(np.mean((f - y) ** 2)))  # noqa: E731  this axis's residual
        fit = make_smoothing_spline(t, y, lam=None)(t)
        if rms(fit) > factor * noise[j]:
            lo, hi = -12.0, 3.0  # log10 of λ / span³ (λ scales with the cube of time)
            fit_at = lambda e: make_smoothing_spline(t, y, lam=10.0 ** e * span ** 3)(t)  # noqa: E731
            for _ in range(steps):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if rms(fit_at(mid)) <= noise[j] else (lo, mid)
            fit = fit_at(lo)
        out[:, j] = fit
    return out
