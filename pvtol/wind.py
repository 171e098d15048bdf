"""Crosswind of Section 4: d = scale * w, w a standard normal truncated to (-1, 1)."""

from __future__ import annotations

import numpy as np


def truncated_normal(rng: np.random.Generator, shape) -> np.ndarray:
    """Standard normal samples truncated to the open interval (-1, 1) by rejection.

    Draws from the Generator's normal stream and keeps, in order, the values
    inside (-1, 1): each sample is the first accepted draw after the previous
    one, which is rejection sampling done in blocks.
    """
    n = int(np.prod(shape))
    accept = 0.6826894921370859  # P(|w| < 1) for w ~ N(0, 1)
    kept = []
    have = 0
    while have < n:
        block = rng.standard_normal(int((n - have) / accept * 1.05) + 64)
        block = block[np.abs(block) < 1.0]
        kept.append(block)
        have += block.size
    return np.concatenate(kept)[:n].reshape(shape)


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
