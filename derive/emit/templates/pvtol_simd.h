#ifndef PVTOL_SIMD_H
#define PVTOL_SIMD_H
#include <math.h>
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
/* whether some lane of a is nonzero (as v_and reads a condition: a != 0) */
static inline int v_any(V a) {
  const M m = a != 0;
  return (m[0] | m[1] | m[2] | m[3]) != 0;
}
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
/* glibc's vector math (libmvec, AVX2 variants, within 4 ulp; link with -lmvec) */
#define PVTOL_MATH "libmvec"
#define PVTOL_MATH_LIBMVEC
__m256d _ZGVdN4v_sin(__m256d);
__m256d _ZGVdN4v_cos(__m256d);
__m256d _ZGVdN4v_atan(__m256d);
__m256d _ZGVdN4v_exp(__m256d);
__m256d _ZGVdN4v_log(__m256d);
static inline V v_sin(V a) { return (V)_ZGVdN4v_sin((__m256d)a); }
static inline V v_cos(V a) { return (V)_ZGVdN4v_cos((__m256d)a); }
static inline V v_atan(V a) { return (V)_ZGVdN4v_atan((__m256d)a); }
static inline V v_exp(V a) { return (V)_ZGVdN4v_exp((__m256d)a); }
static inline V v_log(V a) { return (V)_ZGVdN4v_log((__m256d)a); }
#else
/* exact mode: every lane calls the scalar libm function, as the one-run code does */
#define PVTOL_MATH "libm"
static inline V v_sin(V a) { return v_lanes(sin, a); }
static inline V v_cos(V a) { return v_lanes(cos, a); }
static inline V v_atan(V a) { return v_lanes(atan, a); }
static inline V v_exp(V a) { return v_lanes(exp, a); }
static inline V v_log(V a) { return v_lanes(log, a); }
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
#endif /* PVTOL_SIMD_H */
