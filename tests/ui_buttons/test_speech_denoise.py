"""The recogniser's noise suppression (services/ui_buttons/speech.py :func:`denoise`, docs/COMMANDS.md §3), pure
numpy on a synthetic voiced sound: no Festival, no decoder."""
from __future__ import annotations

import numpy as np

from services.ui_buttons.speech import RATE, denoise


def _vowel(seconds: float) -> np.ndarray:
    """A harmonic sound at 140 Hz under a syllable-like envelope, between 0.3 s of silence each side."""
    t = np.arange(int(seconds * RATE)) / RATE
    voiced = sum(np.sin(2 * np.pi * 140 * k * t) / k for k in range(1, 20)) * np.sin(np.pi * t / seconds) ** 2
    pad = np.zeros(int(0.3 * RATE))
    return np.concatenate([pad, 6000 * voiced, pad])


def test_white_noise_is_suppressed_and_the_speech_kept() -> None:
    clean = _vowel(0.8)
    rng = np.random.default_rng(0)
    noise = rng.normal(0, np.sqrt(np.mean(clean ** 2) / 10 ** (10 / 10)), len(clean))  # 10 dB SNR
    noisy = np.round(clean + noise).astype(np.int16)
    out = denoise(noisy).astype(np.float64)
    assert out.shape == noisy.shape
    err_in = np.mean((noisy - clean) ** 2)
    err_out = np.mean((out - clean) ** 2)
    assert 10 * np.log10(err_in / err_out) > 4  # the error against the clean sound falls by over 4 dB
    quiet = slice(0, int(0.25 * RATE))
    assert np.mean(out[quiet] ** 2) < np.mean(noisy[quiet].astype(np.float64) ** 2) / 10 ** (12 / 10)  # -12 dB
    assert denoise(np.zeros(0, dtype=np.int16)).shape == (0,)
