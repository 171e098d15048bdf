    rng_pcg64 rng[LANES];
${RUNS_PADDED}    for (int l = 0; l < LANES; ++l) rng_run(&rng[l], seed, n_seed, run_index[run[l]]);
