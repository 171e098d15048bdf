"""The whole model derivation for one assumptions file, in the paper's order.

``derive_model`` runs Section 2 and the linear analysis of Section 3 and
Appendix A and keeps every intermediate result, for emission, for the
equations report and for the tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import sympy as sp

from pvtol.contract.assumptions import Assumptions

from . import flat_output, full_linearization, lagrangian, reduced_model, tangent_linearization
from . import symbols as s


@dataclass
class ModelDerivation:
    """Every symbolic result of the model, for one set of assumptions.

    Attributes
    ----------
    fixed : dict
        sympy symbol -> exact value substituted before the derivation.
    p : list of sympy.Symbol
        The parameter vector, in the order of the ``[parameters]`` table.
    """

    fixed: dict
    p: list
    lagrangian: lagrangian.LagrangianModel
    reduced: reduced_model.ReducedModel
    tangent: tangent_linearization.TangentLinearization
    flat: flat_output.FlatOutput
    full: full_linearization.FullLinearization

    @property
    def xdot(self) -> sp.Matrix:
        """plant_ode right-hand side, state (q, q')."""
        return sp.Matrix(list(s.dq) + list(self.lagrangian.qdd))


def fixed_substitution(fixed: dict) -> dict:
    """{sympy symbol: exact value} for a ``[fixed]`` table."""
    return {s.MODEL[k]: sp.Rational(Fraction(v).numerator, Fraction(v).denominator) for k, v in fixed.items()}


def derive_model(assumptions: Assumptions) -> ModelDerivation:
    """Derive (1)-(12), (18)-(27), (33)-(38) and (A1)-(A3)."""
    fixed = fixed_substitution(assumptions.fixed)
    p = [s.MODEL[k] for k in assumptions.parameter_names]
    lag = lagrangian.derive(fixed)
    red = reduced_model.derive(lag)
    tan = tangent_linearization.derive(red, fixed)
    flat = flat_output.derive(tan.A_hp, tan.B_hp)
    full = full_linearization.derive(lag, fixed)
    return ModelDerivation(fixed=fixed, p=p, lagrangian=lag, reduced=red, tangent=tan, flat=flat, full=full)
