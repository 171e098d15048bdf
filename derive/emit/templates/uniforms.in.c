
/* The first `count` uniform numbers of run `run` of a batch with seed S (seed, n_seed as for
   pvtol_batch_seeded_${TAG}): the generator of its kernel alone, for tests. Returns 0, or 2 if n_seed < 1. */
PVTOL_EXPORT int pvtol_uniforms_${TAG}(const uint32_t* seed, long n_seed, uint64_t run, long count, double* out) {
  if (n_seed < 1) return 2;
  rng_pcg64 g;
  rng_run(&g, seed, n_seed, run);
  for (long i = 0; i < count; ++i) out[i] = rng_double(&g);
  return 0;
}
