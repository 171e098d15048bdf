"""The vehicle studies (pvtol.studies.vehicle): the claims docs/vehicle.md makes, on short runs."""

import numpy as np

import pvtol
from pvtol.studies import vehicle


def test_sampled_sign_law_chatters_at_the_sample_rate():
    """A sampled sign law switches on most samples (at most once a sample): at the sample rate, not the plant's."""
    rows = vehicle.chattering_study(rates=(100, 500))
    assert rows[0]["rate"] is None
    for r in rows[1:]:
        assert 0.5 * r["rate"] < r["switching_per_s"] <= r["rate"], r
    assert rows[2]["switching_per_s"] > 4 * rows[1]["switching_per_s"]
    assert all(np.isclose(r["rms_u2"], 15.0) for r in rows)  # |u_2| = v_2 whatever the rate


def test_observer_bandwidth_amplifies_noise():
    """Under the SENSORS noise, u_2's variance grows with the alpha observer's bandwidth; without noise it barely
    does."""
    rows = vehicle.bandwidth_study(omega_alpha=(20.0, 40.0), omega_F3=(0.5,), seeds=1)
    by = {(r["omega_n_alpha"], r["noise"]): r for r in rows}
    assert not any(r["diverged"] for r in rows)
    assert by[40.0, True]["var_u2"] > 10 * by[20.0, True]["var_u2"]
    assert by[20.0, True]["var_u2"] > 5 * by[20.0, False]["var_u2"]


def test_limits_follow_the_hover_thrust():
    gen = pvtol.default_generated()
    p = dict(zip(gen.parameter_names(), gen.manifest["parameters"]["defaults"]))
    lim = vehicle.limits(gen)
    assert lim["u1_min"] == 0 and np.isclose(lim["u1_max"], 2 * p["g"] * (p["m_v"] + p["m_p"]))


def test_vehicle_studies_take_a_scenario_and_an_implementation():
    """The base implementation's other fields (here a delay of one sample) act at every rate; the
    scenario's horizon bounds the runs."""
    scn = pvtol.Scenario(horizon=4.0)
    base = vehicle.chattering_study(rates=(100,), window=(2.0, 4.0), scenario=scn)
    late = vehicle.chattering_study(
        rates=(100,),
        window=(2.0, 4.0),
        scenario=scn,
        implementation=pvtol.Implementation(sample_period=0.01, delay=0.01),
    )
    assert base[0] == late[0]  # the rate-None row is the ideal loop
    assert base[1]["int_alpha_sq"] != late[1]["int_alpha_sq"]
    rows = vehicle.bandwidth_study(
        omega_alpha=(20.0,),
        omega_F3=(0.5,),
        seeds=1,
        window=(2.0, 4.0),
        scenario=scn,
        implementation=pvtol.Implementation(sample_period=0.005, delay=0.005),
    )
    assert len(rows) == 2 and not any(r["diverged"] for r in rows)
