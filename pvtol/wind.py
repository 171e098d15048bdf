"""Crosswind of Section 4: d = scale * w, w a standard normal truncated to (-1, 1)."""

from __future__ import annotations

import numpy as np


def truncated_normal(rng: np.random.Generator, shape) -> np.ndarray:
    """Standard normal samples truncated to the open interval (-1, 1) by rejection."""
    out = rng.standard_normal(shape)
    bad = np.abs(out) >= 1.0
    while bad.any():
        out[bad] = rng.standard_normal(int(bad.sum()))
        bad = np.abs(out) >= 1.0
    return out


def wind_sequence(seed, steps: int, scale) -> np.ndarray:
    """Wind d (steps x 3), drawn once a step and held over it; zeros for ``seed=None``.

    Parameters
    ----------
    seed : int, numpy.random.SeedSequence or None
        Seed of numpy's default Generator; None means no wind.
    steps : int
        Number of RK4 steps.
    scale : sequence of 3 floats
        (d_x, d_y, d_alpha) per unit w.
    """
    if seed is None:
        return np.zeros((steps, 3))
    rng = np.random.default_rng(seed)
    return truncated_normal(rng, (steps, 3)) * np.asarray(scale, dtype=float)
