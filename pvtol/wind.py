"""Crosswind of Section 4: d = scale * w, w a standard normal truncated to (-1, 1).

The wind is a zero-order hold at its own period (``[wind] period`` of
design.toml, which the RK4 step dt must divide), so that refining dt converges
to one continuous-time problem. Each sample draws three uniform numbers u from numpy's default Generator
(``Generator.random``) and maps them to d with the generated function
``wind_from_uniform`` (derive/wind.py: inversion of the truncated normal's
CDF, a branch-free rational function of +, -, *, / only), so a seed's wind is
bit-for-bit the same on every evaluation path: the CasADi virtual machine,
generated/wind.c, and the Monte Carlo kernels, which draw it from the same
uniform numbers inside their step loop.

The compiled path draws the uniform numbers themselves in C as well
(derive/emit_batch.py ``_RNG``: numpy's SeedSequence, PCG64 and
``Generator.random`` translated bit for bit): ``seed_words`` (of an integer
seed) or ``seed_pool`` (of a SeedSequence) are what it takes from Python.
"""

from __future__ import annotations

import numpy as np

from .derive.assumptions import wind_hold


def uniforms(seed, steps: int, out=None) -> np.ndarray:
    """The uniform numbers (steps x 3, in [0, 1)) behind the wind of ``seed`` (written into ``out``)."""
    rng = np.random.default_rng(seed)
    return rng.random((steps, 3)) if out is None else rng.random(out=out)


def seed_words(seed) -> np.ndarray:
    """``seed`` (an integer >= 0) as uint32 words, least significant first: numpy's entropy words of it.

    As numpy's SeedSequence reads an integer (``_int_to_uint32_array`` of
    numpy/random/bit_generator.pyx): 0 is one word 0, any larger integer as
    many words as it needs.

    Parameters
    ----------
    seed : int
        An integer >= 0, of any size.

    Returns
    -------
    ndarray of uint32
    """
    seed = int(seed)
    if seed < 0:
        raise ValueError(f"seed = {seed!r} must be an integer >= 0")
    if seed < 2**32:  # one word (0 too), without the bytes' round trip
        return np.array([seed], dtype=np.uint32)
    n = -(-seed.bit_length() // 32)
    return np.frombuffer(seed.to_bytes(4 * n, "little"), dtype="<u4").astype(np.uint32)


def seed_pool(seed) -> np.ndarray:
    """The entropy pool (uint32) of the SeedSequence behind ``numpy.random.default_rng(seed)``.

    Parameters
    ----------
    seed : int or numpy.random.SeedSequence
        An integer >= 0 (the pool of ``SeedSequence(seed)``) or a SeedSequence.

    Returns
    -------
    ndarray of uint32
        ``SeedSequence.pool``: with it, generated/wind.c draws the same numbers as numpy.
    """
    seq = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(int(seed))
    return np.ascontiguousarray(seq.pool, dtype=np.uint32)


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
    n = samples(steps, hold)
    seeded = getattr(backend, "seeded_wind", None)  # the uniform numbers drawn in C too (the same bits)
    if seeded is not None and isinstance(seed, (int, np.integer, np.random.SeedSequence)):
        d = seeded(seed, n, scale)
    else:
        d = backend.wind(uniforms(seed, n), scale)
    return held(d, steps, hold)
