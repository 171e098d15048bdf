
/* pvtol_batch_lanes_${TAG} with the wind drawn inside: row r is run run_index[r] of a batch with seed S (seed
   [n_seed] as for pvtol_batch_seeded_${TAG}), its uniform numbers those pvtol_batch_seeded_${TAG} draws for that run.
   The other arguments as for pvtol_batch_lanes_${TAG}. Returns 0, 1 if hold < 1, 2 if n_seed < 1. */
PVTOL_EXPORT int pvtol_batch_lanes_seeded_${TAG}(long runs, const uint64_t* run_index, const uint32_t* seed,
                                              long n_seed, long steps, long hold, const double* acc0,
                                              const double* t, const double* p, const double* pm, const double* k,
                                              double dt, const double* scale, double* out) {
  if (hold < 1) return 1;
  if (n_seed < 1) return 2;
  double cs[${N_CS}], cw[${N_CW}];
  step_invariants_lanes_${TAG}(dt, cs);
  wind_invariants_${TAG}(scale, cw);
