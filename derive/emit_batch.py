"""The Monte Carlo kernel: many runs of the monitored RK4 step at once, in SIMD lanes, as C.

CasADi's code generator writes one run at a time (generated/rk4_<c>.c). For
Monte Carlo batches this module emits generated/batch_<c>.c: the monitored
RK4 step (derive/rk4.py) and the wind map (derive/wind.py) translated
instruction by instruction from their CasADi SX algorithms into C on lane
vectors of 4 doubles (GCC/Clang vector extensions: AVX2 on x86-64, plain
scalar code elsewhere), two lane groups interleaved, so 8 runs advance
together. Every work value of the algorithm is classified:

* invariant: depends on p, k, dt and constants only; computed once per batch;
* uniform: depends on t as well, equal in every lane; computed once per step;
* lane: depends on the state or the wind; one vector operation for all lanes.

Each instruction becomes the same IEEE operation as in CasADi's own C and
its virtual machine (no reassociation, no contraction: compile with
-ffp-contract=off), so the kernel's arithmetic is bit-for-bit that of
``pvtol.simulate``. Only the elementary functions sin, cos, atan, exp of lane
values can differ: compiled with ``-DPVTOL_FAST_MATH`` on x86-64 with AVX2
and glibc they are glibc's vector functions (libmvec, within 4 ulp);
otherwise each lane calls the scalar libm function, which is the exact mode.
There sin and cos of one lane value are one ``sincos`` call a lane (with
glibc), as GCC compiles the sin and cos of one argument in the one-run code
(generated/rk4_<c>.c), a third fewer calls; glibc's sincos returns sin's and
cos's bits (tests/test_batch.py checks the lane code against CasADi).
Invariant and uniform values, and every other libm operation, are scalar
libm calls in both builds.

Each file has two drivers over the same instruction list:
``pvtol_batch_<c>`` takes p, p_model, k and the initial accumulator once for
the whole batch (the classes above), ``pvtol_batch_lanes_<c>`` takes them per
run (lane inputs). In the per-run kernel a value of p, p_model, k (and dt)
alone is a lane invariant, computed once per group of 4 runs with scalar libm
functions (what the per-batch kernel computes once per batch); a value of t
and of those is lane code once per step, ahead of the state's lane code
(what the per-batch kernel computes once per step as a scalar). Elementary
functions of both kinds are scalar libm, in both builds (those of the second
kind, the reference trajectory's exp, called once for 4 lanes that hold the
same argument), so with equal rows the per-run kernel gives the per-batch
kernel's bits in either build, and which of the two ran a run does not
change its result. When the 8 runs of a call hold the same lane invariants
that the values of the second kind read (equal gains, the plants apart or
not), the step computes those values once, as the per-batch kernel's scalar
code, and broadcasts them (``lanes_agree_<c>``): the same operations on the
same numbers, without a vector operation per lane group.

Each kernel has two drivers: ``pvtol_batch_<tag>`` takes every run's uniform
numbers; ``pvtol_batch_seeded_<tag>`` draws them itself, one generator per
lane, with a C translation of numpy's SeedSequence, PCG64 and
``Generator.random`` (``_RNG``: integer arithmetic, so bit for bit numpy's
numbers on every machine), so that no uniform numbers are made in Python or
cross into the kernel. generated/wind.c has the same generator for the wind
of ``pvtol.simulate`` (from a SeedSequence's pool), and the wind map with
the same operations on each value, laid out for one run: its values in row
order, LANES of them mapped as they lie by the code of one component
(``_wind_one``), the scales read as lane vectors.
"""

from __future__ import annotations

import math
import re

import casadi as ca

#: runs per lane group (doubles per vector) and lane groups interleaved per step
WIDTH = 4
GROUPS = 2
LANES = WIDTH * GROUPS

#: exported names of the entry points that draw the wind's uniform numbers in C (numpy's generator, bit for bit):
#: in generated/batch_<tag>.c the seeded kernels (per batch and per run) and their generator alone, in
#: generated/wind.c the generator of a SeedSequence's pool and the wind from it, and the uniform numbers of the
#: runs' parameter streams
SEEDED = "pvtol_batch_seeded_{tag}"
LANES_SEEDED = "pvtol_batch_lanes_seeded_{tag}"
UNIFORMS = "pvtol_uniforms_{tag}"
UNIFORMS_RUN = "pvtol_uniforms_run"
UNIFORMS_POOL = "pvtol_uniforms_pool"
WIND_POOL = "pvtol_wind_pool"
STREAM_UNIFORMS = "pvtol_stream_uniforms"
WIND_SEED = "pvtol_wind_seed"

#: PCG64's multiplier (numpy's PCG_DEFAULT_MULTIPLIER_128), and what four steps of the generator multiply and add
#: (RNG_MULT4, RNG_SUM4 of _RNG, for rng_fill)
PCG_MULT = (2549297995355413924 << 64) | 4865540595714422341
PCG_MULT4 = pow(PCG_MULT, 4, 2**128)
PCG_SUM4 = (1 + PCG_MULT + pow(PCG_MULT, 2, 2**128) + pow(PCG_MULT, 3, 2**128)) % 2**128

_OPS = {getattr(ca, a): a[3:] for a in dir(ca) if a.startswith("OP_")}

#: further operations that are one libm call: each lane calls it (exact in both builds, no vector version)
_LIBM_UNARY = {"TAN": "tan", "ASIN": "asin", "ACOS": "acos", "SINH": "sinh", "COSH": "cosh", "TANH": "tanh",
               "ASINH": "asinh", "ACOSH": "acosh", "ATANH": "atanh", "LOG": "log", "LOG1P": "log1p",
               "EXPM1": "expm1", "ERF": "erf", "FLOOR": "floor", "CEIL": "ceil"}
_LIBM_BINARY = {"POW": "pow", "CONSTPOW": "pow", "ATAN2": "atan2", "FMOD": "fmod", "COPYSIGN": "copysign"}
_UNARY = {"ASSIGN", "NEG", "TWICE", "SQ", "INV", "FABS", "SIGN", "SQRT", "NOT", "SIN", "COS", "ATAN", "EXP",
          *_LIBM_UNARY}

#: scalar C of each operation, as CasADi's code generator writes it
_SCALAR = {
    "ASSIGN": "{0}", "ADD": "{0}+{1}", "SUB": "{0}-{1}", "MUL": "{0}*{1}", "DIV": "{0}/{1}", "NEG": "-{0}",
    "TWICE": "2.*{0}", "SQ": "{0}*{0}", "INV": "1./{0}", "FABS": "fabs({0})", "SQRT": "sqrt({0})",
    "SIGN": "pvtol_sign({0})", "LT": "({0}<{1})", "LE": "({0}<={1})", "EQ": "({0}=={1})", "NE": "({0}!={1})",
    "AND": "({0}&&{1})", "OR": "({0}||{1})", "NOT": "(!{0})", "IF_ELSE_ZERO": "({0}?{1}:0)",
    "FMAX": "fmax({0},{1})", "FMIN": "fmin({0},{1})", "SIN": "sin({0})", "COS": "cos({0})",
    "ATAN": "atan({0})", "EXP": "exp({0})",
}

#: vector C of each operation (macros and inline functions of _PRELUDE)
_VECTOR = {
    "ASSIGN": "{0}", "ADD": "{0}+{1}", "SUB": "{0}-{1}", "MUL": "{0}*{1}", "DIV": "{0}/{1}", "NEG": "-{0}",
    "TWICE": "{0}+{0}", "SQ": "{0}*{0}", "INV": "V_ONE/{0}", "FABS": "v_fabs({0})", "SQRT": "v_sqrt({0})",
    "SIGN": "v_sign({0})", "LT": "v_bool({0}<{1})", "LE": "v_bool({0}<={1})", "EQ": "v_bool({0}=={1})",
    "NE": "v_bool({0}!={1})", "AND": "v_bool(({0}!=0)&({1}!=0))", "OR": "v_bool(({0}!=0)|({1}!=0))",
    "NOT": "v_bool({0}==0)", "IF_ELSE_ZERO": "v_and({0}!=0,{1})", "FMAX": "v_fmax({0},{1})",
    "FMIN": "v_fmin({0},{1})", "SIN": "v_sin({0})", "COS": "v_cos({0})", "ATAN": "v_atan({0})", "EXP": "v_exp({0})",
}
_SCALAR.update({op: f + "({0})" for op, f in _LIBM_UNARY.items()})
_SCALAR.update({op: f + "({0},{1})" for op, f in _LIBM_BINARY.items()})
_VECTOR.update({op: f"v_lanes({f},{{0}})" for op, f in _LIBM_UNARY.items()})
_VECTOR.update({op: f"v_lanes2({f},{{0}},{{1}})" for op, f in _LIBM_BINARY.items()})

