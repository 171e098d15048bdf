/* f of every lane by scalar libm; one call if the lanes hold the same bits (runs with equal parameters) */
static inline V v_same(double (*f)(double), V a) {
  const M m = (M)a;
  if (m[0] == m[1] && m[0] == m[2] && m[0] == m[3]) return V_B(f(a[0]));
  return v_lanes(f, a);
}
