"""Crosswind of Section 4: d = scale * w, w a standard normal truncated to (-1, 1).

Each step draws three uniform numbers u from numpy's default Generator
(``Generator.random``) and maps them to d with the generated function
``wind_from_uniform`` (derive/wind.py: inversion of the truncated normal's
CDF, a branch-free rational function of +, -, *, / only), so a seed's wind is
bit-for-bit the same on every evaluation path: the CasADi virtual machine,
generated/wind.c, and the Monte Carlo kernels, which draw it from the same
uniform numbers inside their step loop.
"""

from __future__ import annotations

import numpy as np


def uniforms(seed, steps: int, out=None) -> np.ndarray:
    """The uniform numbers (steps x 3, in [0, 1)) behind the wind of ``seed`` (written into ``out``)."""
    rng = np.random.default_rng(seed)
    return rng.random((steps, 3)) if out is None else rng.random(out=out)


def wind_sequence(seed, steps: int, scale, generated=None, backend=None) -> np.ndarray:
    """Wind d (steps x 3), drawn once a step and held over it; zeros for ``seed=None``.

    Parameters
    ----------
    seed : int, numpy.random.SeedSequence or None
        Seed of numpy's default Generator; None means no wind.
    steps : int
        Number of RK4 steps.
    scale : sequence of 3 floats
        (d_x, d_y, d_alpha) per unit w.
    generated : pvtol.Generated, optional
        Another generated/ directory (default: the package's).
    backend : pvtol.backend.Backend, optional
        Evaluation path of the map (default: compiled C if a compiler works);
        every path gives the same bits.
    """
    scale = np.asarray(scale, dtype=float).reshape(3)
    if seed is None:
        return np.zeros((steps, 3))
    if backend is None:
        from . import default_generated
        from .backend import default_backend

        backend = default_backend(generated or default_generated())
    return backend.wind(uniforms(seed, steps), scale)