#: as _VECTOR, but sin, cos, atan, exp per lane from scalar libm (in both builds): the lane code of the lane
#: invariants (once per run), which the per-batch kernel computes as scalars
_EXACT_VECTOR = dict(_VECTOR, SIN="v_lanes(sin,{0})", COS="v_lanes(cos,{0})", ATAN="v_lanes(atan,{0})",
                     EXP="v_lanes(exp,{0})")

#: the lane code of values of t and per-run inputs: scalar libm functions, called once if the lanes agree
_UNIFORM_VECTOR = dict(_VECTOR, SIN="v_same(sin,{0})", COS="v_same(cos,{0})", ATAN="v_same(atan,{0})",
                       EXP="v_same(exp,{0})")


def _sincos_pairs(fn: ca.Function) -> dict:
    """The sin and cos instructions of one work value: each instruction -> its partner's variable number.

    Variables are numbered as _Kernel numbers them (every instruction but
    OUTPUT, from 1); a value is its writing instruction, as work registers
    are reused.
    """
    written, number, seen = {}, {}, {}
    count = 0
    for k in range(fn.n_instructions()):
        op = _OPS[fn.instruction_id(k)]
        if op == "OUTPUT":
            continue
        count += 1
        number[k] = count
        if op in ("SIN", "COS"):
            seen.setdefault(written[fn.instruction_input(k)[0]], {}).setdefault(op, []).append(k)
        written[fn.instruction_output(k)[0]] = k
    pairs = {}
    for ops in seen.values():
        if len(ops.get("SIN", ())) == 1 and len(ops.get("COS", ())) == 1:
            (a,), (b,) = ops["SIN"], ops["COS"]
            pairs[a], pairs[b] = number[b], number[a]
    return pairs


def _combine(classes) -> str:
    """The class of an operation's result from its arguments' classes.

    'c' invariant, 'u' uniform (t), 'v' lane (the state, the wind) as in the
    module docstring; the per-run kernel adds 'l' (a lane invariant: depends
    on per-run inputs p, p_model, k, not on t or the state; one vector per
    lane group for the whole run) and 'w' (lane-valued, from 'u' and 'l', not
    from the state). For 'c', 'u', 'v' alone this is the order c < u < v.
    """
    s = set(classes)
    if "v" in s:
        return "v"
    if "w" in s or {"u", "l"} <= s:
        return "w"
    return "l" if "l" in s else "u" if "u" in s else "c"


_PRELUDE = r"""#include <math.h>
#include <string.h>
#if defined(_WIN32)
#define PVTOL_EXPORT __declspec(dllexport)
#else
#define PVTOL_EXPORT __attribute__((visibility("default")))
#endif
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wpsabi" /* the vector type changes no ABI here: every V function is static */
#endif

/* Lane vectors of 4 doubles and their masks (GCC/Clang vector extensions). */
typedef double V __attribute__((vector_size(32), aligned(32)));
typedef long long M __attribute__((vector_size(32), aligned(32)));
#define V_ONE ((V){1.0, 1.0, 1.0, 1.0})
#define V_B(x) ((V){(x), (x), (x), (x)})
static inline V v_ld(const double* p) { V v; memcpy(&v, p, sizeof v); return v; }
static inline void v_st(double* p, V v) { memcpy(p, &v, sizeof v); }
static inline V v_sel(M m, V a, V b) { return (V)((m & (M)a) | (~m & (M)b)); }
static inline V v_and(M m, V a) { return (V)(m & (M)a); }
static inline V v_bool(M m) { return (V)(m & (M)V_ONE); }
static inline V v_fabs(V a) { return (V)((M)a & ~(M)V_B(-0.0)); }
/* fmax/fmin of C99: a NaN operand loses to a number */
static inline V v_fmax(V a, V b) { return v_sel((a > b) | (b != b), a, b); }
static inline V v_fmin(V a, V b) { return v_sel((a < b) | (b != b), a, b); }
/* CasADi's sign: -1, 0 or 1, NaN stays NaN */
static inline double pvtol_sign(double x) { return x < 0 ? -1 : x > 0 ? 1 : x; }
static inline V v_sign(V x) { return v_sel(x < 0, -V_ONE, v_sel(x > 0, V_ONE, x)); }
static inline V v_lanes(double (*f)(double), V a) {
  V r;
  for (int i = 0; i < 4; ++i) r[i] = f(a[i]);
  return r;
}
static inline V v_lanes2(double (*f)(double, double), V a, V b) {
  V r;
  for (int i = 0; i < 4; ++i) r[i] = f(a[i], b[i]);
  return r;
}
#if defined(__AVX__)
#include <immintrin.h>
static inline V v_sqrt(V a) { return (V)_mm256_sqrt_pd((__m256d)a); }
#else
static inline V v_sqrt(V a) { return v_lanes(sqrt, a); }
#endif
#if defined(PVTOL_FAST_MATH) && defined(__AVX2__) && defined(__FMA__) && defined(__GLIBC__)
/* glibc's vector math (libmvec, AVX2 variants; link with -lmvec) */
#define PVTOL_MATH "libmvec"
#define PVTOL_MATH_LIBMVEC
__m256d _ZGVdN4v_sin(__m256d);
__m256d _ZGVdN4v_cos(__m256d);
__m256d _ZGVdN4v_atan(__m256d);
__m256d _ZGVdN4v_exp(__m256d);
static inline V v_sin(V a) { return (V)_ZGVdN4v_sin((__m256d)a); }
static inline V v_cos(V a) { return (V)_ZGVdN4v_cos((__m256d)a); }
static inline V v_atan(V a) { return (V)_ZGVdN4v_atan((__m256d)a); }
static inline V v_exp(V a) { return (V)_ZGVdN4v_exp((__m256d)a); }
#else
/* exact mode: every lane calls the scalar libm function, as the one-run code does */
#define PVTOL_MATH "libm"
static inline V v_sin(V a) { return v_lanes(sin, a); }
static inline V v_cos(V a) { return v_lanes(cos, a); }
static inline V v_atan(V a) { return v_lanes(atan, a); }
static inline V v_exp(V a) { return v_lanes(exp, a); }
#endif
/* sin and cos of one value. Exact mode with glibc: one sincos call a lane, as GCC makes of the one-run code's
   sin and cos of one argument (glibc's sincos gives sin's and cos's bits); otherwise v_sin and v_cos. */
#if !defined(PVTOL_MATH_LIBMVEC) && defined(__GLIBC__)
void sincos(double, double*, double*);
static inline void v_sincos(V a, V* s, V* c) {
  for (int i = 0; i < 4; ++i) {
    double si, ci;
    sincos(a[i], &si, &ci);
    (*s)[i] = si;
    (*c)[i] = ci;
  }
}
#else
static inline void v_sincos(V a, V* s, V* c) { *s = v_sin(a); *c = v_cos(a); }
#endif
"""

