"""The loop-breaking points of the ADRC scheme, for loop transfer functions and margins.

The scheme of Section 3 has three loops, each closed through a signal the
controller computes and the plant side receives:

* the height loop through r_1delta of (31) (equivalently u_1 at hover, where
  (18) gives du_1 = dr_1delta and dalpha_d/dr_1delta = 0),
* the horizontal-pendulum (flat) loop through r_2delta of (41) or (37),
* the alpha loop through u_2 of (16),

and the plant input is u = (u_1, u_2). ``controller_<c>_loops`` is the control
law and observers of ``controller_<c>``/``observer_<c>`` with an additive
input w at each of these points: the controller computes its command c there,
its observers use that command (they do not see w, as an observer does not
see an actuator's error), and the signal passed on downstream is c + w. With
w = 0 it is ``controller_<c>`` and ``observer_<c>``. Opening the loop at a point
(the plant side receives w alone) and reading c gives the loop transfer
function there, c = -L w, with every other loop closed.
"""

from __future__ import annotations

import sympy as sp

from . import closed_loop

#: the loop-breaking points, in the order of the input w and the output c
POINTS = ("u_1", "u_2", "r_1delta", "r_2delta")
#: additive injections at POINTS
W = sp.symbols("w_{u1} w_{u2} w_{r1} w_{r2}", real=True)
W_CODE = ["w_u_1", "w_u_2", "w_r_1delta", "w_r_2delta"]


def signals(md, variant: str):
    """(u, xo_dot, c): plant input, observer right-hand side and commands with injections W.

    Parameters
    ----------
    md : derive.mechanics.model.ModelDerivation
        The symbolic model.
    variant : {'inverse', 'printed'}
        The flat-loop law, see derive/control/flat_adrc.py.

    Returns
    -------
    u : sympy.Matrix
        (u_1, u_2) received by the plant.
    xo_dot : sympy.Matrix
        Observer right-hand side (15), (30), (44).
    c : sympy.Matrix
        The controller's commands at POINTS (r_1delta as the deviation of the applied r_1 from hover).
    """
    u_1, u_2, _, _, observers, _, commands = closed_loop._adrc_signals(
        md, variant, saturate=True, inject=dict(zip(POINTS, W))
    )
    return sp.Matrix([u_1, u_2]), observers, sp.Matrix([commands[k] for k in POINTS])
