/* Call one generated RK4 function of generated/rk4_<controller>.c many times.
 * Used by bench/bench.py to time the compiled step without Python and to
 * count its instructions under valgrind --tool=callgrind.
 * Build: cc -O2 -fno-math-errno -DSTEP=rk4_step_adrc step_harness.c ../generated/rk4_adrc.c -lm
 * Run:   ./a.out REPEATS < inputs   (inputs: the step's input vectors as whitespace-separated numbers)
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef long long int casadi_int;
#define CAT(a, b) a##b
#define XCAT(a, b) CAT(a, b)
int STEP(const double** arg, double** res, casadi_int* iw, double* w, int mem);
int XCAT(STEP, _work)(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w);
const casadi_int* XCAT(STEP, _sparsity_in)(casadi_int i);
casadi_int XCAT(STEP, _n_in)(void);

static casadi_int nnz(const casadi_int* sp) { return sp[1] == 1 ? sp[0] : sp[0] * sp[1]; }

int main(int argc, char** argv) {
    long repeats = argc > 1 ? atol(argv[1]) : 1000;
    casadi_int n_in = XCAT(STEP, _n_in)();
    casadi_int na, nr, niw, nw;
    XCAT(STEP, _work)(&na, &nr, &niw, &nw);
    const double** arg = calloc(na + n_in, sizeof(double*));
    double** res = calloc(nr + 1, sizeof(double*));
    casadi_int* iw = calloc(niw + 1, sizeof(casadi_int));
    double* w = calloc(nw + 1, sizeof(double));
    double* in[16];
    casadi_int size0 = 0;
    for (casadi_int i = 0; i < n_in; ++i) {
        casadi_int n = nnz(XCAT(STEP, _sparsity_in)(i));
        if (i == 0) size0 = n;
        in[i] = calloc(n, sizeof(double));
        for (casadi_int j = 0; j < n; ++j)
            if (scanf("%lf", &in[i][j]) != 1) { fprintf(stderr, "short input\n"); return 2; }
        arg[i] = in[i];
    }
    double* out = calloc(size0, sizeof(double));
    res[0] = out;
    struct timespec a, b;
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (long r = 0; r < repeats; ++r) {
        if (STEP(arg, res, iw, w, 0)) return 1;
        memcpy(in[0], out, size0 * sizeof(double)); /* march on: the output is the next input */
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    double ns = (b.tv_sec - a.tv_sec) * 1e9 + (b.tv_nsec - a.tv_nsec);
    printf("%.6f %.17g\n", ns / repeats / 1000.0, out[3]);
    return 0;
}