_RNG = r"""
/* numpy's default Generator, bit for bit (numpy 1.19 and later; checked against numpy by tests/test_rng.py):
   SeedSequence (numpy/random/bit_generator.pyx: mix_entropy, get_assembled_entropy, generate_state),
   PCG64 seeded from generate_state(4, uint64) (_pcg64.pyx, pcg64_set_seed and pcg_setseq_128_srandom_r of
   src/pcg64/pcg64.{c,h}), its XSL-RR output, and Generator.random: (next64 >> 11) * 2^-53
   (_common.pxd uint64_to_double, filled in C order by random_standard_uniform_fill). */
#include <stdint.h>
#define RNG_POOL 4 /* SeedSequence's default pool size */
static inline uint32_t rng_hashmix(uint32_t value, uint32_t* hash_const) {
  value ^= *hash_const;
  *hash_const *= 0x931e8875u; /* MULT_A */
  value *= *hash_const;
  value ^= value >> 16;       /* XSHIFT */
  return value;
}
static inline uint32_t rng_mix(uint32_t x, uint32_t y) {
  uint32_t r = 0xca01f9ddu * x - 0x4973f715u * y; /* MIX_MULT_L, MIX_MULT_R */
  r ^= r >> 16;
  return r;
}
/* Word i of the assembled entropy of SeedSequence(S, spawn_key=(run,)) (n_run = 1 or 2 words of run), or of
   SeedSequence(S) (n_run = 0): the words of S (n_s >= 1, little end first), then with a spawn key zeros up to
   the pool size (numpy pads the run entropy when there is one) and the words of run (one, or two from 2^32
   on). */
static inline uint32_t rng_entropy_word(const uint32_t* s, long n_s, long n_run, const uint32_t* run_words,
                                        long i) {
  const long padded = n_run && n_s < RNG_POOL ? RNG_POOL : n_s;
  return i < n_s ? s[i] : i < padded ? 0u : run_words[i - padded];
}
/* The pool (mix_entropy of a pool of 4 words) of that SeedSequence */
static void rng_entropy_pool(const uint32_t* s, long n_s, long n_run, const uint32_t* run_words, uint32_t* pool) {
  const long n = (n_run && n_s < RNG_POOL ? RNG_POOL : n_s) + n_run;
  uint32_t h = 0x43b0d7e5u; /* INIT_A */
  for (int i = 0; i < RNG_POOL; ++i)
    pool[i] = rng_hashmix(i < n ? rng_entropy_word(s, n_s, n_run, run_words, i) : 0u, &h);
  for (int src = 0; src < RNG_POOL; ++src)
    for (int dst = 0; dst < RNG_POOL; ++dst)
      if (src != dst) pool[dst] = rng_mix(pool[dst], rng_hashmix(pool[src], &h));
  for (long src = RNG_POOL; src < n; ++src)
    for (int dst = 0; dst < RNG_POOL; ++dst)
      pool[dst] = rng_mix(pool[dst], rng_hashmix(rng_entropy_word(s, n_s, n_run, run_words, src), &h));
}
/* SeedSequence(S, spawn_key=(run,)).pool */
static void rng_run_pool(const uint32_t* s, long n_s, uint64_t run, uint32_t* pool) {
  const uint32_t run_words[2] = {(uint32_t)run, (uint32_t)(run >> 32)};
  rng_entropy_pool(s, n_s, run >> 32 ? 2 : 1, run_words, pool);
}
#if defined(__SIZEOF_INT128__) && !defined(PVTOL_RNG_EMULATED)
typedef unsigned __int128 rng_u128;
#define RNG_U128(hi, lo) (((rng_u128)(uint64_t)(hi) << 64) | (uint64_t)(lo))
#define RNG_HI(x) ((uint64_t)((x) >> 64))
#define RNG_LO(x) ((uint64_t)(x))
static inline rng_u128 rng_muladd(rng_u128 a, rng_u128 b, rng_u128 c) { return a * b + c; }
static inline rng_u128 rng_add(rng_u128 a, rng_u128 b) { return a + b; }
#else
/* without a 128-bit integer type: numpy's PCG_EMULATED_128BIT_MATH, the same bits */
typedef struct { uint64_t hi, lo; } rng_u128;
#define RNG_U128(h, l) ((rng_u128){(uint64_t)(h), (uint64_t)(l)})
#define RNG_HI(x) ((x).hi)
#define RNG_LO(x) ((x).lo)
static inline rng_u128 rng_add(rng_u128 a, rng_u128 b) {
  rng_u128 r = {a.hi + b.hi, a.lo + b.lo};
  r.hi += r.lo < b.lo;
  return r;
}
static inline rng_u128 rng_muladd(rng_u128 a, rng_u128 b, rng_u128 c) {
  const uint64_t a0 = a.lo & 0xffffffffu, a1 = a.lo >> 32, b0 = b.lo & 0xffffffffu, b1 = b.lo >> 32;
  const uint64_t w0 = a0 * b0, t = a1 * b0 + (w0 >> 32), w1 = (t & 0xffffffffu) + a0 * b1;
  rng_u128 r = {a1 * b1 + (t >> 32) + (w1 >> 32) + a.hi * b.lo + a.lo * b.hi, a.lo * b.lo};
  return rng_add(r, c);
}
#endif
typedef struct { rng_u128 state, inc; } rng_pcg64;
#define RNG_MULT RNG_U128(MULT_HI, MULT_LO) /* PCG_DEFAULT_MULTIPLIER_128 */
/* Word i (uint32) of SeedSequence.generate_state for a SeedSequence with this pool, the words taken in order
   from i = 0 with *hash_const = INIT_B (0x8b51f9dd) before the first */
static inline uint32_t rng_state_word(const uint32_t* pool, long pool_size, long i, uint32_t* hash_const) {
  uint32_t v = pool[i % pool_size] ^ *hash_const;
  *hash_const *= 0x58f38dedu; /* MULT_B */
  v *= *hash_const;
  return v ^ (v >> 16);
}
/* PCG64(SeedSequence with this pool): generate_state(4, uint64), then pcg64_set_seed */
static void rng_seed(rng_pcg64* g, const uint32_t* pool, long pool_size) {
  uint32_t h = 0x8b51f9ddu, w[8]; /* INIT_B */
  for (int i = 0; i < 8; ++i) w[i] = rng_state_word(pool, pool_size, i, &h);
  uint64_t s[4];
  for (int i = 0; i < 4; ++i) s[i] = w[2 * i] | (uint64_t)w[2 * i + 1] << 32; /* uint32 pairs, little-endian */
  const rng_u128 initstate = RNG_U128(s[0], s[1]), initseq = RNG_U128(s[2], s[3]);
  g->inc = RNG_U128(RNG_HI(initseq) << 1 | RNG_LO(initseq) >> 63, RNG_LO(initseq) << 1 | 1u);
  g->state = rng_muladd(RNG_U128(0, 0), RNG_MULT, g->inc);
  g->state = rng_muladd(rng_add(g->state, initstate), RNG_MULT, g->inc);
}
/* The double of Generator.random() from a state just stepped to */
static inline double rng_output(rng_u128 state) {
  const uint64_t hi = RNG_HI(state), x = hi ^ RNG_LO(state);
  const unsigned rot = (unsigned)(hi >> 58);
  /* below 2^53, so the signed conversion is exact (and cheaper than the unsigned one without AVX-512) */
  return (double)(int64_t)((x >> rot | x << ((-rot) & 63)) >> 11) * (1.0 / 9007199254740992.0);
}
/* Generator.random(): the next double in [0, 1) */
static inline double rng_double(rng_pcg64* g) {
  g->state = rng_muladd(g->state, RNG_MULT, g->inc);
  return rng_output(g->state);
}
/* RNG_MULT^4 and 1 + RNG_MULT + RNG_MULT^2 + RNG_MULT^3 (mod 2^128): four steps of the generator are one
   step state -> state RNG_MULT^4 + inc RNG_SUM4 (written by derive/emit_batch.py) */
#define RNG_MULT4 RNG_U128(MULT4_HI, MULT4_LO)
#define RNG_SUM4 RNG_U128(SUM4_HI, SUM4_LO)
/* The next `count` doubles of one generator, as `count` calls of rng_double: four states a draw apart, each
   stepped four draws at a time, so that four independent multiplications overlap instead of one chain of
   them (a third of the time for a run's 9,000 numbers). */
static void rng_fill(rng_pcg64* g, long count, double* out) {
  long i = 0;
  if (count >= 8) {
    const rng_u128 inc4 = rng_muladd(g->inc, RNG_SUM4, RNG_U128(0, 0));
    rng_u128 s0 = rng_muladd(g->state, RNG_MULT, g->inc);
    rng_u128 s1 = rng_muladd(s0, RNG_MULT, g->inc), s2 = rng_muladd(s1, RNG_MULT, g->inc);
    rng_u128 s3 = rng_muladd(s2, RNG_MULT, g->inc);
    for (;;) { /* s0 .. s3: the states of draws i .. i + 3 */
      out[i] = rng_output(s0);
      out[i + 1] = rng_output(s1);
      out[i + 2] = rng_output(s2);
      out[i + 3] = rng_output(s3);
      i += 4;
      if (i + 4 > count) break;
      s0 = rng_muladd(s0, RNG_MULT4, inc4);
      s1 = rng_muladd(s1, RNG_MULT4, inc4);
      s2 = rng_muladd(s2, RNG_MULT4, inc4);
      s3 = rng_muladd(s3, RNG_MULT4, inc4);
    }
    g->state = s3; /* the state of draw i - 1: the next rng_double gives draw i */
  }
  for (; i < count; ++i) out[i] = rng_double(g);
}
static void rng_run(rng_pcg64* g, const uint32_t* s, long n_s, uint64_t run) {
  uint32_t pool[RNG_POOL];
  rng_run_pool(s, n_s, run, pool);
  rng_seed(g, pool, RNG_POOL);
}
"""
_RNG = (_RNG.replace("MULT_HI", f"{PCG_MULT >> 64}ULL").replace("MULT_LO", f"{PCG_MULT % 2**64}ULL")
        .replace("MULT4_HI", f"{PCG_MULT4 >> 64}ULL").replace("MULT4_LO", f"{PCG_MULT4 % 2**64}ULL")
        .replace("SUM4_HI", f"{PCG_SUM4 >> 64}ULL").replace("SUM4_LO", f"{PCG_SUM4 % 2**64}ULL"))



