"""Measurement noise of the sampled loop: standard normal numbers by the ziggurat method, its tables derived here.

Each sample of the sampled-data loop adds white Gaussian noise to the measured
channels (x_v, y_v, alpha, theta): n_i = std_i z_i, z_i standard normal, four
numbers a sample (every channel, whether its std is 0 or not), in order, from
the run's own PCG64 stream (``pvtol.core.implementation.noise_stream``). The
stream is read as 32-bit words: of each 64-bit output its low half, then its
high half.

z is drawn by the ziggurat method of Marsaglia and Tsang (J. Stat. Softw. 5(8),
2000) with 256 boxes under f(x) = exp(-x^2/2), x >= 0, all of area V:

* box 0: the strip [0, R] x [0, f(R)] with the tail beyond R, its width
  X_0 = V / f(R); box i = 1 .. 255: [0, X_i] x [f(X_i), f(X_{i+1})], with
  X_1 = R, f(X_{i+1}) = f(X_i) + V / X_i and X_256 = 0 (the top box reaches f = 1);
* R is the root of the closing condition: the top box X_255 (1 - f(X_255)) has
  the area V = R f(R) + int_R^inf f, solved here by bisection in 60-digit
  arithmetic (mpmath); the literature's R = 3.6541528853610088 and
  V = 4.92867323399e-3 come out (tests/test_ziggurat.py).

A word u gives the box i = u mod 256 and the signed integer j = u >> 8
(arithmetic shift of u read as int32, so j in [-2^23, 2^23)): x = j W_i with
W_i = X_i / 2^23. If |j| < K_i = floor(2^23 X_{i+1} / X_i) (box 0: R / X_0),
z = x: the point lies in the part of the box under the curve (99 % of the
words). Otherwise, with U(u) = (u + 1/2) 2^-32 of the next word:

* box 0, the tail (Marsaglia 1964): a = -log(U) / R and b = -log(U') of the
  next two words, until 2 b >= a^2; z = R + a with the sign of j;
* box i >= 1, the wedge: z = x if F_i + U (F_{i+1} - F_i) < exp(-x x / 2)
  (F_i = f(X_i)); otherwise the next word starts over.

Every step is IEEE arithmetic in this order (no fused multiply-add) and libm's
exp and log, so the C of the kernels (derive/emit/templates/pvtol_ziggurat.in.h)
and the runtime's numpy reference (pvtol/core/ziggurat.py) give the same bits.
"""

from __future__ import annotations

import mpmath

#: boxes of the ziggurat; the words' low 8 bits choose one
BOXES = 256
#: bits of the signed integer j of a word (the bits above the box index)
J_BITS = 23
#: digits of the derivation's arithmetic
DIGITS = 60


def _f(x):
    return mpmath.exp(-x * x / 2)


def _area(r):
    """V(R) = R f(R) + int_R^inf f: the base strip and the tail."""
    return r * _f(r) + mpmath.sqrt(mpmath.pi / 2) * mpmath.erfc(r / mpmath.sqrt(2))


def _edges(r):
    """(V, [X_1, ..., X_255]) of the boxes on R; None where a box would reach above f = 1 (R too small)."""
    v = _area(r)
    x = [r]
    for _ in range(BOXES - 2):
        y = _f(x[-1]) + v / x[-1]
        if y >= 1:
            return v, None
        x.append(mpmath.sqrt(-2 * mpmath.log(y)))
    return v, x


def _closing(r):
    """The top box's area minus V (> 0: R too large; < 0 or no edges: R too small)."""
    v, x = _edges(r)
    if x is None:
        return mpmath.mpf(-1)
    return x[-1] * (1 - _f(x[-1])) - v


def radius():
    """R: the root of the closing condition, by bisection on [3, 4] to the derivation's precision."""
    with mpmath.workdps(DIGITS):
        lo, hi = mpmath.mpf(3), mpmath.mpf(4)
        if not (_closing(lo) < 0 < _closing(hi)):
            raise AssertionError("the closing condition does not change sign on [3, 4]")
        for _ in range(int(DIGITS * 3.33) + 8):  # halvings: 2^-208 is below 10^-DIGITS
            mid = (lo + hi) / 2
            if _closing(mid) < 0:
                lo = mid
            else:
                hi = mid
        return +(lo + hi) / 2


def tables() -> dict:
    """The ziggurat's numbers as doubles (correctly rounded) and integers.

    ``R``, ``V``; ``X`` (X_0 .. X_255, X_0 = V / f(R)); ``W`` (W_i = X_i / 2^23); ``K``
    (K_i = floor(2^23 X_{i+1} / X_i), K_0 from R / X_0, K_255 = 0); ``F`` (F_i = f(X_i),
    i = 0 .. 256, F_256 = 1).
    """
    r = radius()
    with mpmath.workdps(DIGITS):
        v, xs = _edges(r)
        x = [v / _f(r)] + xs + [mpmath.mpf(0)]  # X_0 .. X_256
        scale = mpmath.mpf(2) ** J_BITS
        k = [int(mpmath.floor(scale * x[i + 1] / x[i])) for i in range(BOXES)]
        return {
            "R": float(r),
            "V": float(v),
            "X": [float(x[i]) for i in range(BOXES)],
            "W": [float(x[i] / scale) for i in range(BOXES)],
            "K": k,
            "F": [float(_f(x[i])) for i in range(BOXES)] + [1.0],
        }


def render_module(t: dict, header: str) -> str:
    """generated/ziggurat.py: the tables, for the runtime's reference (pvtol/core/ziggurat.py)."""

    def floats(name, values):
        rows = [", ".join(repr(v) for v in values[i : i + 4]) for i in range(0, len(values), 4)]
        return f"{name} = (\n" + "".join(f"    {r},\n" for r in rows) + ")\n"

    def ints(name, values):
        rows = [", ".join(str(v) for v in values[i : i + 8]) for i in range(0, len(values), 8)]
        return f"{name} = (\n" + "".join(f"    {r},\n" for r in rows) + ")\n"

    return (
        header
        + '\n"""The ziggurat of the measurement noise: its tables, derived in derive/control/sensor_noise.py.\n\n'
        "R: the base strip's edge; V: each box's area; W[i] = X_i / 2^23; K[i] = floor(2^23 X_{i+1} / X_i);\n"
        'F[i] = exp(-X_i^2 / 2) (F[256] = 1).\n"""\n\n'
        f"BOXES = {BOXES}\nJ_BITS = {J_BITS}\nR = {t['R']!r}\nV = {t['V']!r}\n"
        + floats("W", t["W"])
        + ints("K", t["K"])
        + floats("F", t["F"])
    )


def render_c_tables(t: dict) -> str:
    """The C definitions of the tables (hexadecimal floats: exactly the doubles above)."""

    def floats(name, values):
        rows = [", ".join(v.hex() for v in values[i : i + 4]) for i in range(0, len(values), 4)]
        return f"static const double {name}[{len(values)}] = {{\n" + "".join(f"  {r},\n" for r in rows) + "};\n"

    rows = [", ".join(f"{v}u" for v in t["K"][i : i + 8]) for i in range(0, BOXES, 8)]
    return (
        f"#define ZIG_BOXES {BOXES}\n#define ZIG_J_BITS {J_BITS}\nstatic const double ZIG_R = {t['R'].hex()};\n"
        + floats("ZIG_W", t["W"])
        + f"static const uint32_t ZIG_K[{BOXES}] = {{\n"
        + "".join(f"  {r},\n" for r in rows)
        + "};\n"
        + floats("ZIG_F", t["F"])
    )
