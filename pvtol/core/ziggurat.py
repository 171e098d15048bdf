"""Standard normal numbers by the ziggurat method: the measurement noise of the sampled loop, for the runtime.

The algorithm and its tables are derived in derive/control/sensor_noise.py
(Marsaglia and Tsang 2000, 256 boxes); the tables are generated/ziggurat.py.
The numbers come from a PCG64 stream read as 32-bit words (of each 64-bit
output its low half, then its high half). This is the reference of the C the
Monte Carlo kernels draw the noise with (generated/pvtol_ziggurat.h): the fast
path of every word in numpy (one multiplication and an integer comparison),
the rare slow path (about 1.5 % of the words: the tail beyond R and the wedges)
word by word with Python's ``math.exp`` and ``math.log``, which are libm's, as
in the C. The arithmetic is IEEE, in the same order, so both give the same bits.
"""

from __future__ import annotations

import math

import numpy as np

from . import validation

#: 64-bit outputs drawn at a time
_CHUNK = 1024


class _Words:
    """A PCG64 stream as 32-bit words in order, drawn as needed; the fast path of each word computed once."""

    def __init__(self, bit_generator: np.random.PCG64, tables):
        self._bg, self.boxes, self.j_bits = bit_generator, int(tables.BOXES), int(tables.J_BITS)
        self._width, self._k = np.asarray(tables.W, dtype=float), np.asarray(tables.K, dtype=np.uint32)
        self.w = np.empty(0, dtype=np.uint32)
        self.x = np.empty(0)  # x = j W_i of each word
        self.sure = np.empty(0, dtype=bool)  # |j| < K_i: z = x
        self._unsure = np.empty(0, dtype=np.intp)  # the words that are not

    def ensure(self, n: int) -> None:
        """At least n words drawn."""
        if n <= self.w.size:
            return
        outputs = max(_CHUNK, (n - self.w.size + 1) // 2)
        raw = self._bg.random_raw(outputs)
        words = np.empty(2 * outputs, dtype=np.uint32)
        words[0::2] = raw & np.uint64(0xFFFFFFFF)
        words[1::2] = raw >> np.uint64(32)
        box = words & np.uint32(self.boxes - 1)
        j = words.view(np.int32) >> (31 - self.j_bits)
        sure = np.abs(j).astype(np.uint32) < self._k[box]
        self._unsure = np.concatenate([self._unsure, self.w.size + np.flatnonzero(~sure)])
        self.w = np.concatenate([self.w, words])
        self.x = np.concatenate([self.x, j.astype(np.float64) * self._width[box]])
        self.sure = np.concatenate([self.sure, sure])

    def next_unsure(self, pos: int) -> int:
        """The first word at or after ``pos`` outside its box's sure part (``w.size`` if none is drawn)."""
        k = int(np.searchsorted(self._unsure, pos))
        return int(self._unsure[k]) if k < self._unsure.size else self.w.size

    def word(self, i: int) -> int:
        self.ensure(i + 1)
        return int(self.w[i])

    def uniform(self, i: int) -> float:
        """U = (u + 1/2) 2^-32 of word i: in (0, 1), exactly."""
        return (float(self.word(i)) + 0.5) * 2.0**-32


def _slow(words: _Words, pos: int, tables) -> tuple[float, int]:
    """The normal of the word at ``pos``, outside its box's sure part; (z, the next unread word)."""
    u = words.word(pos)
    x = float(words.x[pos])
    pos += 1
    r, f = tables.R, tables.F
    while True:
        i = u & (tables.BOXES - 1)
        j = ((u ^ 0x80000000) - 0x80000000) >> (31 - tables.J_BITS)  # the word as int32, shifted arithmetically
        if i == 0:  # beyond R: Marsaglia's tail
            while True:
                a = -math.log(words.uniform(pos)) / r
                b = -math.log(words.uniform(pos + 1))
                pos += 2
                if not b + b < a * a:
                    return (-(r + a) if j < 0 else r + a), pos
        y = f[i] + words.uniform(pos) * (f[i + 1] - f[i])
        pos += 1
        if y < math.exp(-0.5 * x * x):  # the wedge
            return x, pos
        u = words.word(pos)
        x = float(words.x[pos])
        if words.sure[pos]:
            return x, pos + 1
        pos += 1


def standard_normals(bit_generator: np.random.PCG64, count: int, tables) -> np.ndarray:
    """The first ``count`` normals of the ziggurat on ``bit_generator``'s stream, in order.

    Parameters
    ----------
    bit_generator : numpy.random.PCG64
        The stream (consumed).
    count : int
        How many (>= 0).
    tables : module
        generated/ziggurat.py (``Generated.ziggurat()``).
    """
    count = validation.integer("count", count, 0)
    words = _Words(bit_generator, tables)
    out = np.empty(int(count))
    filled = pos = 0
    while filled < count:
        words.ensure(pos + (count - filled))
        take = min(words.next_unsure(pos) - pos, count - filled)  # the sure words up to the next one that is not
        out[filled : filled + take] = words.x[pos : pos + take]
        filled, pos = filled + take, pos + take
        if filled < count:
            out[filled], pos = _slow(words, pos, tables)
            filled += 1
    return out