def _const(c: float) -> str:
    if math.isnan(c):
        return "NAN"
    if math.isinf(c):
        return "INFINITY" if c > 0 else "-INFINITY"
    return repr(float(c))


class _Kernel:
    """The instruction list of one SX function, classified and printed as C."""

    def __init__(self, fn: ca.Function, classes: dict, scalar_inputs: dict, lane_inputs: dict, outputs: dict):
        """classes: input index -> 'c' | 'u' | 'l' | 'v' (see _combine); scalar_inputs: index -> C of input nz ``{}``;
        lane_inputs: index -> C array of lane-major input (nz i at [4 i]); outputs: index -> C array."""
        if not fn.is_a("SXFunction"):
            raise TypeError(f"{fn.name()}: only SX functions can be emitted as lane code")
        self.fn = fn
        self.invariant, self.uniform, self.lane = [], [], []
        cls, name = {}, {}
        self.used = set()  # invariants read by the per-step code
        self.lane_invariant = []  # class 'l' (see _combine): computed once per lane group, as vectors
        self.used_lane = set()  # lane invariants read by the per-step code
        self.used_by_lane = set()  # invariants read by the lane invariants
        # class 'w': per step, before the lane code (no state needed), as (variable, its lane code, its scalar
        # code): the scalar one, for a step whose lanes all hold the same lane invariants these read, is the
        # per-batch kernel's uniform code ('u'), each lane invariant read from lane 0 (_lane_uniform_code)
        self.lane_uniform = []
        self.uniform_lane_inputs = set()  # the lane invariants read by 'w' values
        count = 0
        pair = _sincos_pairs(fn)  # instruction of a sin/cos pair -> the variable number of the other one
        paired = set()  # lane variables a sin/cos pair's first instruction has set
        for k in range(fn.n_instructions()):
            op = _OPS[fn.instruction_id(k)]
            i, o = fn.instruction_input(k), fn.instruction_output(k)
            if op == "OUTPUT":
                w = i[0]
                src = name[w] if cls[w] in "lwv" else f"V_B({name[w]})"
                if cls[w] == "c":
                    self.used.add(name[w])
                elif cls[w] == "l":
                    self.used_lane.add(name[w])
                self.lane.append(f"v_st({outputs[o[0]]} + {WIDTH * o[1]}, {src});")
                continue
            count += 1
            if op == "CONST":
                c, text = "c", _const(fn.instruction_constant(k))
            elif op == "INPUT":
                c = classes[i[0]]
                text = (scalar_inputs[i[0]].format(i[1]) if c in "cu"
                        else f"v_ld({lane_inputs[i[0]]} + {WIDTH * i[1]})")
            else:
                if op not in _SCALAR:
                    raise NotImplementedError(f"{fn.name()}: operation {op} has no lane code (derive/emit_batch.py)")
                args = [i[0]] if op in _UNARY else list(i[:2])
                c = _combine(cls[a] for a in args)
                if c in "uwv":
                    self.used.update(name[a] for a in args if cls[a] == "c")
                    self.used_lane.update(name[a] for a in args if cls[a] == "l")
                if c == "w":
                    self.uniform_lane_inputs.update(name[a] for a in args if cls[a] == "l")
                    scalar = _SCALAR[op].format(*(_lane0(name[a]) if cls[a] == "l" else _scalar(name[a])
                                                  if cls[a] == "w" else name[a] for a in args))
                elif c == "l":
                    self.used_by_lane.update(name[a] for a in args if cls[a] == "c")
                if c in "lwv":  # a lane vector, scalars broadcast; lane invariants with scalar libm functions
                    table = _EXACT_VECTOR if c == "l" else _UNIFORM_VECTOR if c == "w" else _VECTOR
                    text = table[op].format(*(name[a] if cls[a] in "lwv" else f"V_B({name[a]})" for a in args))
                else:
                    text = _SCALAR[op].format(*(name[a] for a in args))
            var = f"{'v' if c == 'w' else c}{count}"
            cls[o[0]], name[o[0]] = c, var
            if var in paired:  # set with its partner (v_sincos below)
                continue
            if c == "v" and k in pair:  # sin and cos of one lane value: one call for both
                partner = f"v{pair[k]}"
                paired.add(partner)
                s_var, c_var = (var, partner) if op == "SIN" else (partner, var)
                self.lane.append(f"V {s_var}, {c_var}; v_sincos({name[i[0]]}, &{s_var}, &{c_var});")
                continue
            if c == "c":
                self.invariant.append((var, text))
            elif c == "l":
                self.lane_invariant.append((var, text))
            elif c == "u":
                self.uniform.append(f"const double {var} = {text};")
            elif c == "w":
                self.lane_uniform.append((var, text, scalar))
            else:
                self.lane.append(f"const V {var} = {text};")

    def invariants_c(self, fname: str, params: str) -> str:
        body = "".join(f"  const double {v} = {t};\n" for v, t in self.invariant)
        body += "".join(f"  c[{j}] = {v};\n" for j, (v, _) in enumerate(self.invariant))
        params = f"{params}, double* restrict c" if params else "double* restrict c"
        return f"static void {fname}({params}) {{\n{body}}}\n"

    def load_invariants(self) -> list:
        return [f"const double {v} = c[{j}];" for j, (v, _) in enumerate(self.invariant) if v in self.used]

    def stored_lane(self) -> list:
        """The lane invariants the per-step code reads, in the order they are stored."""
        return [v for v, _ in self.lane_invariant if v in self.used_lane]

    def lane_invariants_c(self, fname: str, params: str) -> str:
        """C computing the lane invariants of one group of lanes (lane-major inputs) into ``cl``."""
        body = "".join(f"  const double {v} = c[{j}];\n" for j, (v, _) in enumerate(self.invariant)
                       if v in self.used_by_lane)
        body += "".join(f"  const V {v} = {t};\n" for v, t in self.lane_invariant)
        body += "".join(f"  v_st(cl + {WIDTH * j}, {v});\n" for j, v in enumerate(self.stored_lane()))
        return f"static void {fname}(const double* restrict c, {params}, double* restrict cl) {{\n{body}}}\n"


def _lane0(var: str) -> str:
    """Lane 0 of the first lane group's vector ``var`` (a lane invariant, suffixed _0 as _interleave names it)."""
    return f"{var}_0[0]"


def _scalar(var: str) -> str:
    """The scalar twin s<n> of the 'w' lane variable v<n> (_lane_uniform_code)."""
    return f"s{var[1:]}"


_GROUPED = re.compile(r"\b(v\d+|acc|nxt|d|u)\b")


def _interleave(lines: list, groups: int, pat=_GROUPED) -> list:
    """Each lane statement once per lane group, the groups' variables and arrays suffixed _0, _1, ..."""
    out = []
    for line in lines:
        for g in range(groups):
            out.append(pat.sub(lambda m: f"{m.group(1)}_{g}", line))
    return out


