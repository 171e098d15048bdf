"""The printer of the kernels (derive/emit/c_printer.py): its lane code against CasADi, bit for bit.

Each case prints an SX function's instruction list as lane code, compiles it with the runtime's flags (the
exact build) and runs it on four rows a call, one a lane: every output's bits are CasADi's. The kernels built
from it are tests/test_batch.py's and tests/test_batch_sampled.py's.
"""

import ctypes

import casadi as ca
import numpy as np
import pytest

from derive.emit import batch_kernels as emit_batch
from derive.emit import c_printer
from pvtol.engines.toolchain import compile_source


def _lane_code_against_casadi(f, kern, X, tmp_path, monkeypatch):
    """Compile ``kern`` (the LaneCode of ``f``, input x, output y) with the runtime's flags (the exact build) and
    check its lanes against ``f`` bit for bit on every row of X, four rows (lanes) a call."""
    consts = [f"const double {v} = {t};" for v, t in kern.invariant]
    head = "PVTOL_EXPORT void run(const double* x, double* y) {"
    src = "\n".join([emit_batch._PRELUDE, head, *consts, *kern.lane, "}"])
    (tmp_path / "k.c").write_text(src)
    monkeypatch.setenv("PVTOL_CACHE_DIR", str(tmp_path / "cache"))
    run = ctypes.CDLL(str(compile_source(tmp_path / "k.c"))).run
    yout = np.empty((f.size1_out(0), 4))
    for rows in X.reshape(-1, 4, X.shape[1]):
        xin = np.ascontiguousarray(rows.T)  # lane-major
        run(ctypes.c_void_p(xin.ctypes.data), ctypes.c_void_p(yout.ctypes.data))
        for lane in range(4):
            np.testing.assert_array_equal(yout[:, lane], np.array(f(rows[lane])).ravel())


def test_emitter_translates_libm_operations_exactly(tmp_path, monkeypatch):
    """Operations the model does not use today (a changed model may): lane code against CasADi."""
    x = ca.SX.sym("x", 3)
    exprs = [
        ca.tan(x[0]),
        ca.log(x[1]),
        ca.atan2(x[0], x[2]),
        x[1] ** 1.5,
        x[1] ** x[2],
        ca.floor(7 * x[0]),
        ca.fmod(x[1], x[2]),
        ca.asinh(x[0]),
        ca.expm1(x[2]),
        ca.erf(x[0]),
        ca.sign(x[0] - 0.5),
        ca.fmin(x[0], x[2]),
        ca.if_else(x[0] < x[2], x[1], -x[1]),
        ca.logic_or(x[0] > 0.5, x[2] <= 0.2),
    ]
    f = ca.Function("f", [x], [ca.vertcat(*exprs)])
    kern = c_printer.LaneCode(f, {0: "v"}, {}, {0: "x"}, {0: "y"})
    X = np.random.default_rng(3).uniform(0.05, 1.0, (4, 3))  # 4 lanes
    _lane_code_against_casadi(f, kern, X, tmp_path, monkeypatch)


def test_emitter_pairs_sin_and_cos_of_one_value(tmp_path, monkeypatch):
    """sin and cos of one lane value are one v_sincos (glibc's sincos per lane in the exact build): CasADi's bits."""
    x = ca.SX.sym("x", 3)
    y, z, s = x[0] * x[1], x[1] - x[2], ca.sin(x[2])
    exprs = [
        ca.sin(x[0]),
        2 * ca.cos(x[0]),
        ca.cos(y),
        ca.sin(y) + 1,
        ca.sin(x[1]),
        ca.cos(x[2]),
        s,
        ca.sin(s),
        ca.cos(s),
        ca.sin(z),
        ca.cos(z),
        ca.sin(z),
        ca.cos(7.5),
    ]
    f = ca.Function("f", [x], [ca.vertcat(*exprs)])
    kern = c_printer.LaneCode(f, {0: "v"}, {}, {0: "x"}, {0: "y"})
    # pairs: x0, y, x2, s; alone: sin(x1), and z's two sin nodes and its cos; cos(7.5) is a scalar invariant
    assert sum("v_sincos(" in line for line in kern.lane) == 4
    assert sum("v_sin(" in line or "v_cos(" in line for line in kern.lane) == 4
    rng = np.random.default_rng(5)
    # angles of every size the argument reduction treats apart, and their signs
    X = rng.uniform(-1, 1, (2048, 3)) * 10.0 ** rng.integers(-9, 7, (2048, 3))
    X[:4] = [[0.0, -0.0, 1e-300], [0.855469, 2.426265, -np.pi], [1e22, -1e300, 5e-324], [0.1, 0.2, 0.3]]
    _lane_code_against_casadi(f, kern, X, tmp_path, monkeypatch)


def test_emitter_refuses_what_it_cannot_translate():
    x = ca.SX.sym("x", 2)
    f = ca.Function("f", [x], [ca.erfinv(x)])
    with pytest.raises(NotImplementedError, match="ERFINV"):
        c_printer.LaneCode(f, {0: "v"}, {}, {0: "x"}, {0: "y"})
    m = ca.MX.sym("m")
    with pytest.raises(TypeError, match="SX"):
        c_printer.LaneCode(ca.Function("g", [m], [m]), {0: "v"}, {}, {0: "x"}, {0: "y"})
