
/* pvtol_batch_${TAG} with the wind drawn inside: run r of the call is run first_run + r of a batch with seed S,
   whose uniform numbers are numpy.random.default_rng(SeedSequence(S, spawn_key=(first_run + r,))).random((samples,
   ND)), drawn in row order as the steps reach them (each lane has its own generator). seed [n_seed] (n_seed >= 1):
   S as uint32 words, least significant first (S = 0 is {0}). The other arguments as for pvtol_batch_${TAG}.
   Returns 0, 1 if hold < 1, 2 if n_seed < 1 or runs past 2^64 - 1. */
PVTOL_EXPORT int pvtol_batch_seeded_${TAG}(long runs, uint64_t first_run, const uint32_t* seed, long n_seed, long steps,
                                        long hold, const double* acc0, const double* t, const double* p,
                                        const double* pm, const double* k, double dt, const double* scale,
                                        double* out) {
  if (hold < 1) return 1;
  if (n_seed < 1 || (runs > 0 && first_run + (uint64_t)(runs - 1) < first_run)) return 2;
  double cs[${N_CS}], cw[${N_CW}];
  step_invariants_${TAG}(p, pm, k, dt, cs);
  wind_invariants_${TAG}(scale, cw);
