    long run[LANES];
    for (int l = 0; l < LANES; ++l) run[l] = r0 + l < runs ? r0 + l : runs - 1; /* pad with the last run */
