
/* Which elementary functions this build uses: "libmvec" or "libm". */
PVTOL_EXPORT const char* pvtol_math_${TAG}_sampled(void) { return PVTOL_MATH; }

/* PCG64 of SeedSequence(S, spawn_key=(run, *stream)) (S: s [n_s]): the spawn key's uint32 words are those of
   run (one, or two from 2^32 on), then stream [n_stream], the words of the further entries (numpy concatenates
   the words of the entries; pvtol.engines.seeds.seed_words of each) */
static void rng_run_stream(rng_pcg64* g, const uint32_t* s, long n_s, uint64_t run, const uint32_t* stream,
                           long n_stream) {
  uint32_t key[2 + STREAM_MAX], pool[RNG_POOL];
  long n = 0;
  key[n++] = (uint32_t)run;
  if (run >> 32) key[n++] = (uint32_t)(run >> 32);
  for (long i = 0; i < n_stream; ++i) key[n++] = stream[i];
  rng_entropy_pool(s, n_s, n, key, pool);
  rng_seed(g, pool, RNG_POOL);
}

/* Final accumulators of `runs` runs of `steps` monitored steps of the sampled-data loop, each run with its own
   start, plant, model and gains, its wind and its measurement noise drawn inside, the schedule made here.
   Row r is run run_index[r] of a batch with seed S (seed [n_seed], uint32 words, least significant first):
   - its wind: the uniform numbers of numpy.random.default_rng(SeedSequence(S, spawn_key=(run,))).random(
     (samples, NW)) in row order, one wind sample held over `hold` steps (as pvtol_batch_lanes_seeded_<c>);
   - its noise: at sample j (step j n_sample), if `noisy`, normals j NN .. j NN + NN - 1 of the ziggurat
     (pvtol_ziggurat.h) on the words of PCG64(SeedSequence(S, spawn_key=(run, *stream))) times the standard
     deviations std [NN]; zero otherwise and between the samples (stream [n_stream], 1 <= n_stream <=
     STREAM_MAX: the uint32 words of the further spawn-key entries); drawn NOISE_BLOCK samples at a time;
   - the schedule of step s (pvtol.core.implementation.step_inputs), j = s % n_sample, D = n_delay:
     sample = (j == 0); switch_before = (D == n_sample ? j == 0 && s > 0 : D > 0 && j == D);
     switch_after = (j == 0 && D == 0) || s == 0; first = (s == 0).
   acc0 [runs][NACC]: initial accumulators; t [steps]: step times; p, pm (p_model) [runs][${N_P}]; k [runs][${N_K}]:
   the gains, then the implementation's numbers q; scale [NW]: wind scale; out [runs][NACC].
   Returns 0, 1 if hold < 1, 2 if n_seed < 1 or n_stream is outside [1, STREAM_MAX], 3 if n_sample < 1 or
   n_delay is outside [0, n_sample]. */
