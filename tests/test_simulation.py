"""The simulation's verdicts (pvtol.studies.simulation): settled, against a sustained oscillation that never
diverges."""

from __future__ import annotations

import math

import numpy as np
import pytest

import pvtol
from pvtol.core.gains import gain_vector
from pvtol.studies.simulation import SETTLE_INDICES, settled_verdict

GEN = pvtol.default_generated()
BAND = GEN.design["simulation"]["settle_band"]


def _rms(r, key):
    return math.sqrt(r.metrics[key] / 5.0)  # the hover window [15, 20] s


@pytest.mark.parametrize("period, settled", [(0.027, True), (0.029, False)])
def test_a_sustained_oscillation_is_not_settled(period, settled):
    """The zoh sampled loop at T_s = 29 ms (equivalent abscissa +0.067 1/s) oscillates at +-0.11 rad and never
    diverges: `diverged` is False, `settled` False. At 27 ms (stable) it has settled."""
    r = pvtol.simulate("adrc", dt=0.001, sample_period=period, discretization="zoh")
    assert not r.metrics["diverged"] and r.metrics["settled"] is settled
    rms = [_rms(r, key) for key in SETTLE_INDICES]
    assert (max(rms) <= BAND) is settled, rms
    if not settled:
        assert min(rms) > 1.5 * BAND  # far from the band: not a close call (0.116 and 0.083 rad measured)
    else:
        assert max(rms) < 0.5 * BAND  # 0.018 and 0.013 rad measured


def test_the_paper_loops_settle_and_a_fallen_one_does_not():
    for c in ("adrc", "smc"):
        for seed in (None, 1):
            assert pvtol.simulate(c, wind_seed=seed).metrics["settled"] is True, (c, seed)
    fell = pvtol.simulate("adrc-printed")
    assert fell.metrics["diverged"] and fell.metrics["settled"] is False


def test_the_verdict_follows_the_window_and_the_band():
    """settled_verdict on made-up integrals: the RMS over the window's length against the band; NaN where the horizon
    ends before the window; a diverged run never settled; the window moves with the reference's c_1, c_2."""
    k = gain_vector(GEN, "adrc", GEN.default_parameters())
    length = 5.0
    just = (BAND * 0.999) ** 2 * length
    over = (BAND * 1.001) ** 2 * length
    got = settled_verdict(
        GEN,
        "adrc",
        {"hover_alpha_sq": [just, over, just, just], "hover_theta_sq": [just, just, just, just]},
        k,
        [30.0, 30.0, 19.0, 30.0],
        [False, False, False, True],
    )
    assert got[0] == 1.0 and got[1] == 0.0 and np.isnan(got[2]) and got[3] == 0.0
    k2 = k.copy()
    names = GEN.controller("adrc")["gain_names"]
    k2[names.index("c_2")] = 30.0  # the window [20, 30]: 10 s long
    got = settled_verdict(GEN, "adrc", {"hover_alpha_sq": [over], "hover_theta_sq": [over]}, k2, [30.0], [False])
    assert got[0] == 1.0  # the same integral over twice the length: half the mean square


def test_monte_carlo_counts_unsettled_runs_apart():
    mc = pvtol.montecarlo(
        "adrc", runs=4, seed=1, dt=0.001, sample_period=0.029, discretization="zoh", horizon=21.0, progress=False
    )
    assert mc.summary["diverged"] == 0 and mc.summary["unsettled"] == 4 and mc.summary["completed"] == 4
    assert "completed but not settled: 4" in mc.table()
    assert (mc.runs["settled"] == 0).all()
    ok = pvtol.montecarlo("adrc", runs=4, seed=1, progress=False)
    assert ok.summary["unsettled"] == 0 and (ok.runs["settled"] == 1).all()
    short = pvtol.montecarlo("adrc", runs=2, seed=1, horizon=5.0, progress=False)
    assert np.isnan(short.runs["settled"]).all() and short.summary["settle_undefined"] == 2


def test_nonlinear_map_of_settled():
    m = pvtol.nonlinear_map(
        "adrc", {"sample_period": [0.027, 0.029]}, "settled", 2, dt=0.001, horizon=21.0, discretization="zoh"
    )
    assert m.quantity == "unsettled_fraction" and m.values.tolist() == [0.0, 1.0]
    assert m.stable.tolist() == [True, False]


def test_result_repr_and_table():
    r = pvtol.simulate("adrc", horizon=2.0)
    assert repr(r).startswith("SimulationResult(adrc, 201 samples, completed 2 s") and "settled=None" in repr(r)
    df = r.to_dataframe()
    assert df.index.name == "t" and df.attrs["units"]["alpha"] == "rad" and df.attrs["units"]["u_2"] == "N·m"
    assert list(df["alpha"]) == list(r.x[:, r.state_names.index("alpha")])
    assert "signal.u_1" in df and df.attrs["units"]["integral.int_alpha_sq"] == "rad²·s"
