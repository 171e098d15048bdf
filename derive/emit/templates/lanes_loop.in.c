  for (long r0 = 0; r0 < runs; r0 += LANES) {
    double acc[2][LANES * NACC] __attribute__((aligned(32)));
    double uu[LANES * ND] __attribute__((aligned(32)));
    double dd[LANES * ND] __attribute__((aligned(32)));
    double pp[LANES * ${N_P}] __attribute__((aligned(32)));
    double ppm[LANES * ${N_P}] __attribute__((aligned(32)));
    double kk[LANES * ${N_K}] __attribute__((aligned(32)));
    double cl[LANES * ${N_CL}] __attribute__((aligned(32)));
${RUN_SETUP}    for (int g = 0; g < LANES / 4; ++g)
      for (int l = 0; l < 4; ++l) {
        const long r = run[4 * g + l];
        for (int i = 0; i < NACC; ++i) acc[0][g * 4 * NACC + 4 * i + l] = acc0[r * NACC + i];
        for (int i = 0; i < ${N_P}; ++i) pp[g * 4 * ${N_P} + 4 * i + l] = p[r * ${N_P} + i];
        for (int i = 0; i < ${N_P}; ++i) ppm[g * 4 * ${N_P} + 4 * i + l] = pm[r * ${N_P} + i];
        for (int i = 0; i < ${N_K}; ++i) kk[g * 4 * ${N_K} + 4 * i + l] = k[r * ${N_K} + i];
      }
    for (int g = 0; g < LANES / 4; ++g)
      step_lane_invariants_${TAG}(cs, pp + g * 4 * ${N_P}, ppm + g * 4 * ${N_P}, kk + g * 4 * ${N_K}, cl + g * 4 * ${N_CL});
    const int same = lanes_agree_${TAG}(cl);
    int cur = 0;
    for (long s = 0; s < steps; ++s) {
${WIND_SAMPLE}      step_lanes_${TAG}(cs, same, t[s], ${STEP_ARGS});
      cur = 1 - cur;
    }
    for (int l = 0; l < LANES && r0 + l < runs; ++l)
      for (int i = 0; i < NACC; ++i) out[(r0 + l) * NACC + i] = acc[cur][(l / 4) * 4 * NACC + 4 * i + l % 4];
  }
  return 0;
}