PVTOL_EXPORT int pvtol_batch_sampled_${TAG}(long runs, const uint64_t* run_index, const uint32_t* seed, long n_seed,
                                         const uint32_t* stream, long n_stream, long steps, long hold,
                                         long n_sample, long n_delay, int noisy, const double* acc0,
                                         const double* t, const double* p, const double* pm, const double* k,
                                         double dt, const double* scale, const double* std, double* out) {
  if (hold < 1) return 1;
  if (n_seed < 1 || n_stream < 1 || n_stream > STREAM_MAX) return 2;
  if (n_sample < 1 || n_delay < 0 || n_delay > n_sample) return 3;
  double cs[${N_CS}], cw[${N_CW}];
  step_invariants_lanes_${TAG}_sampled(dt, cs);
  wind_invariants_${TAG}_sampled(scale, cw);
  for (long r0 = 0; r0 < runs; r0 += LANES) {
    double acc[2][LANES * NACC] __attribute__((aligned(32)));
    double uw[LANES * NW] __attribute__((aligned(32)));
    /* the noise of NOISE_BLOCK samples at a time: each lane's normals (zig_normals), times the std of their
       channels, lane-major as the rows of d hold them (a sample's NN rows of a group of 4 lanes at once) */
    double zb[NOISE_BLOCK * NN];
    double nb[NOISE_BLOCK][LANES * NN] __attribute__((aligned(32)));
    long block = NOISE_BLOCK; /* samples of nb used */
    double dd[LANES * ND] __attribute__((aligned(32)));
    double pp[LANES * ${N_P}] __attribute__((aligned(32)));
    double ppm[LANES * ${N_P}] __attribute__((aligned(32)));
    double kk[LANES * ${N_K}] __attribute__((aligned(32)));
    double cl[LANES * ${N_CL}] __attribute__((aligned(32)));
    double fl[ND] = {0}; /* the schedule: the same in every lane, read as scalars */
    static const double SCHEDULE_SAMPLE[ND] = {[ROW_SAMPLE] = 1, [ROW_SWITCH_AFTER] = 1};
    static const double SCHEDULE_BETWEEN[ND] = {0};
${RUNS_PADDED}    rng_pcg64 rng[LANES];
    zig_words noise_words[LANES];
    for (int l = 0; l < LANES; ++l) {
      rng_run(&rng[l], seed, n_seed, run_index[run[l]]);
      rng_run_stream(&noise_words[l].g, seed, n_seed, run_index[run[l]], stream, n_stream);
      zig_start(&noise_words[l]);
    }
    for (int g = 0; g < LANES / 4; ++g)
      for (int l = 0; l < 4; ++l) {
        const long r = run[4 * g + l];
        for (int i = 0; i < NACC; ++i) acc[0][g * 4 * NACC + 4 * i + l] = acc0[r * NACC + i];
        for (int i = 0; i < ${N_P}; ++i) pp[g * 4 * ${N_P} + 4 * i + l] = p[r * ${N_P} + i];
        for (int i = 0; i < ${N_P}; ++i) ppm[g * 4 * ${N_P} + 4 * i + l] = pm[r * ${N_P} + i];
        for (int i = 0; i < ${N_K}; ++i) kk[g * 4 * ${N_K} + 4 * i + l] = k[r * ${N_K} + i];
      }
    for (int g = 0; g < LANES / 4; ++g)
      step_lane_invariants_${TAG}_sampled(cs, pp + g * 4 * ${N_P}, ppm + g * 4 * ${N_P}, kk + g * 4 * ${N_K}, cl + g * 4 * ${N_CL});
    const int same = lanes_agree_${TAG}_sampled(cl);
    memset(dd, 0, sizeof dd);
    int cur = 0;
    long h = 0, j = 0; /* s % hold, s % n_sample */
    for (long s = 0; s < steps; ++s, h = h + 1 == hold ? 0 : h + 1, j = j + 1 == n_sample ? 0 : j + 1) {
      if (h == 0) { /* a new wind sample: the lane's next NW uniform numbers, in order */
        for (int i = 0; i < NW; ++i)
          for (int l = 0; l < LANES; ++l) uw[(l / 4) * 4 * NW + 4 * i + l % 4] = rng_double(&rng[l]);
        wind_${TAG}_sampled(cw, ${WIND_ARGS});
      }
      fl[ROW_SAMPLE] = j == 0;
      fl[ROW_SWITCH_BEFORE] = n_delay == n_sample ? j == 0 && s > 0 : n_delay > 0 && j == n_delay;
      fl[ROW_SWITCH_AFTER] = (j == 0 && n_delay == 0) || s == 0;
      fl[ROW_FIRST] = s == 0;
      if (noisy && j == 0) { /* a sample: the lane's next NN normals of its stream, in order */
        if (block == NOISE_BLOCK) { /* the next NOISE_BLOCK samples' (past the run's end: drawn, never used) */
          for (int l = 0; l < LANES; ++l) {
            zig_normals(&noise_words[l], NOISE_BLOCK * NN, zb);
            for (long b = 0; b < NOISE_BLOCK; ++b)
              for (int i = 0; i < NN; ++i) nb[b][(l / 4) * 4 * NN + 4 * i + l % 4] = zb[b * NN + i] * std[i];
          }
          block = 0;
        }
        for (int g = 0; g < LANES / 4; ++g)
          memcpy(dd + g * 4 * ND + 4 * ROW_NOISE, nb[block] + g * 4 * NN, 4 * NN * sizeof(double));
        ++block;
      } else if (noisy && j == 1) { /* no noise between the samples */
        for (int g = 0; g < LANES / 4; ++g)
          for (int i = 0; i < NN; ++i)
            for (int l = 0; l < 4; ++l) dd[g * 4 * ND + 4 * (ROW_NOISE + i) + l] = 0.0;
      }
      /* the two schedules of most steps as constants (a sample acting at once; a step between the samples),
         each call a copy of the step with its flags folded in; the other steps (the first, the switches of a
         delay) with the flags of fl */
      if (s > 0 && j == 0 && n_delay == 0) step_${TAG}_sampled(cs, same, t[s], SCHEDULE_SAMPLE, ${STEP_ARGS});
      else if (s > 0 && j != 0 && j != n_delay) step_${TAG}_sampled(cs, same, t[s], SCHEDULE_BETWEEN, ${STEP_ARGS});
      else step_${TAG}_sampled(cs, same, t[s], fl, ${STEP_ARGS});
      cur = 1 - cur;
    }
    for (int l = 0; l < LANES && r0 + l < runs; ++l)
      for (int i = 0; i < NACC; ++i) out[(r0 + l) * NACC + i] = acc[cur][(l / 4) * 4 * NACC + 4 * i + l % 4];
  }
  return 0;
}
