"""Loop transfer functions against the nonlinear closed loop, and the margins' bookkeeping.

The sinusoid test: in the NONLINEAR closed loop (plant_ode and
controller_adrc_loops, started at rest at hover, zero reference, no wind)
a small sinusoid w = a sin(w t) is added at one loop-breaking point, the loop
closed. The controller's command c there is then c = -L (c + w), so
L(jw) = -C / E with C, E the first harmonics of c and of e = c + w (the
injection method of measuring a loop gain in a running loop). They are
extracted by projection on sin and cos over an integer number of periods
after the transients, and compared with L(jw) from ``pvtol.studies.margins.open_loop``.
"""

import casadi as ca
import numpy as np
import pytest

import pvtol
from pvtol.studies.margins import LOOPS, margins, open_loop
from pvtol.studies.statespace import BREAK_POINTS, hover_input, hover_loop, statespace

DT = 0.002
#: (point, injection amplitude, frequencies in rad/s): about the gain crossover of each loop
CASES = [("u_2", 0.02, (4.0, 14.0, 40.0)), ("u_1", 0.05, (3.0, 8.5, 20.0)), ("r_2delta", 0.005, (1.5, 3.0, 6.0))]


def _simulate(loop, point, amp, omega, settle, periods):
    """(c, e) sampled over ``periods`` periods after ``settle`` seconds, fixed-step RK4."""
    j = BREAK_POINTS.index(point)
    x, t = ca.SX.sym("x", len(loop.x0)), ca.SX.sym("t")

    def f(xx, tt):
        w = ca.vertcat(*[amp * ca.sin(omega * tt) if i == j else 0 for i in range(len(BREAK_POINTS))])
        out = loop.rhs(x=xx, d=ca.DM.zeros(3), w=w)
        return out["xdot"], out["c"][j] - loop.c0[j], w[j]

    k1 = f(x, t)[0]
    k2 = f(x + DT / 2 * k1, t + DT / 2)[0]
    k3 = f(x + DT / 2 * k2, t + DT / 2)[0]
    k4 = f(x + DT * k3, t + DT)[0]
    _, c, w = f(x, t)
    step = ca.Function("step", [x, t], [x + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4), ca.vertcat(c, c + w)])
    period = 2 * np.pi / omega
    n_settle = int(round(settle / DT))
    n_window = int(round(periods * period / DT))
    n = n_settle + n_window
    times = np.arange(n) * DT
    xs, ys = step.mapaccum(n)(loop.x0, times.reshape(1, -1))  # ys[:, i] at the state before step i
    ys = np.array(ys)[:, n_settle:]
    tw = times[n_settle:]
    return tw, ys[0], ys[1], np.array(xs)


def _harmonic(t, y, omega):
    """First harmonic of y at omega as a complex amplitude (y ~ Im(Y e^{j w t}))."""
    # y = A sin + B cos = Im((A + jB) e^{jwt}); trapezoid-free: the window is whole periods on a uniform grid
    s, c = np.sin(omega * t), np.cos(omega * t)
    return 2 * np.mean(y * s) + 2j * np.mean(y * c)


@pytest.fixture(scope="module")
def adrc():
    loop = hover_loop("adrc")
    return loop, statespace("closed_loop_adrc")


@pytest.mark.parametrize("point,amp,omegas", CASES, ids=[c[0] for c in CASES])
def test_loop_transfer_matches_nonlinear_injection(adrc, point, amp, omegas):
    """Gain within 1 % and phase within 0.5 deg of L(jw) at three frequencies.

    Why these tolerances: the loop is nonlinear (sqrt/atan2 of (18), the
    trigonometry of (3)); with the small amplitudes here the second-order terms
    shift the first harmonic by about 1e-4 (measured: <= 0.01 % and 0.006 deg); the window is a whole number
    of periods after 30 s (slowest closed-loop pole -0.133: e^-4 of a transient
    that itself is of the order of the injection); RK4 at dt = 0.002 s is
    exact to ~(w dt)^4 < 1e-6. A wrong L (a sign, a missing loop, a wrong
    break point) misses by far more than this.
    """
    loop, closed = adrc
    L = open_loop(closed, [point])
    for omega in omegas:
        periods = max(2, int(np.ceil(6.0 * omega / (2 * np.pi))))
        t, c, e, xs = _simulate(loop, point, amp, omega, settle=30.0, periods=periods)
        assert np.all(np.isfinite(xs)) and np.abs(xs[3]).max() < 0.5, "the nonlinear loop left the hover region"
        measured = -_harmonic(t, c, omega) / _harmonic(t, e, omega)
        want = complex(L(1j * omega))
        gain_err = abs(abs(measured) / abs(want) - 1)
        phase_err = np.degrees(abs(np.angle(measured / want)))
        print(
            f"{point} w={omega}: |L| measured {abs(measured):.5g}, model {abs(want):.5g} ({gain_err:.2%}); "
            f"phase error {phase_err:.3f} deg"
        )
        assert gain_err < 0.01 and phase_err < 0.5, (
            f"{point} at {omega} rad/s: measured {measured:.4g}, L(jw) = {want:.4g} "
            f"(gain error {gain_err:.2%}, phase error {phase_err:.2f} deg)"
        )


