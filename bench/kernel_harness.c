/* Call one Monte Carlo kernel of generated/batch_<controller>.c without Python.
 * Used by bench/bench.py to time the kernel per run and step and to count its
 * instructions under valgrind --tool=callgrind.
 * Build: cc <CFLAGS> -DPVTOL_FAST_MATH -DKERNEL=pvtol_batch_adrc kernel_harness.c ../generated/batch_adrc.c -lmvec -lm
 * Run:   ./a.out RUNS STEPS N_ACC N_P N_K < inputs   (inputs: acc0, p, k, dt, scale as numbers)
 * The uniform numbers come from a fixed linear congruential sequence.
 * With -DSEEDED=pvtol_batch_seeded_adrc instead, the kernel draws each run's numbers itself (seed 3, as
 * pvtol.montecarlo's driver does): the whole of a Monte Carlo run, without Python.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#ifdef SEEDED
int SEEDED(long runs, uint64_t first_run, const uint32_t* seed, long n_seed, long steps, long hold, const double* acc0,
           const double* t, const double* p, const double* pm, const double* k, double dt, const double* scale,
           double* out);
#else
int KERNEL(long runs, long steps, long hold, const double* acc0, const double* t, const double* u, const double* p,
           const double* pm, const double* k, double dt, const double* scale, double* out);
#endif

static int read(double* x, long n) {
    for (long i = 0; i < n; ++i)
        if (scanf("%lf", &x[i]) != 1) return 0;
    return 1;
}

int main(int argc, char** argv) {
    if (argc != 6) { fprintf(stderr, "usage: %s RUNS STEPS N_ACC N_P N_K < inputs\n", argv[0]); return 2; }
    long runs = atol(argv[1]), steps = atol(argv[2]), n_acc = atol(argv[3]), n_p = atol(argv[4]), n_k = atol(argv[5]);
    double *acc0 = malloc(n_acc * sizeof(double)), *p = malloc(n_p * sizeof(double)), *k = malloc(n_k * sizeof(double));
    double dt, scale[3];
    if (!read(acc0, n_acc) || !read(p, n_p) || !read(k, n_k) || !read(&dt, 1) || !read(scale, 3)) {
        fprintf(stderr, "short input\n");
        return 2;
    }
    double* t = malloc(steps * sizeof(double));
    double* out = malloc(runs * n_acc * sizeof(double));
    for (long i = 0; i < steps; ++i) t[i] = dt * i;
    struct timespec a, b;
#ifdef SEEDED
    const uint32_t seed[1] = {3};
    clock_gettime(CLOCK_MONOTONIC, &a);
    if (SEEDED(runs, 0, seed, 1, steps, 1, acc0, t, p, p, k, dt, scale, out)) return 1; /* p_model = p */
#else
    double* u = malloc(runs * steps * 3 * sizeof(double));
    unsigned long long s = 12345;
    for (long i = 0; i < runs * steps * 3; ++i) {
        s = s * 6364136223846793005ULL + 1442695040888963407ULL;
        u[i] = (s >> 11) * 0x1.0p-53;
    }
    clock_gettime(CLOCK_MONOTONIC, &a);
    if (KERNEL(runs, steps, 1, acc0, t, u, p, p, k, dt, scale, out)) return 1; /* a wind sample every step; p_model = p */
#endif
    clock_gettime(CLOCK_MONOTONIC, &b);
    double ns = (b.tv_sec - a.tv_sec) * 1e9 + (b.tv_nsec - a.tv_nsec);
    printf("%.6f %.17g\n", ns / (runs * steps) / 1000.0, out[n_acc - 1]);
    return 0;
}
