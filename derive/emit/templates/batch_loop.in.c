  for (long r0 = 0; r0 < runs; r0 += LANES) {
    double acc[2][LANES * NACC] __attribute__((aligned(32)));
    double uu[LANES * ND] __attribute__((aligned(32)));
    double dd[LANES * ND] __attribute__((aligned(32)));
${RUN_SETUP}    for (int g = 0; g < LANES / 4; ++g)
      for (int i = 0; i < NACC; ++i)
        for (int l = 0; l < 4; ++l) acc[0][g * 4 * NACC + 4 * i + l] = acc0[i];
    int cur = 0;
    for (long s = 0; s < steps; ++s) {
${WIND_SAMPLE}      step_${TAG}(cs, t[s], ${STEP_ARGS});
      cur = 1 - cur;
    }
    for (int l = 0; l < LANES && r0 + l < runs; ++l)
      for (int i = 0; i < NACC; ++i) out[(r0 + l) * NACC + i] = acc[cur][(l / 4) * 4 * NACC + 4 * i + l % 4];
  }
  return 0;
}
