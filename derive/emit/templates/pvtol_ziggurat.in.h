#ifndef PVTOL_ZIGGURAT_H
#define PVTOL_ZIGGURAT_H
/* Standard normal numbers by the ziggurat method (Marsaglia and Tsang 2000), 256 boxes, from a PCG64 stream read
   as 32-bit words (of each output its low half, then its high half): the measurement noise of the sampled
   loop. The algorithm and its tables are derived in derive/control/sensor_noise.py; pvtol/core/ziggurat.py
   is its reference (bit for bit: IEEE arithmetic in the same order, libm's exp and log on the rare slow path,
   in every build). */
#include <math.h>
#include <stdint.h>
#include "pvtol_rng.h"
${ZIG_TABLES}/* The 32-bit words of one generator, in order: ZIG_BUF outputs drawn at a time (rng_fill_raw) */
#define ZIG_BUF 64
typedef struct {
  rng_pcg64 g;
  uint64_t buf[ZIG_BUF];
  int pos; /* the next word: half pos % 2 of buf[pos / 2]; 2 ZIG_BUF: buf used up */
} zig_words;
static inline void zig_start(zig_words* w) { w->pos = 2 * ZIG_BUF; }
static inline uint32_t zig_word(zig_words* w) {
  if (w->pos == 2 * ZIG_BUF) {
    rng_fill_raw(&w->g, ZIG_BUF, w->buf);
    w->pos = 0;
  }
  const uint64_t b = w->buf[w->pos >> 1];
  return (w->pos++ & 1) ? (uint32_t)(b >> 32) : (uint32_t)b;
}
/* U(u) = (u + 1/2) 2^-32 of the next word: in (0, 1), exactly */
static inline double zig_uniform(zig_words* w) { return ((double)zig_word(w) + 0.5) * 0x1p-32; }
/* The signed integer j of a word: its top ZIG_J_BITS + 1 bits (above the box index), as int32 shifted
   arithmetically */
static inline int32_t zig_j(uint32_t u) { return (int32_t)u >> (31 - ZIG_J_BITS); }
/* The normal of a word u outside its box's sure part (x = j W_i): the tail or the wedge, then fresh words */
static __attribute__((noinline)) double zig_slow(zig_words* w, uint32_t u, double x) {
  for (;;) {
    const uint32_t i = u & (ZIG_BOXES - 1);
    if (i == 0) { /* beyond R: Marsaglia's tail */
      double a, b;
      do {
        a = -log(zig_uniform(w)) / ZIG_R;
        b = -log(zig_uniform(w));
      } while (b + b < a * a);
      return zig_j(u) < 0 ? -(ZIG_R + a) : ZIG_R + a;
    }
    if (ZIG_F[i] + zig_uniform(w) * (ZIG_F[i + 1] - ZIG_F[i]) < exp(-0.5 * x * x)) return x; /* the wedge */
    u = zig_word(w);
    const int32_t j = zig_j(u);
    x = (double)j * ZIG_W[u & (ZIG_BOXES - 1)];
    if ((uint32_t)(j < 0 ? -j : j) < ZIG_K[u & (ZIG_BOXES - 1)]) return x;
  }
}
/* The next `count` normals of w's stream, in order */
static void zig_normals(zig_words* w, long count, double* out) {
  for (long n = 0; n < count; ++n) {
    const uint32_t u = zig_word(w), i = u & (ZIG_BOXES - 1);
    const int32_t j = zig_j(u);
    const double x = (double)j * ZIG_W[i];
    out[n] = __builtin_expect((uint32_t)(j < 0 ? -j : j) < ZIG_K[i], 1) ? x : zig_slow(w, u, x);
  }
}
#endif /* PVTOL_ZIGGURAT_H */