def render(tag: str, monitored: ca.Function, wind: ca.Function, header: str) -> str:
    """C source of the Monte Carlo kernel of controller ``tag``."""
    n_acc = monitored.size1_in("acc")
    n_d = monitored.size1_in("d")
    if wind.size1_out(0) != n_d:
        raise ValueError(f"wind map gives {wind.size1_out(0)} values, the step takes {n_d}")
    names = monitored.name_in()
    pos = {n: names.index(n) for n in ("acc", "t", "d", "p", "p_model", "k", "dt")}
    step = _Kernel(
        monitored,
        {pos["acc"]: "v", pos["d"]: "v", pos["t"]: "u", pos["p"]: "c", pos["p_model"]: "c", pos["k"]: "c",
         pos["dt"]: "c"},
        {pos["t"]: "t", pos["p"]: "p[{}]", pos["p_model"]: "pm[{}]", pos["k"]: "k[{}]", pos["dt"]: "dt"},
        {pos["acc"]: "acc", pos["d"]: "d"},
        {0: "nxt"},
    )
    wmap = _wind_kernel(wind)
    n_cs, n_cw = max(len(step.invariant), 1), max(len(wmap.invariant), 1)
    lanes = ", ".join(f"const double* restrict acc_{g}, const double* restrict d_{g}, double* restrict nxt_{g}"
                      for g in range(GROUPS))
    ind = "\n  ".join
    src = [
        header,
        f"/* Monte Carlo kernel of {tag}: {monitored.name()} and {wind.name()}, {LANES} runs at a time\n"
        f"   ({GROUPS} groups of {WIDTH} lanes). Emitted from their CasADi instruction lists by\n"
        "   derive/emit_batch.py; see there for what each value class means. */\n",
        _PRELUDE,
        _RNG,
        f"#define NACC {n_acc}\n#define ND {n_d}\n#define LANES {LANES}\n",
        step.invariants_c(f"step_invariants_{tag}", "const double* restrict p, const double* restrict pm, "
                          "const double* restrict k, double dt"),
        f"/* one monitored RK4 step of {LANES} runs; arrays lane-major: value i of lane l at [4 i + l] */\n"
        f"static inline void step_{tag}(const double* restrict c, double t, {lanes}) {{\n  "
        + ind(step.load_invariants() + step.uniform + _interleave(step.lane, GROUPS)) + "\n}\n",
        _wind_c(wmap, tag),
        _DRIVER.replace("TAG", tag).replace("N_CS", str(n_cs)).replace("N_CW", str(n_cw))
        .replace("WIND_ARGS", _WIND_ARGS).replace("STEP_ARGS", _STEP_ARGS),
        _render_lanes(tag, monitored, n_cw),
        _SEEDED_DRIVER.replace("TAG", tag).replace("N_CS", str(n_cs)).replace("N_CW", str(n_cw))
        .replace("WIND_ARGS", _WIND_ARGS).replace("STEP_ARGS", _STEP_ARGS),
    ]
    return "\n".join(src)


#: the per-run kernel's lane variables and arrays, suffixed per lane group
_GROUPED_LANES = re.compile(r"\b(v\d+|l\d+|acc|nxt|d|cl)\b")


def _render_lanes(tag: str, monitored: ca.Function, n_cw: int) -> str:
    """C of ``pvtol_batch_lanes_<tag>``: the kernel with p, p_model, k and the initial accumulator per run.

    The same instruction list as the per-batch kernel, classified with p,
    p_model, k as lane inputs: what depends on them alone is computed once per
    lane group and run ('l'), what the per-batch kernel computes once per step
    as a scalar ('u' with p) is lane code with scalar libm functions ('w'), so
    with equal rows the result is the per-batch kernel's bit for bit in either
    build. Reuses the wind code of the per-batch kernel (same file).
    """
    names = monitored.name_in()
    pos = {n: names.index(n) for n in ("acc", "t", "d", "p", "p_model", "k", "dt")}
    n_acc, n_p, n_k = (monitored.size1_in(n) for n in ("acc", "p", "k"))
    if monitored.size1_in("p_model") != n_p:
        raise ValueError(f"p_model has {monitored.size1_in('p_model')} values, p {n_p}")
    step = _Kernel(
        monitored,
        {pos["acc"]: "v", pos["d"]: "v", pos["t"]: "u", pos["p"]: "l", pos["p_model"]: "l", pos["k"]: "l",
         pos["dt"]: "c"},
        {pos["t"]: "t", pos["dt"]: "dt"},
        {pos["acc"]: "acc", pos["d"]: "d", pos["p"]: "p", pos["p_model"]: "pm", pos["k"]: "k"},
        {0: "nxt"},
    )
    lanes = ", ".join(f"const double* restrict acc_{g}, const double* restrict d_{g}, double* restrict nxt_{g}, "
                      f"const double* restrict cl_{g}" for g in range(GROUPS))
    step_args = ", ".join(f"acc[cur] + {WIDTH * g} * NACC, dd + {WIDTH * g} * ND, acc[1 - cur] + {WIDTH * g} * NACC, "
                          f"cl + {WIDTH * g} * N_CL" for g in range(GROUPS))
    body = step.load_invariants() + _lane_invariants_at_use(
        step.uniform + _lane_uniform_code(step) + _interleave(step.lane, GROUPS, _GROUPED_LANES), step.stored_lane())
    text = [
        f"/* The per-run kernel of {tag}: p, p_model, k per run (lane inputs); dt, t as above. */\n",
        _SAME,
        step.invariants_c(f"step_invariants_lanes_{tag}", "double dt"),
        f"/* the lane invariants (functions of p, p_model, k, dt) of one group of {WIDTH} runs */\n",
        step.lane_invariants_c(f"step_lane_invariants_{tag}",
                               "const double* restrict p, const double* restrict pm, const double* restrict k"),
        _lanes_agree_c(tag, step),
        f"/* one monitored RK4 step of {LANES} runs, each with its own lane invariants cl; same: lanes_agree_{tag} */\n"
        f"static inline void step_lanes_{tag}(const double* restrict c, int same, double t, {lanes}) {{\n  "
        + "\n  ".join(body) + "\n}\n",
        _LANES_DRIVER.replace("STEP_ARGS", step_args).replace("WIND_ARGS", _WIND_ARGS).replace("TAG", tag)
        .replace("N_CS", str(max(len(step.invariant), 1))).replace("N_CW", str(n_cw))
        .replace("N_CL", str(max(len(step.stored_lane()), 1))).replace("N_P", str(n_p)).replace("N_K", str(n_k)),
    ]
    return "\n".join(text)


def _lane_invariants_at_use(lines: list, stored: list) -> list:
    """The per-run step's ``lines`` with each lane invariant read from ``cl`` where it is used, not loaded into a
    variable at the top: ``l<n>_<g>`` becomes ``v_ld(cl_<g> + offset)``, and lane 0 of group 0, ``l<n>_0[0]``,
    ``cl_0[offset]``.

    The same values, so the same bits. Loaded at the top, the hundred lane invariants of each group live
    through the whole step, more than the registers hold, and are spilled to the stack and read back; read
    at the use, each load folds into its operation. Measured on one thread (128 runs a call, the median of
    nine alternating calls of each): the per-run kernel with equal rows at 0.92-0.93x the per-batch kernel's
    runs/s with the loads at the top, 1.01x with them at the uses.
    """
    offset = {v: WIDTH * j for j, v in enumerate(stored)}

    def read(m):
        v, g, lane0 = m.groups()
        if v not in offset:
            return m.group(0)
        return f"cl_{g}[{offset[v]}]" if lane0 else f"v_ld(cl_{g} + {offset[v]})"

    return [_LANE_INVARIANT.sub(read, line) for line in lines]


_LANE_INVARIANT = re.compile(r"\b(l\d+)_(\d+)\b(\[0\])?")


