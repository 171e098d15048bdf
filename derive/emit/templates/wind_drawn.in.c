      if (s % hold == 0) { /* a new wind sample: the lane's next ND uniform numbers, in order */
        for (int i = 0; i < ND; ++i)
          for (int l = 0; l < LANES; ++l) uu[(l / 4) * 4 * ND + 4 * i + l % 4] = rng_double(&rng[l]);
        wind_${TAG}(cw, ${WIND_ARGS});
      }
