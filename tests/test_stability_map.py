"""Linear stability maps (pvtol.studies.stability_map) against analyze; their files, columns and units; bad input."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from conditioning import analyze_abscissa_bound

import pvtol
from pvtol.core.deprecation import PvtolDeprecationWarning
from pvtol.studies.stability_map import stability_map


@pytest.mark.parametrize("vary", ["both", "plant", "model"])
def test_map_equals_analyze(vary):
    mp, lp = [0.2, 0.3, 0.45], [0.4, 0.65]
    m = stability_map("adrc", {"m_p": mp, "l_p": lp}, vary=vary, crossings=False)
    assert m.max_real.shape == (3, 2) and m.vary == vary
    for i, a in enumerate(mp):
        for j, b in enumerate(lp):
            point = {"m_p": a, "l_p": b}
            kw = {
                "both": dict(parameters=point),
                "plant": dict(parameters=point, model_parameters={}),
                "model": dict(model_parameters=point),
            }[vary]
            ref = pvtol.analyze("adrc", **kw)
            # the same matrices by another evaluation (CasADi's map, Newton in a batch): within twice the
            # abscissa's conditioning bound (tests/conditioning.py; up to 1e-5 near the F3 observer's triple;
            # equal bits on the machines measured, the values moving by up to 1.6e-9 between OpenBLAS kernels)
            bound = analyze_abscissa_bound("adrc", **kw)
            assert abs(m.max_real[i, j] - ref["max_real"]) <= 2 * bound, (a, b)
            assert m.stable[i, j] == ref["stable"]


def test_gain_axis_and_sliding_mode():
    m = stability_map("adrc-printed", {"K_1": [0.5, 1.0, 2.0]}, crossings=False)
    for v, got in zip([0.5, 1.0, 2.0], m.max_real):
        ref = pvtol.analyze("adrc-printed", gains_override={"K_1": v})["max_real"]
        assert abs(got - ref) <= 2 * analyze_abscissa_bound("adrc-printed", gains_override={"K_1": v})  # ~1.5e-10
    s = stability_map("smc", {"m_p": [0.2, 0.5]}, vary="model", crossings=False)
    for v, got in zip([0.2, 0.5], s.max_real):
        ref = pvtol.analyze("smc", model_parameters={"m_p": v})["max_real"]
        assert abs(got - ref) <= 2 * analyze_abscissa_bound("smc", model_parameters={"m_p": v})  # ~1e-12


def test_crossings_bound_the_stable_interval():
    m = stability_map("adrc", {"m_p": np.linspace(0.1, 0.5, 9)}, vary="plant")
    cross = [c["value"] for c in m.crossings["m_p"]]
    assert len(cross) == 2 and cross[0] < 0.3 < cross[1]
    for c, sign in zip(cross, (-1, 1)):  # just inside is stable, just outside unstable
        inside = pvtol.analyze("adrc", parameters={"m_p": c - sign * 1e-4}, model_parameters={})
        outside = pvtol.analyze("adrc", parameters={"m_p": c + sign * 1e-4}, model_parameters={})
        assert inside["stable"] and not outside["stable"]


def test_outputs(tmp_path, capsys):
    from pvtol.interface import cli

    assert (
        cli.main(
            [
                "map",
                "--axis",
                "m_p=0.15:0.5:8",
                "--axis",
                "l_p=0.3,0.5,0.8",
                "--vary",
                "plant",
                "--log",
                "m_p",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "max_real = 0 at" in out
    stem = tmp_path / "map_adrc_m_p_l_p_plant"
    assert stem.with_suffix(".png").stat().st_size > 1000
    assert stem.with_suffix(".csv").read_text().count("\n") == 8 * 3 + 1
    data = json.loads(stem.with_suffix(".json").read_text())
    assert data["nominal"] == {"m_p": 0.3, "l_p": 0.5} and len(data["crossings"]["m_p"]) == 2
    assert data["quantity"] == "max_real" and data["axis_units"] == {"m_p": "kg", "l_p": "m"}
    head = stem.with_suffix(".csv").read_text().splitlines()[0]
    assert head == "m_p (kg),l_p (m),max_real (1/s),stable,reason"


def test_maps_that_differ_are_files_that_differ(tmp_path):
    """The forward-Euler and zoh maps of sample_period, a map at another fixed period or with a gains override,
    and a nonlinear map of the same axis: each its own files (they used to overwrite map_adrc_sample_period.*)."""
    from pvtol.interface.figures.maps import write_map
    from pvtol.studies.nonlinear_map import nonlinear_map

    T = {"sample_period": [0.01, 0.02]}
    maps = [
        stability_map("adrc", T, crossings=False),
        stability_map("adrc", T, discretization="zoh", crossings=False),
        stability_map("adrc", T, actuator_lag=0.02, crossings=False),
        stability_map("adrc", T, gains_override={"K_1": 1.1}, crossings=False),
        stability_map("adrc", {"m_p": [0.3, 0.4]}, sample_period=0.01, crossings=False),
        stability_map("adrc", {"m_p": [0.3, 0.4]}, sample_period=0.02, crossings=False),
        nonlinear_map("adrc", T, "diverged", 2, horizon=1.0),
    ]
    stems = [m.stem for m in maps]
    assert len(set(stems)) == len(stems), stems
    assert stems[0] == "map_adrc_sample_period_forward_euler" and stems[1] == "map_adrc_sample_period_zoh"
    assert maps[-1].quantity == "diverged_fraction" and "diverged_fraction" in stems[-1]
    for m in maps:
        write_map(m, tmp_path)
    assert len(list(tmp_path.glob("*.csv"))) == len(maps)
    head = (tmp_path / f"{stems[-1]}.csv").read_text().splitlines()[0]
    assert head == "sample_period (s),diverged_fraction,stable,reason"  # not max_real


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(axes={"m_x": [1.0]}), "axis 'm_x' is neither a parameter"),
        (dict(axes={"m_p": []}), "axis 'm_p': the range is empty"),
        (dict(axes={"m_p": [0.3, np.inf]}), "axis 'm_p': a value is not finite"),
        (dict(axes={"m_p": [0.3, -1.0]}), "axis 'm_p': value -1.0 is not physical"),
        (dict(axes={"K_1": [1.0]}, vary="plant"), "the axes K_1 take no vary"),
        (dict(axes={"m_p": [0.3]}, vary="sideways"), "vary = 'sideways'; allowed: both, plant, model"),
        (dict(axes={"m_p": [0.3]}, runs=4), "runs is for nonlinear maps"),
        (dict(axes={"theta0": [0.1]}), "axis 'theta0' .* needs a nonlinear map"),
        (dict(axes={"m_p": [0.3], "l_p": [0.5], "g": [9.8]}), "one or two names"),
    ],
)
def test_bad_input(kwargs, words):
    with pytest.raises(ValueError, match=words), warnings.catch_warnings():
        warnings.simplefilter("ignore", PvtolDeprecationWarning)  # runs= is also the deprecated path's keyword
        stability_map("adrc", **kwargs)
