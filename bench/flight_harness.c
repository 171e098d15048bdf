/* Drive the exported controller (pvtol export) over recorded measurements, without Python.
 * Used by bench/flight.py: `time` for make bench's time per step, `replay` for the software-in-the-loop
 * comparison on another architecture (make flight-cross, tests/test_flight_code.py).
 * Build: cc -std=c99 -O2 -ffp-contract=off -DPVTOL_HEADER='"pvtol_adrc.h"' -DPVTOL_PREFIX=pvtol_adrc_ \
 *          -DPVTOL_NZ=4 flight_harness.c pvtol_adrc.c -lm
 * Input (stdin): the number of samples, then per sample t and the N_Z measurements (C99 hex floats or decimals)
 *   of a closed-loop run from its first sample (t = 0).
 * ./a.out time PASSES: PASSES passes over the samples, each from init (not timed) and timed as a whole with
 *   clock_gettime; prints the median and the least ns per step over the passes, a checksum of the outputs and
 *   sizeof of the state, the controller, the parameters and the output structs (bytes).
 * ./a.out replay: one pass; per sample one line of u[0], u[1], the observer state after the step and the
 *   signals, as hex floats (%a): the exact bits, to compare with another machine's. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include PVTOL_HEADER

#define CAT(a, b) a##b
#define XCAT(a, b) CAT(a, b)
#define F(name) XCAT(PVTOL_PREFIX, name)

typedef F(real) real;

static int cmp(const void *a, const void *b) {
  const double x = *(const double *)a, y = *(const double *)b;
  return x < y ? -1 : x > y;
}

int main(int argc, char **argv) {
  F(controller) ctl;
  F(output) out;
  const F(params) *params = &F(default_params);
  long n, j, i;
  real *t, *z;
  if (argc < 2 || scanf("%ld", &n) != 1 || n < 1) {
    fprintf(stderr, "usage: %s time PASSES | replay, samples on stdin\n", argv[0]);
    return 2;
  }
  t = malloc(sizeof(real) * (size_t)n);
  z = malloc(sizeof(real) * (size_t)n * PVTOL_NZ);
  for (j = 0; j < n; ++j) {
    char buf[64];
    if (scanf("%63s", buf) != 1) return 2;
    t[j] = (real)strtod(buf, NULL);
    for (i = 0; i < PVTOL_NZ; ++i) {
      if (scanf("%63s", buf) != 1) return 2;
      z[j * PVTOL_NZ + i] = (real)strtod(buf, NULL);
    }
  }
  if (strcmp(argv[1], "replay") == 0) {
    if (F(init)(&ctl, params) != 0) return 3;
    for (j = 0; j < n; ++j) {
      F(step)(&ctl, t[j], z + j * PVTOL_NZ, &out);
      printf("%a %a", (double)out.u[0], (double)out.u[1]);
      for (i = 0; i < (long)(sizeof ctl.state.xo / sizeof ctl.state.xo[0]); ++i) printf(" %a", (double)ctl.state.xo[i]);
      for (i = 0; i < (long)(sizeof out.signals / sizeof out.signals[0]); ++i) printf(" %a", (double)out.signals[i]);
      printf("\n");
    }
    return 0;
  }
  if (strcmp(argv[1], "time") == 0 && argc > 2) {
    const long passes = atol(argv[2]);
    double *ns = malloc(sizeof(double) * (size_t)(passes > 0 ? passes : 1)), check = 0;
    long p;
    for (p = 0; p < passes; ++p) {
      struct timespec a, b;
      if (F(init)(&ctl, params) != 0) return 3;
      clock_gettime(CLOCK_MONOTONIC, &a);
      for (j = 0; j < n; ++j) F(step)(&ctl, t[j], z + j * PVTOL_NZ, &out);
      clock_gettime(CLOCK_MONOTONIC, &b);
      ns[p] = ((double)(b.tv_sec - a.tv_sec) * 1e9 + (double)(b.tv_nsec - a.tv_nsec)) / (double)n;
      check += (double)out.u[0] + (double)out.u[1];
    }
    qsort(ns, (size_t)passes, sizeof(double), cmp);
    printf("%.3f %.3f %.17g %lu %lu %lu %lu\n", ns[passes / 2], ns[0], check, (unsigned long)sizeof(F(state)),
           (unsigned long)sizeof(F(controller)), (unsigned long)sizeof(F(params)), (unsigned long)sizeof(F(output)));
    return 0;
  }
  fprintf(stderr, "usage: %s time PASSES | replay\n", argv[0]);
  return 2;
}