def _lane_uniform_code(step: _Kernel) -> list:
    """The per-run step's 'w' values (of t and the lane invariants: the reference trajectory): as scalars if ``same``.

    When every lane holds the same lane invariants that these values read (runs
    with equal gains, say), each value is equal in every lane, and the step
    computes it once, with the per-batch kernel's scalar code, then broadcasts
    it: the same operations on the same numbers as in every lane, hence the
    same bits, without the vector arithmetic of every lane group and with one
    libm call for all lanes (``v_same`` calls one a group). Otherwise the lane
    code, each group's values apart.
    """
    if not step.lane_uniform:
        return ["(void)same;"]
    declared = [f"V {', '.join(f'{v}_{g}' for g in range(GROUPS))};" for v, _, _ in step.lane_uniform]
    scalar = [f"const double {_scalar(v)} = {text};" for v, _, text in step.lane_uniform]
    broadcast = [" = ".join(f"{v}_{g}" for g in range(GROUPS)) + f" = V_B({_scalar(v)});"
                 for v, _, _ in step.lane_uniform]
    lanes = _interleave([f"{v} = {text};" for v, text, _ in step.lane_uniform], GROUPS, _GROUPED_LANES)
    return (declared + ["if (same) { /* every lane holds the same lane invariants these read */"]
            + [f"  {line}" for line in scalar + broadcast] + ["} else {"] + [f"  {line}" for line in lanes] + ["}"])


def _lanes_agree_c(tag: str, step: _Kernel) -> str:
    """C of ``lanes_agree_<tag>(cl)``: 1 if the lane groups' invariants ``cl`` that the 'w' values read hold the same
    bits in every lane of every group (then the step computes those values as scalars: _lane_uniform_code)."""
    stored = step.stored_lane()
    idx = sorted(stored.index(v) for v in step.uniform_lane_inputs)
    head = (f"/* 1 if every lane of the {GROUPS} groups' lane invariants cl holds the same bits of each one the\n"
            f"   reference's lane code reads (runs with equal gains): the step then computes it once, as scalars */\n"
            f"static int lanes_agree_{tag}(const double* restrict cl) {{\n")
    if not idx:
        return head + "  (void)cl;\n  return 1;\n}\n"
    return head + (
        f"  static const int idx[] = {{{', '.join(map(str, idx))}}};\n"
        f"  for (unsigned i = 0; i < sizeof idx / sizeof idx[0]; ++i)\n"
        f"    for (int g = 0; g < {GROUPS}; ++g)\n"
        f"      for (int l = 0; l < {WIDTH}; ++l)\n"
        f"        if (memcmp(cl + g * {WIDTH} * N_CL + {WIDTH} * idx[i] + l, cl + {WIDTH} * idx[i], sizeof(double)))\n"
        f"          return 0;\n"
        f"  return 1;\n}}\n").replace("N_CL", str(max(len(stored), 1)))


_SAME = r"""/* f of every lane by scalar libm; one call if the lanes hold the same bits (runs with equal parameters) */
static inline V v_same(double (*f)(double), V a) {
  const M m = (M)a;
  if (m[0] == m[1] && m[0] == m[2] && m[0] == m[3]) return V_B(f(a[0]));
  return v_lanes(f, a);
}
"""

#: the pieces of the drivers, per batch (_BATCH_LOOP) and per run (_LANES_LOOP): the runs of a group of LANES
#: (the last run padding the group), each lane's generator of the batch's run, and the wind sample from the uniform
#: numbers passed in or from the lane's generator
_RUNS_PADDED = """    long run[LANES];
    for (int l = 0; l < LANES; ++l) run[l] = r0 + l < runs ? r0 + l : runs - 1; /* pad with the last run */
"""
_RUNS_SEEDED = """    rng_pcg64 rng[LANES];
    for (int l = 0; l < LANES; ++l) /* pad with the last run */
      rng_run(&rng[l], seed, n_seed, first_run + (uint64_t)(r0 + l < runs ? r0 + l : runs - 1));
"""
_WIND_FROM_U = """      if (s % hold == 0) { /* a new wind sample (zero-order hold over `hold` steps) */
        const long j = s / hold;
        for (int g = 0; g < LANES / 4; ++g)
          for (int i = 0; i < ND; ++i)
            for (int l = 0; l < 4; ++l) uu[g * 4 * ND + 4 * i + l] = u[(run[4 * g + l] * samples + j) * ND + i];
        wind_TAG(cw, WIND_ARGS);
      }
"""
_WIND_DRAWN = """      if (s % hold == 0) { /* a new wind sample: the lane's next ND uniform numbers, in order */
        for (int i = 0; i < ND; ++i)
          for (int l = 0; l < LANES; ++l) uu[(l / 4) * 4 * ND + 4 * i + l % 4] = rng_double(&rng[l]);
        wind_TAG(cw, WIND_ARGS);
      }
"""
_BATCH_LOOP = r"""  for (long r0 = 0; r0 < runs; r0 += LANES) {
    double acc[2][LANES * NACC] __attribute__((aligned(32)));
    double uu[LANES * ND] __attribute__((aligned(32)));
    double dd[LANES * ND] __attribute__((aligned(32)));
RUN_SETUP    for (int g = 0; g < LANES / 4; ++g)
      for (int i = 0; i < NACC; ++i)
        for (int l = 0; l < 4; ++l) acc[0][g * 4 * NACC + 4 * i + l] = acc0[i];
    int cur = 0;
    for (long s = 0; s < steps; ++s) {
WIND_SAMPLE      step_TAG(cs, t[s], STEP_ARGS);
      cur = 1 - cur;
    }
    for (int l = 0; l < LANES && r0 + l < runs; ++l)
      for (int i = 0; i < NACC; ++i) out[(r0 + l) * NACC + i] = acc[cur][(l / 4) * 4 * NACC + 4 * i + l % 4];
  }
  return 0;
}
"""

_LANES_LOOP = r"""  for (long r0 = 0; r0 < runs; r0 += LANES) {
    double acc[2][LANES * NACC] __attribute__((aligned(32)));
    double uu[LANES * ND] __attribute__((aligned(32)));
    double dd[LANES * ND] __attribute__((aligned(32)));
    double pp[LANES * N_P] __attribute__((aligned(32)));
    double ppm[LANES * N_P] __attribute__((aligned(32)));
    double kk[LANES * N_K] __attribute__((aligned(32)));
    double cl[LANES * N_CL] __attribute__((aligned(32)));
RUN_SETUP    for (int g = 0; g < LANES / 4; ++g)
      for (int l = 0; l < 4; ++l) {
        const long r = run[4 * g + l];
        for (int i = 0; i < NACC; ++i) acc[0][g * 4 * NACC + 4 * i + l] = acc0[r * NACC + i];
        for (int i = 0; i < N_P; ++i) pp[g * 4 * N_P + 4 * i + l] = p[r * N_P + i];
        for (int i = 0; i < N_P; ++i) ppm[g * 4 * N_P + 4 * i + l] = pm[r * N_P + i];
        for (int i = 0; i < N_K; ++i) kk[g * 4 * N_K + 4 * i + l] = k[r * N_K + i];
      }
    for (int g = 0; g < LANES / 4; ++g)
      step_lane_invariants_TAG(cs, pp + g * 4 * N_P, ppm + g * 4 * N_P, kk + g * 4 * N_K, cl + g * 4 * N_CL);
    const int same = lanes_agree_TAG(cl);
    int cur = 0;
    for (long s = 0; s < steps; ++s) {
WIND_SAMPLE      step_lanes_TAG(cs, same, t[s], STEP_ARGS);
      cur = 1 - cur;
    }
    for (int l = 0; l < LANES && r0 + l < runs; ++l)
      for (int i = 0; i < NACC; ++i) out[(r0 + l) * NACC + i] = acc[cur][(l / 4) * 4 * NACC + 4 * i + l % 4];
  }
  return 0;
}
"""

