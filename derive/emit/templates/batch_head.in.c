
/* Which elementary functions this build uses: "libmvec" or "libm". */
PVTOL_EXPORT const char* pvtol_math_${TAG}(void) { return PVTOL_MATH; }

/* Final accumulators of `runs` runs of `steps` monitored steps.
   acc0 [NACC]: initial accumulator (every run); t [steps]: step times;
   u [runs][samples][ND]: uniform numbers of the wind, one wind sample held over `hold`
   steps (samples = ceil(steps / hold)); p, pm (p_model), k, dt: as for the step;
   scale [ND]: wind scale; out [runs][NACC]. Returns 0, or 1 if hold < 1. */
PVTOL_EXPORT int pvtol_batch_${TAG}(long runs, long steps, long hold, const double* acc0, const double* t,
                                 const double* u, const double* p, const double* pm, const double* k,
                                 double dt, const double* scale, double* out) {
  if (hold < 1) return 1;
  const long samples = (steps + hold - 1) / hold;
  double cs[${N_CS}], cw[${N_CW}];
  step_invariants_${TAG}(p, pm, k, dt, cs);
  wind_invariants_${TAG}(scale, cw);
