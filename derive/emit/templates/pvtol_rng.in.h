#ifndef PVTOL_RNG_H
#define PVTOL_RNG_H
/* numpy's default Generator, bit for bit (numpy 1.19 and later; checked against numpy by tests/test_seeds.py):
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
#define RNG_MULT RNG_U128(${MULT_HI}, ${MULT_LO}) /* PCG_DEFAULT_MULTIPLIER_128 */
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
/* The 64-bit output (XSL-RR) of a state just stepped to: PCG64's random_raw */
static inline uint64_t rng_raw(rng_u128 state) {
  const uint64_t hi = RNG_HI(state), x = hi ^ RNG_LO(state);
  const unsigned rot = (unsigned)(hi >> 58);
  return x >> rot | x << ((-rot) & 63);
}
/* The double of Generator.random() from a 64-bit output: (w >> 11) 2^-53 */
static inline double rng_double_of(uint64_t w) {
  /* below 2^53, so the signed conversion is exact (and cheaper than the unsigned one without AVX-512) */
  return (double)(int64_t)(w >> 11) * (1.0 / 9007199254740992.0);
}
/* The double of Generator.random() from a state just stepped to */
static inline double rng_output(rng_u128 state) { return rng_double_of(rng_raw(state)); }
/* Generator.random(): the next double in [0, 1) */
static inline double rng_double(rng_pcg64* g) {
  g->state = rng_muladd(g->state, RNG_MULT, g->inc);
  return rng_output(g->state);
}
/* RNG_MULT^4 and 1 + RNG_MULT + RNG_MULT^2 + RNG_MULT^3 (mod 2^128): four steps of the generator are one
   step state -> state RNG_MULT^4 + inc RNG_SUM4 (written by derive/emit/batch_kernels.py) */
#define RNG_MULT4 RNG_U128(${MULT4_HI}, ${MULT4_LO})
#define RNG_SUM4 RNG_U128(${SUM4_HI}, ${SUM4_LO})
/* random_raw(): the next 64-bit output */
static inline uint64_t rng_next_raw(rng_pcg64* g) {
  g->state = rng_muladd(g->state, RNG_MULT, g->inc);
  return rng_raw(g->state);
}
/* The 64-bit outputs of the next `count` draws of one generator, as `count` calls of rng_next_raw: four states
   a draw apart, each stepped four draws at a time, so that four independent multiplications overlap instead of
   one chain of them (a third of the time for a run's 9,000 numbers); the last ones singly. */
static void rng_fill_raw(rng_pcg64* g, long count, uint64_t* out) {
  long i = 0;
  if (count >= 8) {
    const rng_u128 inc4 = rng_muladd(g->inc, RNG_SUM4, RNG_U128(0, 0));
    rng_u128 s0 = rng_muladd(g->state, RNG_MULT, g->inc);
    rng_u128 s1 = rng_muladd(s0, RNG_MULT, g->inc), s2 = rng_muladd(s1, RNG_MULT, g->inc);
    rng_u128 s3 = rng_muladd(s2, RNG_MULT, g->inc);
    for (;;) { /* s0 .. s3: the states of draws i .. i + 3 */
      out[i] = rng_raw(s0);
      out[i + 1] = rng_raw(s1);
      out[i + 2] = rng_raw(s2);
      out[i + 3] = rng_raw(s3);
      i += 4;
      if (i + 4 > count) break;
      s0 = rng_muladd(s0, RNG_MULT4, inc4);
      s1 = rng_muladd(s1, RNG_MULT4, inc4);
      s2 = rng_muladd(s2, RNG_MULT4, inc4);
      s3 = rng_muladd(s3, RNG_MULT4, inc4);
    }
    g->state = s3; /* the state of draw i - 1: the next draw is draw i */
  }
  for (; i < count; ++i) out[i] = rng_next_raw(g);
}
/* The next `count` doubles of Generator.random(): rng_fill_raw's outputs, 64 at a time, as rng_output makes them */
static void rng_fill(rng_pcg64* g, long count, double* out) {
  uint64_t raw[64];
  for (long i = 0; i < count; i += 64) {
    const long n = count - i < 64 ? count - i : 64;
    rng_fill_raw(g, n, raw);
    for (long m = 0; m < n; ++m) out[i + m] = rng_double_of(raw[m]);
  }
}
static void rng_run(rng_pcg64* g, const uint32_t* s, long n_s, uint64_t run) {
  uint32_t pool[RNG_POOL];
  rng_run_pool(s, n_s, run, pool);
  rng_seed(g, pool, RNG_POOL);
}
#endif /* PVTOL_RNG_H */
