"""numpy's random streams as the generator in C reads them: a seed's uniform numbers, its words, its pool.

generated/wind.c and the Monte Carlo kernels translate numpy's SeedSequence, PCG64 and ``Generator.random``
bit for bit (derive/emit/batch_kernels.py); these are what they take from Python, and the numbers numpy
draws itself where no compiler is at hand.
"""

from __future__ import annotations

import numpy as np

from ..contract.errors import InputError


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
        raise InputError(f"seed = {seed!r} must be an integer >= 0")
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
