    rng_pcg64 rng[LANES];
    for (int l = 0; l < LANES; ++l) /* pad with the last run */
      rng_run(&rng[l], seed, n_seed, first_run + (uint64_t)(r0 + l < runs ? r0 + l : runs - 1));
