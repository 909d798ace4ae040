"""Measurement noise of the synthetic recordings: Gaussian, sigma_i = sqrt((rel y_i)^2 + (floor max|y|)^2)."""

from __future__ import annotations

import numpy as np


def add_noise(observations, relative: float, rng, floor: float = 0.005):
    """Noisy copies (y + e, sigma) of noise-free observations; the stated sigma is the true one."""
    out = []
    for o in observations:
        s = np.sqrt((relative * np.abs(o.y)) ** 2 + (floor * np.abs(o.y).max()) ** 2)
        out.append(o.with_values(o.y + rng.normal(0.0, 1.0, o.size) * s, s))
    return out
