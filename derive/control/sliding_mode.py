"""The sliding-mode comparison controller, (A4)-(A5).

u_1 = -v_1 sign(K_L1 x_Lh) + g (m_v + m_p), x_Lh = (y - y_d, y' - y_d')
u_2 = -v_2 sign(K_L2 x_Ltheta), x_Ltheta = (alpha, alpha', x, x', theta, theta')

K_L1 and K_L2 are LQR gains of (A2) and (A3) (Q = I, R = 1), computed by the
runtime with a library Riccati solver at the parameters in use and passed in
``k``. The law uses the full state (velocities included), as Appendix A implies.
The y-surface is taken about the reference y_d so that the controller tracks
the take-off and landing; Appendix A writes it about hover.
"""

import sympy as sp

from ..mechanics import symbols as s

GAINS = sp.symbols("v_1 v_2", real=True)
K_L1 = sp.symbols("K_L1_1:3", real=True)
K_L2 = sp.symbols("K_L2_1:7", real=True)
GAIN_CODE = ["v_1", "v_2"] + [f"K_L1_{i}" for i in (1, 2)] + [f"K_L2_{i}" for i in range(1, 7)]


def surfaces(y_d, dy_d):
    """sigma_y = K_L1 x_Lh and sigma = K_L2 x_Ltheta."""
    x_h = [s.y_v - y_d, s.dy_v - dy_d]
    x_th = [s.alpha, s.dalpha, s.x_v, s.dx_v, s.theta, s.dtheta]
    return (sum(k * v for k, v in zip(K_L1, x_h)), sum(k * v for k, v in zip(K_L2, x_th)))


def law(y_d, dy_d):
    """(u_1, u_2, sigma_y, sigma) of (A4)-(A5)."""
    v_1, v_2 = GAINS
    sig_y, sig = surfaces(y_d, dy_d)
    u_1 = -v_1 * sp.sign(sig_y) + s.g * (s.m_v + s.m_p)
    u_2 = -v_2 * sp.sign(sig)
    return u_1, u_2, sig_y, sig


def sliding_dynamics(A, B, K):
    """Equivalent-control dynamics on the surface K x = 0: (I - B (K B)^-1 K) A."""
    KB = (K * B)[0]
    n = A.shape[0]
    return ((sp.eye(n) - B * K / KB) * A).applyfunc(sp.simplify)