#: the per-run drivers: the wind's uniform numbers passed in (pvtol_batch_lanes_TAG) or drawn by a generator per
#: lane (pvtol_batch_lanes_seeded_TAG); one loop (_LANES_LOOP), the two differing where the numbers come from
_LANES_DRIVER = r"""
/* Final accumulators of `runs` runs of `steps` monitored steps, each run with its own start and parameters.
   acc0 [runs][NACC]: initial accumulators; p, pm (p_model) [runs][N_P]; k [runs][N_K];
   t, u, hold, dt, scale, out: as for pvtol_batch_TAG. Returns 0, or 1 if hold < 1. */
PVTOL_EXPORT int pvtol_batch_lanes_TAG(long runs, long steps, long hold, const double* acc0, const double* t,
                                       const double* u, const double* p, const double* pm, const double* k,
                                       double dt, const double* scale, double* out) {
  if (hold < 1) return 1;
  const long samples = (steps + hold - 1) / hold;
  double cs[N_CS], cw[N_CW];
  step_invariants_lanes_TAG(dt, cs);
  wind_invariants_TAG(scale, cw);
""" + _LANES_LOOP.replace("RUN_SETUP", _RUNS_PADDED).replace("WIND_SAMPLE", _WIND_FROM_U) + r"""
/* pvtol_batch_lanes_TAG with the wind drawn inside: row r is run run_index[r] of a batch with seed S (seed
   [n_seed] as for pvtol_batch_seeded_TAG), its uniform numbers those pvtol_batch_seeded_TAG draws for that run.
   The other arguments as for pvtol_batch_lanes_TAG. Returns 0, 1 if hold < 1, 2 if n_seed < 1. */
PVTOL_EXPORT int pvtol_batch_lanes_seeded_TAG(long runs, const uint64_t* run_index, const uint32_t* seed,
                                              long n_seed, long steps, long hold, const double* acc0,
                                              const double* t, const double* p, const double* pm, const double* k,
                                              double dt, const double* scale, double* out) {
  if (hold < 1) return 1;
  if (n_seed < 1) return 2;
  double cs[N_CS], cw[N_CW];
  step_invariants_lanes_TAG(dt, cs);
  wind_invariants_TAG(scale, cw);
""" + _LANES_LOOP.replace("RUN_SETUP", "    rng_pcg64 rng[LANES];\n" + _RUNS_PADDED + (
    "    for (int l = 0; l < LANES; ++l) rng_run(&rng[l], seed, n_seed, run_index[run[l]]);\n")).replace(
    "WIND_SAMPLE", _WIND_DRAWN)


_WIND_ARGS = ", ".join(f"uu + {WIDTH * g} * ND, dd + {WIDTH * g} * ND" for g in range(GROUPS))
_STEP_ARGS = ", ".join(f"acc[cur] + {WIDTH * g} * NACC, dd + {WIDTH * g} * ND, acc[1 - cur] + {WIDTH * g} * NACC"
                       for g in range(GROUPS))


_DRIVER = r"""
/* Which elementary functions this build uses: "libmvec" or "libm". */
PVTOL_EXPORT const char* pvtol_math_TAG(void) { return PVTOL_MATH; }

/* Final accumulators of `runs` runs of `steps` monitored steps.
   acc0 [NACC]: initial accumulator (every run); t [steps]: step times;
   u [runs][samples][ND]: uniform numbers of the wind, one wind sample held over `hold`
   steps (samples = ceil(steps / hold)); p, pm (p_model), k, dt: as for the step;
   scale [ND]: wind scale; out [runs][NACC]. Returns 0, or 1 if hold < 1. */
PVTOL_EXPORT int pvtol_batch_TAG(long runs, long steps, long hold, const double* acc0, const double* t,
                                 const double* u, const double* p, const double* pm, const double* k,
                                 double dt, const double* scale, double* out) {
  if (hold < 1) return 1;
  const long samples = (steps + hold - 1) / hold;
  double cs[N_CS], cw[N_CW];
  step_invariants_TAG(p, pm, k, dt, cs);
  wind_invariants_TAG(scale, cw);
""" + _BATCH_LOOP.replace("RUN_SETUP", _RUNS_PADDED).replace("WIND_SAMPLE", _WIND_FROM_U) + "\n"

_SEEDED_DRIVER = r"""
/* pvtol_batch_TAG with the wind drawn inside: run r of the call is run first_run + r of a batch with seed S,
   whose uniform numbers are numpy.random.default_rng(SeedSequence(S, spawn_key=(first_run + r,))).random((samples,
   ND)), drawn in row order as the steps reach them (each lane has its own generator). seed [n_seed] (n_seed >= 1):
   S as uint32 words, least significant first (S = 0 is {0}). The other arguments as for pvtol_batch_TAG.
   Returns 0, 1 if hold < 1, 2 if n_seed < 1 or runs past 2^64 - 1. */
PVTOL_EXPORT int pvtol_batch_seeded_TAG(long runs, uint64_t first_run, const uint32_t* seed, long n_seed, long steps,
                                        long hold, const double* acc0, const double* t, const double* p,
                                        const double* pm, const double* k, double dt, const double* scale,
                                        double* out) {
  if (hold < 1) return 1;
  if (n_seed < 1 || (runs > 0 && first_run + (uint64_t)(runs - 1) < first_run)) return 2;
  double cs[N_CS], cw[N_CW];
  step_invariants_TAG(p, pm, k, dt, cs);
  wind_invariants_TAG(scale, cw);
""" + _BATCH_LOOP.replace("RUN_SETUP", _RUNS_SEEDED).replace("WIND_SAMPLE", _WIND_DRAWN) + r"""
/* The first `count` uniform numbers of run `run` of a batch with seed S (seed, n_seed as for
   pvtol_batch_seeded_TAG): the generator of its kernel alone, for tests. Returns 0, or 2 if n_seed < 1. */
PVTOL_EXPORT int pvtol_uniforms_TAG(const uint32_t* seed, long n_seed, uint64_t run, long count, double* out) {
  if (n_seed < 1) return 2;
  rng_pcg64 g;
  rng_run(&g, seed, n_seed, run);
  for (long i = 0; i < count; ++i) out[i] = rng_double(&g);
  return 0;
}
"""