def test_closed_loop_statespace_is_the_generated_jacobian():
    """A of statespace('closed_loop_<c>') (CasADi AD) equals the sympy Jacobian closed_loop_<c>_linearization."""
    p = pvtol.default_parameters()
    for c in ("adrc", "adrc-printed"):
        sys_ = statespace(f"closed_loop_{c.replace('-', '_')}")
        A = np.array(
            pvtol.load(f"closed_loop_{c.replace('-', '_')}_linearization")(p=p, k=pvtol.default_gains(c))["A_cl"]
        )
        np.testing.assert_allclose(sys_.A, A, rtol=1e-10, atol=1e-10)
        assert sys_.state_labels == pvtol.default_generated().controller(c)["state_names"]
        assert sys_.input_labels == ["d_x", "d_y", "d_alpha"] + [f"w_{b}" for b in BREAK_POINTS]


def test_plant_statespace_is_appendix_a():
    """plant_ode by AD at hover, permuted to Appendix A's order, equals the derived (A1)."""
    P = statespace("plant_ode")
    A1 = statespace("full_linearization")
    perm = [P.state_labels.index(n if n != "u_1delta" else "u_1") for n in A1.state_labels]
    np.testing.assert_allclose(P.A[np.ix_(perm, perm)], A1.A, atol=1e-12)
    np.testing.assert_allclose(P.B[perm, :2], A1.B, atol=1e-12)
    # the hover input found from plant_ode alone is the ADRC law's at its equilibrium
    np.testing.assert_allclose(
        hover_input(pvtol.default_generated(), pvtol.default_parameters()), hover_loop("adrc").u0, rtol=1e-12
    )


def test_statespace_names_and_errors():
    th = statespace("tangent_linearization")
    assert th.input_labels == ["r_1delta", "r_2delta"] and th.nstates == 6
    a2, a3 = statespace("full_linearization_split")
    assert a2.input_labels == ["u_1delta"] and a3.state_labels[0] == "alpha"
    with pytest.raises(ValueError, match="discontinuous"):
        statespace("closed_loop_smc")
    with pytest.raises(ValueError, match="unknown system 'nope'"):
        statespace("nope")
    with pytest.raises(ValueError, match="A_ref"):
        statespace("closed_loop_adrc", gains_override={"A_ref": 1.0})


def test_margins_bookkeeping():
    """Nyquist count agrees with the eigenvalues; the multi-loop margin is below each channel's."""
    res = margins("adrc")
    assert res.stable and [(r.loop, r.point) for r in res.loops] == list(LOOPS)
    for r in res.loops:
        assert r.closed_loop_unstable == 0, r.point
        assert r.gain_margin_lower < 1 < r.gain_margin_upper
        # the disk guarantees a gain range inside the classical one
        k = 10 ** (r.disk_gain_margin_db / 20)
        assert r.gain_margin_lower <= 1 / k + 1e-6 and k <= r.gain_margin_upper + 1e-6
    by = {r.point: r for r in res.loops}
    assert res.multiloop["disk_margin"] <= min(by["u_1"].disk_margin, by["u_2"].disk_margin) + 1e-9
    printed = margins("adrc-printed")
    n_unstable = int(np.sum(np.linalg.eigvals(statespace("closed_loop_adrc_printed").A).real > 0))
    assert not printed.stable and n_unstable == 2
    assert all(r.closed_loop_unstable == n_unstable for r in printed.loops)
    with pytest.raises(ValueError, match="discontinuous"):
        margins("smc")


def test_cli_margins(tmp_path, capsys):
    from pvtol.interface.cli import main

    assert main(["analyze", "--controller", "smc", "--margins"]) == 2
    assert "do not apply" in capsys.readouterr().err
    assert main(["analyze", "--controller", "adrc", "--margins", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "r_2delta" in out and "multi-loop disk margin" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        f"{kind}_adrc_{pt}.png" for kind in ("bode", "nyquist") for pt in ("u_1", "u_2", "r_1delta", "r_2delta")
    )


def test_margins_result_repr_and_table():
    m = pvtol.margins("adrc")
    assert repr(m).startswith("MarginsResult(adrc, stable at hover") and "least disk margin 0.0213" in repr(m)
    df = m.to_dataframe()
    assert list(df["loop"]) == [r.loop for r in m.loops] and df.attrs["units"]["delay_margin"] == "s"
    assert df["disk_margin"].min() == min(r.disk_margin for r in m.loops)
    assert df.attrs["multiloop"]["disk_margin"] == m.multiloop["disk_margin"]
