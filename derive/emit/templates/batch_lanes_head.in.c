
/* Final accumulators of `runs` runs of `steps` monitored steps, each run with its own start and parameters.
   acc0 [runs][NACC]: initial accumulators; p, pm (p_model) [runs][${N_P}]; k [runs][${N_K}];
   t, u, hold, dt, scale, out: as for pvtol_batch_${TAG}. Returns 0, or 1 if hold < 1. */
PVTOL_EXPORT int pvtol_batch_lanes_${TAG}(long runs, long steps, long hold, const double* acc0, const double* t,
                                       const double* u, const double* p, const double* pm, const double* k,
                                       double dt, const double* scale, double* out) {
  if (hold < 1) return 1;
  const long samples = (steps + hold - 1) / hold;
  double cs[${N_CS}], cw[${N_CW}];
  step_invariants_lanes_${TAG}(dt, cs);
  wind_invariants_${TAG}(scale, cw);