_WIND_DRIVER = r"""
/* The wind of m = n ND values u [m] -> d [m] in row order, from the first value of a row: value j is component
   j % ND, so LANES values at a time are two vectors of wind_flat with the scale read as lane vectors of sp
   (sp[i] = scale[i % ND], its pattern repeating every SP_PERIOD values), no transposes. */
static void wind_values(const double* restrict cf, const double* restrict sp, long m, const double* restrict u,
                        double* restrict d) {
  long j = 0;
  for (; j + LANES <= m; j += LANES) {
    const double* s = sp + j % SP_PERIOD;
    wind_flat(cf, WIND_FLAT_ARGS);
  }
  if (j < m) { /* the last values, padded */
    double uu[LANES] __attribute__((aligned(32))), dd[LANES] __attribute__((aligned(32)));
    const double* s = sp + j % SP_PERIOD;
    for (long i = 0; i < LANES; ++i) uu[i] = j + i < m ? u[j + i] : 0.5;
    wind_flat(cf, WIND_PAD_ARGS);
    for (long i = 0; j + i < m; ++i) d[j + i] = dd[i];
  }
}

static void wind_scale_pattern(const double* restrict scale, double* restrict sp) {
  for (int i = 0; i < SP_PERIOD + LANES; ++i) sp[i] = scale[i % ND];
}

/* The wind map alone over n samples: u [n][ND] -> d [n][ND] (the operations of the kernels' wind, in the same
   order for each value: the same bits). u and d must not overlap. */
PVTOL_EXPORT int pvtol_wind_map(long n, const double* u, const double* scale, double* d) {
  double cf[N_CF], sp[SP_PERIOD + LANES];
  wind_invariants_flat(cf);
  wind_scale_pattern(scale, sp);
  wind_values(cf, sp, n * ND, u, d);
  return 0;
}

/* The first `count` uniform numbers of numpy.random.default_rng(seq) for a SeedSequence seq with
   seq.pool = pool [pool_size] (any entropy, spawn key and pool size). Returns 0, or 2 if pool_size < 1. */
PVTOL_EXPORT int pvtol_uniforms_pool(const uint32_t* pool, long pool_size, long count, double* out) {
  if (pool_size < 1) return 2;
  rng_pcg64 g;
  rng_seed(&g, pool, pool_size);
  rng_fill(&g, count, out);
  return 0;
}

/* pvtol_uniforms_run: as pvtol_uniforms_<controller> of the Monte Carlo kernels (the same code). */
PVTOL_EXPORT int pvtol_uniforms_run(const uint32_t* seed, long n_seed, uint64_t run, long count, double* out) {
  if (n_seed < 1) return 2;
  rng_pcg64 g;
  rng_run(&g, seed, n_seed, run);
  for (long i = 0; i < count; ++i) out[i] = rng_double(&g);
  return 0;
}

/* The uniform numbers of the parameter streams of runs first_run .. first_run + runs - 1 of a batch with seed S
   (seed [n_seed] as for pvtol_uniforms_run): out[r * n_words + j] = (w >> 11) * 2^-53 for w the uint64 word j of
   SeedSequence(S, spawn_key=(first_run + r, stream)).generate_state(n_words, numpy.uint64), as
   pvtol.distributions.draw_parameters draws a run's plant. Returns 0, or 2 if n_seed < 1, n_words < 0 or the
   runs go past 2^64 - 1. */
PVTOL_EXPORT int pvtol_stream_uniforms(const uint32_t* seed, long n_seed, uint64_t first_run, long runs,
                                       uint32_t stream, long n_words, double* out) {
  if (n_seed < 1 || n_words < 0 || (runs > 0 && first_run + (uint64_t)(runs - 1) < first_run)) return 2;
  for (long r = 0; r < runs; ++r) {
    const uint64_t run = first_run + (uint64_t)r;
    /* the spawn key's words: those of run (one, or two from 2^32 on), then the stream's */
    const uint32_t key[3] = {(uint32_t)run, run >> 32 ? (uint32_t)(run >> 32) : stream, stream};
    uint32_t pool[RNG_POOL], h = 0x8b51f9ddu; /* INIT_B */
    rng_entropy_pool(seed, n_seed, run >> 32 ? 3 : 2, key, pool);
    for (long j = 0; j < n_words; ++j) { /* uint32 pairs, little-endian */
      const uint32_t lo = rng_state_word(pool, RNG_POOL, 2 * j, &h);
      const uint64_t w = lo | (uint64_t)rng_state_word(pool, RNG_POOL, 2 * j + 1, &h) << 32;
      out[r * n_words + j] = (double)(int64_t)(w >> 11) * (1.0 / 9007199254740992.0);
    }
  }
  return 0;
}

/* The wind of n samples from the uniform numbers of the SeedSequence with this pool (pvtol_uniforms_pool,
   n x ND of them in row order): d [n][ND], as pvtol_wind_map of those numbers. Returns 0, or 2 if
   pool_size < 1. */
PVTOL_EXPORT int pvtol_wind_pool(const uint32_t* pool, long pool_size, long n, const double* scale, double* d) {
  if (pool_size < 1) return 2;
  rng_pcg64 g;
  rng_seed(&g, pool, pool_size);
  double cf[N_CF], sp[SP_PERIOD + LANES], u[WIND_BLOCK] __attribute__((aligned(32)));
  wind_invariants_flat(cf);
  wind_scale_pattern(scale, sp);
  /* the uniform numbers a block at a time (a whole number of rows and of scale periods), each mapped while in L1 */
  for (long j = 0, m = n * ND; j < m; j += WIND_BLOCK) {
    const long c = m - j < WIND_BLOCK ? m - j : WIND_BLOCK;
    rng_fill(&g, c, u);
    wind_values(cf, sp, c, u, d + j);
  }
  return 0;
}

/* pvtol_wind_pool of SeedSequence(S), S an integer >= 0 of n_seed 32-bit words (little end first, n_seed >= 1):
   the pool too is made here. Returns 0, or 2 if n_seed < 1. */
PVTOL_EXPORT int pvtol_wind_seed(const uint32_t* seed, long n_seed, long n, const double* scale, double* d) {
  if (n_seed < 1) return 2;
  uint32_t pool[RNG_POOL];
  rng_entropy_pool(seed, n_seed, 0, 0, pool);
  return pvtol_wind_pool(pool, RNG_POOL, n, scale, d);
}
"""


def _wind_kernel(wind: ca.Function) -> _Kernel:
    names = wind.name_in()
    return _Kernel(wind, {names.index("u"): "v", names.index("scale"): "c"},
                   {names.index("scale"): "scale[{}]"}, {names.index("u"): "u"}, {0: "d"})


def _wind_c(wmap: _Kernel, suffix: str) -> str:
    wl = ", ".join(f"const double* restrict u_{g}, double* restrict d_{g}" for g in range(GROUPS))
    return (wmap.invariants_c(f"wind_invariants_{suffix}", "const double* restrict scale")
            + f"/* the wind of {LANES} runs from their uniform numbers */\n"
            f"static inline void wind_{suffix}(const double* restrict c, {wl}) {{\n  "
            + "\n  ".join(wmap.load_invariants() + _interleave(wmap.lane, GROUPS)) + "\n}\n")


def _wind_one(wind: ca.Function) -> ca.Function:
    """One component of ``wind``: ``wind_one(u, s) -> d``, d = s w(u), the operations of each component of wind."""
    n = wind.size1_out(0)
    if wind.name_in() != ["u", "scale"] or wind.size1_in(0) != n or wind.size1_in(1) != n:
        raise ValueError(f"{wind.name()}: expected (u, scale) -> d of {n} components each")
    u, s = ca.SX.sym("u"), ca.SX.sym("s")
    d = wind(ca.repmat(u, n, 1), ca.repmat(s, n, 1))
    one = ca.Function("wind_one", [u, s], [d[0]], ["u", "s"], ["d"])
    for i in range(1, n):  # every component is the same function of (u_i, scale_i): one code serves them all
        if not ca.is_equal(d[i], d[0], 1000):
            raise ValueError(f"{wind.name()}: component {i} is not component 0's function of (u_{i}, scale_{i})")
    return one


def _wind_flat_c(wind: ca.Function) -> tuple:
    """C of ``wind_flat``: the lane code of one component on two vectors of values of any components (their
    scales as lane vectors), and of its constants; and the number of these."""
    flat = _Kernel(_wind_one(wind), {0: "v", 1: "v"}, {}, {0: "u", 1: "s"}, {0: "d"})
    wl = ", ".join(f"const double* restrict u_{g}, const double* restrict s_{g}, double* restrict d_{g}"
                   for g in range(GROUPS))
    return (flat.invariants_c("wind_invariants_flat", "")
            + f"/* the wind of {LANES} values of any components from their uniform numbers and scales */\n"
            f"static inline void wind_flat(const double* restrict c, {wl}) {{\n  "
            + "\n  ".join(flat.load_invariants() + _interleave(flat.lane, GROUPS, _GROUPED_FLAT)) + "\n}\n",
            max(len(flat.invariant), 1))


_GROUPED_FLAT = re.compile(r"\b(v\d+|d|u|s)\b")

#: values of the uniform numbers mapped at a time in pvtol_wind_pool (a multiple of the scale period)
WIND_BLOCK = 960


def render_wind(wind: ca.Function, header: str) -> str:
    """C source of the wind map alone, ``pvtol_wind_map(n, u, scale, d)``: the operations of the kernels' wind.

    The kernels map the ND components of LANES runs (lane-major); here the values of one run are in row
    order, so each LANES of them are mapped as they lie, by one component's code with the scales as lane
    vectors: the same operations on each value, in the same order, without transposes.
    """
    n_d = wind.size1_out(0)
    period = LANES * n_d  # a multiple of LANES and of ND: the scale pattern of every block of LANES values repeats
    if WIND_BLOCK % period:
        raise ValueError(f"WIND_BLOCK = {WIND_BLOCK} is not a multiple of the scale period {period}")
    flat_c, n_cf = _wind_flat_c(wind)
    args = ", ".join(f"u + j + {WIDTH * g}, s + {WIDTH * g}, d + j + {WIDTH * g}" for g in range(GROUPS))
    pad = ", ".join(f"uu + {WIDTH * g}, s + {WIDTH * g}, dd + {WIDTH * g}" for g in range(GROUPS))
    return "\n".join([
        header,
        f"/* {wind.name()} over many samples, {LANES} values at a time, with the operations of the Monte Carlo\n"
        "   kernels' wind (generated/batch_<controller>.c). Emitted by derive/emit_batch.py. */\n",
        _PRELUDE,
        _RNG,
        f"#define ND {n_d}\n#define LANES {LANES}\n#define SP_PERIOD {period}\n#define WIND_BLOCK {WIND_BLOCK}\n",
        flat_c,
        _WIND_DRIVER.replace("N_CF", str(n_cf)).replace("WIND_FLAT_ARGS", args).replace("WIND_PAD_ARGS", pad),
    ])
