"""Crosswind of Section 4: d = scale * w, w a standard normal truncated to (-1, 1).

The wind is a zero-order hold at its own period (``[wind] period`` of
design.toml, which the RK4 step dt must divide), so that refining dt converges
to one continuous-time problem. Each sample draws three uniform numbers u from numpy's default Generator
(``Generator.random``) and maps them to d with the generated function
``wind_from_uniform`` (derive/control/crosswind.py: inversion of the truncated normal's
CDF, a branch-free rational function of +, -, *, / only), so a seed's wind is
bit-for-bit the same on every evaluation path: the CasADi virtual machine,
generated/wind.c, and the Monte Carlo kernels, which draw it from the same
uniform numbers inside their step loop.

The compiled path draws the uniform numbers themselves in C as well
(derive/emit/batch_kernels.py ``_RNG``: numpy's SeedSequence, PCG64 and
``Generator.random`` translated bit for bit): ``seed_words`` (of an integer
seed) or ``seed_pool`` (of a SeedSequence), in seeds.py, are what it takes from Python.
"""

from __future__ import annotations

import numpy as np

from ..contract.assumptions import wind_hold
from .seeds import uniforms


def hold(gen, dt) -> int:
    """RK4 steps per wind sample at step ``dt``: the wind period of design.toml over dt.

    Parameters
    ----------
    gen : pvtol.Generated
    dt : float
        RK4 step (s); must divide ``[wind] period``.
    """
    return wind_hold(float(dt), gen.design["wind"]["period"])


def samples(steps: int, hold: int) -> int:
    """Number of wind samples that cover ``steps`` steps, ``hold`` steps each."""
    return -(-steps // hold)


def held(d: np.ndarray, steps: int, hold: int) -> np.ndarray:
    """The wind of each of ``steps`` steps from its samples ``d`` (each held over ``hold`` steps)."""
    return np.ascontiguousarray(np.repeat(d, hold, axis=0)[:steps]) if hold > 1 else d[:steps]


def wind_sequence(seed, steps: int, scale, hold: int = 1, generated=None, backend=None) -> np.ndarray:
    """Wind d (steps x 3), one sample a wind period held over ``hold`` steps; zeros for ``seed=None``.

    Sample j is drawn from the uniform numbers of row j of ``uniforms(seed, ...)``,
    so a seed's wind is the same continuous-time signal whatever the RK4 step.

    Parameters
    ----------
    seed : int, numpy.random.SeedSequence or None
        Seed of numpy's default Generator; None means no wind.
    steps : int
        Number of RK4 steps.
    scale : sequence of 3 floats
        (d_x, d_y, d_alpha) per unit w.
    hold : int
        RK4 steps per wind sample (``hold(gen, dt)``).
    generated : pvtol.Generated, optional
        Another generated/ directory (default: the package's).
    backend : pvtol.engines.backend.Backend, optional
        Evaluation path of the map (default: compiled C if a compiler works);
        every path gives the same bits.
    """
    scale = np.asarray(scale, dtype=float).reshape(3)
    if seed is None:
        return np.zeros((steps, 3))
    if backend is None:
        from ..core.generated import default_generated
        from .select import default_backend

        backend = default_backend(generated or default_generated())
    n = samples(steps, hold)
    seeded = getattr(backend, "seeded_wind", None)  # the uniform numbers drawn in C too (the same bits)
    if seeded is not None and isinstance(seed, (int, np.integer, np.random.SeedSequence)):
        d = seeded(seed, n, scale)
    else:
        d = backend.wind(uniforms(seed, n), scale)
    return held(d, steps, hold)
