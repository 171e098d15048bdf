/* A minimal flight loop over the exported `${controller}` controller (pvtol_${c}.h).
 * Build: cc -std=c99 -O2 -ffp-contract=off example_${c}.c pvtol_${c}.c -lm
 * Here the "sensors" hold the aircraft at hover on the ground; on the vehicle, read them. */
#include <stdio.h>

#include "pvtol_${c}.h"

int main(void) {
  ${P}controller ctl;
  ${P}params params = ${P}default_params;   /* retune here: params.k[...], params.p_model[...] */
  ${P}output out;
  ${P}real z[${U}N_Z] = {0};
  int k, status = ${P}init(&ctl, &params);
  if (status != ${U}OK) {
    fprintf(stderr, "init failed: %d\n", status);
    return 1;
  }
  for (k = 0; k < 5; ++k) {
    const ${P}real t = (${P}real)k * params.sample_period;  /* every T_s, from the reference's t = 0 */
    /* read the sensors into z here */
    ${P}step(&ctl, t, z, &out);
    /* send out.u[0] (u_1, N) and out.u[1] (u_2, N m) to the actuators; log out.signals */
    printf("t = %.3f s: u_1 = %.6g N, u_2 = %.6g N m\n", (double)t, (double)out.u[0], (double)out.u[1]);
  }
  return 0;
}
