"""The nonlinear stability map (pvtol.studies.nonlinear_map): Monte Carlo per grid point, and bad input."""

from __future__ import annotations

import warnings

import pytest

import pvtol
from pvtol.core.deprecation import PvtolDeprecationWarning
from pvtol.studies.nonlinear_map import nonlinear_map
from pvtol.studies.stability_map import stability_map


def test_nonlinear_map_is_montecarlo_per_point():
    m = nonlinear_map("adrc", {"m_p": [0.25, 0.45]}, "diverged", 8, vary="plant", seed=3)
    assert m.quantity == "diverged_fraction"
    for v, got in zip([0.25, 0.45], m.values):
        mc = pvtol.montecarlo("adrc", runs=8, seed=3, parameters={"m_p": v}, model_parameters={}, progress=False)
        assert got == mc.summary["diverged"] / 8
    e = nonlinear_map("adrc", {"theta0": [0.05, 0.1]}, "ise_ey", 4, seed=1)
    mc = pvtol.montecarlo("adrc", runs=4, seed=1, theta0=0.05, progress=False)
    assert e.values[0] == mc.summary["indices"]["ise_ey"]["mean"] and e.quantity == "mean_ise_ey"


def test_the_old_spelling_warns_and_gives_the_same_map():
    with pytest.warns(
        PvtolDeprecationWarning,
        match=r"stability_map\(index=\.\.\., runs=\.\.\.\) is deprecated; use "
        r"pvtol\.nonlinear_map",
    ):
        old = stability_map("adrc", {"m_p": [0.25]}, vary="plant", index="diverged", runs=2, horizon=1.0)
    new = nonlinear_map("adrc", {"m_p": [0.25]}, "diverged", 2, vary="plant", horizon=1.0)
    assert (old.values == new.values).all() and old.stem == new.stem
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        nonlinear_map("adrc", {"m_p": [0.25]}, "diverged", 1, vary="plant", horizon=0.5)


@pytest.mark.parametrize(
    "args, kwargs, words",
    [
        (("ise_ey", None), {}, "runs = None"),
        (("speed", 2), {}, "index = 'speed'; allowed"),
        (("diverged", 0), {}, "runs = 0"),
        (("diverged", 2), {"wobble": 1}, "unexpected keyword argument.*'wobble'"),
    ],
)
def test_bad_input(args, kwargs, words):
    with pytest.raises((ValueError, TypeError), match=words):
        nonlinear_map("adrc", {"m_p": [0.3]}, *args, **kwargs)
