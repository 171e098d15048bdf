"""Every emitted function equals the sympy expressions it was printed from, to 1e-12."""

import numpy as np
import pytest
import sympy as sp

from derive import pipeline
from derive.control import scheme as control


@pytest.fixture(scope="module")
def specs(case):
    cd = control.derive_control(case.md, case.design)
    return {sp_.name: sp_ for sp_ in pipeline.model_specs(case.md) + control.control_specs(case.md, cd)}, cd


def _random_input(rng, name, syms, case, cd, spec):
    n = len(syms)
    if name == "p":
        return case.p * rng.uniform(0.8, 1.2, n)
    if name == "k":
        for ctrl, loop in cd.loops.items():
            if list(loop.k) == list(syms):
                base = np.array([1.0 if v is None else v for v in cd.defaults[ctrl]])
                return base * rng.uniform(0.8, 1.2, n)
    if name == "t":
        return rng.uniform(0, 30, n)
    return rng.uniform(-0.5, 0.5, n)


def test_emitted_equal_sympy(case, specs):
    spec_map, cd = specs
    rng = np.random.default_rng(7)
    assert set(spec_map) <= set(case.gen.function_names())
    for name, spec in spec_map.items():
        fn = case.gen.load(name)
        args = [sym for _, syms, _ in spec.inputs for sym in syms]
        outs = [sp.Matrix(o) for _, o, _ in spec.outputs]
        lam = sp.lambdify(args, outs, modules=["numpy", {"Heaviside": lambda x: np.heaviside(x, 0.5)}])
        for _ in range(5):
            values = [_random_input(rng, n, syms, case, cd, spec) for n, syms, _ in spec.inputs]
            flat = [v for arr in values for v in np.atleast_1d(arr)]
            want = [np.array(w, dtype=float) for w in lam(*flat)]
            got = fn(*values)
            got = got if isinstance(got, tuple) else (got,)
            for (oname, _, _), w, g in zip(spec.outputs, want, got):
                g = np.array(g, dtype=float).reshape(w.shape)
                np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-12, err_msg=f"{name}.{oname}")
