
/* The wind of m = n ND values u [m] -> d [m] in row order, from the first value of a row: value j is component
   j % ND, so LANES values at a time are two vectors of wind_flat with the scale read as lane vectors of sp
   (sp[i] = scale[i % ND], its pattern repeating every SP_PERIOD values), no transposes. */
static void wind_values(const double* restrict cf, const double* restrict sp, long m, const double* restrict u,
                        double* restrict d) {
  long j = 0;
  for (; j + LANES <= m; j += LANES) {
    const double* s = sp + j % SP_PERIOD;
    wind_flat(cf, ${WIND_FLAT_ARGS});
  }
  if (j < m) { /* the last values, padded */
    double uu[LANES] __attribute__((aligned(32))), dd[LANES] __attribute__((aligned(32)));
    const double* s = sp + j % SP_PERIOD;
    for (long i = 0; i < LANES; ++i) uu[i] = j + i < m ? u[j + i] : 0.5;
    wind_flat(cf, ${WIND_PAD_ARGS});
    for (long i = 0; j + i < m; ++i) d[j + i] = dd[i];
  }
}

static void wind_scale_pattern(const double* restrict scale, double* restrict sp) {
  for (int i = 0; i < SP_PERIOD + LANES; ++i) sp[i] = scale[i % ND];
}

/* The wind map alone over n samples: u [n][ND] -> d [n][ND] (the operations of the kernels' wind, in the same
   order for each value: the same bits). u and d must not overlap. */
PVTOL_EXPORT int pvtol_wind_map(long n, const double* u, const double* scale, double* d) {
  double cf[${N_CF}], sp[SP_PERIOD + LANES];
  wind_invariants_flat(cf);
  wind_scale_pattern(scale, sp);
  wind_values(cf, sp, n * ND, u, d);
  return 0;
}

/* The first `count` uniform numbers of numpy.random.default_rng(seq) for a SeedSequence seq with
   seq.pool = pool [pool_size] (any entropy, spawn key and pool size). Returns 0, or 2 if pool_size < 1. */
PVTOL_EXPORT int pvtol_uniforms_pool(const uint32_t* pool, long pool_size, long count, double* out) {
  if (pool_size < 1) return 2;
  rng_pcg64 g;
  rng_seed(&g, pool, pool_size);
  rng_fill(&g, count, out);
  return 0;
}

/* The first `count` standard normals of the ziggurat (pvtol_ziggurat.h) on the words of PCG64 of the
   SeedSequence with this pool (pool [pool_size], any entropy and spawn key), in order: the measurement noise of
   the sampled kernels, whose noise stream is such a SeedSequence. Returns 0, or 2 if pool_size < 1. */
PVTOL_EXPORT int pvtol_normals_pool(const uint32_t* pool, long pool_size, long count, double* out) {
  if (pool_size < 1) return 2;
  zig_words w;
  rng_seed(&w.g, pool, pool_size);
  zig_start(&w);
  zig_normals(&w, count, out);
  return 0;
}

/* pvtol_uniforms_run: as pvtol_uniforms_<controller> of the Monte Carlo kernels (the same code). */
PVTOL_EXPORT int pvtol_uniforms_run(const uint32_t* seed, long n_seed, uint64_t run, long count, double* out) {
  if (n_seed < 1) return 2;
  rng_pcg64 g;
  rng_run(&g, seed, n_seed, run);
  for (long i = 0; i < count; ++i) out[i] = rng_double(&g);
  return 0;
}

/* The uniform numbers of the parameter streams of runs first_run .. first_run + runs - 1 of a batch with seed S
   (seed [n_seed] as for pvtol_uniforms_run): out[r * n_words + j] = (w >> 11) * 2^-53 for w the uint64 word j of
   SeedSequence(S, spawn_key=(first_run + r, stream)).generate_state(n_words, numpy.uint64), as
   pvtol.studies.distributions.draw_parameters draws a run's plant. Returns 0, or 2 if n_seed < 1, n_words < 0 or the
   runs go past 2^64 - 1. */
PVTOL_EXPORT int pvtol_stream_uniforms(const uint32_t* seed, long n_seed, uint64_t first_run, long runs,
                                       uint32_t stream, long n_words, double* out) {
  if (n_seed < 1 || n_words < 0 || (runs > 0 && first_run + (uint64_t)(runs - 1) < first_run)) return 2;
  for (long r = 0; r < runs; ++r) {
    const uint64_t run = first_run + (uint64_t)r;
    /* the spawn key's words: those of run (one, or two from 2^32 on), then the stream's */
    const uint32_t key[3] = {(uint32_t)run, run >> 32 ? (uint32_t)(run >> 32) : stream, stream};
    uint32_t pool[RNG_POOL], h = 0x8b51f9ddu; /* INIT_B */
    rng_entropy_pool(seed, n_seed, run >> 32 ? 3 : 2, key, pool);
    for (long j = 0; j < n_words; ++j) { /* uint32 pairs, little-endian */
      const uint32_t lo = rng_state_word(pool, RNG_POOL, 2 * j, &h);
      const uint64_t w = lo | (uint64_t)rng_state_word(pool, RNG_POOL, 2 * j + 1, &h) << 32;
      out[r * n_words + j] = (double)(int64_t)(w >> 11) * (1.0 / 9007199254740992.0);
    }
  }
  return 0;
}

/* The wind of n samples from the uniform numbers of the SeedSequence with this pool (pvtol_uniforms_pool,
   n x ND of them in row order): d [n][ND], as pvtol_wind_map of those numbers. Returns 0, or 2 if
   pool_size < 1. */
PVTOL_EXPORT int pvtol_wind_pool(const uint32_t* pool, long pool_size, long n, const double* scale, double* d) {
  if (pool_size < 1) return 2;
  rng_pcg64 g;
  rng_seed(&g, pool, pool_size);
  double cf[${N_CF}], sp[SP_PERIOD + LANES], u[WIND_BLOCK] __attribute__((aligned(32)));
  wind_invariants_flat(cf);
  wind_scale_pattern(scale, sp);
  /* the uniform numbers a block at a time (a whole number of rows and of scale periods), each mapped while in L1 */
  for (long j = 0, m = n * ND; j < m; j += WIND_BLOCK) {
    const long c = m - j < WIND_BLOCK ? m - j : WIND_BLOCK;
    rng_fill(&g, c, u);
    wind_values(cf, sp, c, u, d + j);
  }
  return 0;
}

/* pvtol_wind_pool of SeedSequence(S), S an integer >= 0 of n_seed 32-bit words (little end first, n_seed >= 1):
   the pool too is made here. Returns 0, or 2 if n_seed < 1. */
PVTOL_EXPORT int pvtol_wind_seed(const uint32_t* seed, long n_seed, long n, const double* scale, double* d) {
  if (n_seed < 1) return 2;
  uint32_t pool[RNG_POOL];
  rng_entropy_pool(seed, n_seed, 0, 0, pool);
  return pvtol_wind_pool(pool, RNG_POOL, n, scale, d);
}
