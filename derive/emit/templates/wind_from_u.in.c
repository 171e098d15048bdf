      if (s % hold == 0) { /* a new wind sample (zero-order hold over `hold` steps) */
        const long j = s / hold;
        for (int g = 0; g < LANES / 4; ++g)
          for (int i = 0; i < ND; ++i)
            for (int l = 0; l < 4; ++l) uu[g * 4 * ND + 4 * i + l] = u[(run[4 * g + l] * samples + j) * ND + i];
        wind_${TAG}(cw, ${WIND_ARGS});
      }
