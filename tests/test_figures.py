"""The figures (pvtol/interface/figures/: the scenario's, the stability map's, the sweep's): units on every axis,
the sliding mode's chattering inputs drawn readably, the sweep's diverged runs marked and counted.

The figures are read back as matplotlib objects: ``Figure.savefig`` is wrapped to keep each figure.
"""

from __future__ import annotations

import matplotlib
import numpy as np
import pytest
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure

import pvtol
from pvtol.core.units import UNITS, label
from pvtol.interface.figures import scenario as figures
from pvtol.interface.figures.sweeps import plot_sweep
from pvtol.studies.stability_map import stability_map
from pvtol.studies.sweeps import load_spec
from pvtol.studies.sweeps.store import Store
from pvtol.studies.sweeps.tasks import evaluate, split

matplotlib.use("Agg")


@pytest.fixture
def saved(monkeypatch):
    """{file stem: Figure} of every figure saved while the test runs."""
    out = {}
    original = Figure.savefig

    def keep(self, path, *args, **kwargs):
        out[str(path).rsplit("/", 1)[-1].rsplit(".", 1)[0]] = self
        return original(self, path, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", keep)
    return out


def _main_axes(fig):
    """The figure's axes without insets and colour bars (those with a position of their own in the grid)."""
    return [ax for ax in fig.axes if ax.get_subplotspec() is not None]


def test_units_are_those_of_the_model():
    assert UNITS["m_p"] == "kg" and UNITS["l_p"] == "m" and UNITS["g"] == "m/s²"
    assert UNITS["u_1"] == "N" and UNITS["u_2"] == "N·m" and UNITS["O_F1"] == "rad"
    assert UNITS["int_u1_sq"] == "N²·s" and UNITS["int_u2_sq"] == "N²·m²·s"
    gen = pvtol.default_generated()
    for c in gen.controller_names():  # every gain, index and parameter has its unit
        info = gen.controller(c)
        missing = [n for n in [*info["gain_names"], *info["index_names"], *gen.parameter_names()] if n not in UNITS]
        assert not missing, (c, missing)
    assert label("omega_n_alpha") == "omega_n_alpha (rad/s)" and label("nope") == "nope"


def test_simulation_figures_have_units_and_readable_chattering(tmp_path, saved):
    results = [pvtol.simulate(c, wind_seed=None, horizon=3.0) for c in ("adrc", "smc")]
    paths = figures.write_figures(results, tmp_path)
    assert len(paths) == len(figures.FIGURES) and all(p.exists() for p in paths)
    for stem, fig in saved.items():
        for ax in _main_axes(fig):
            assert ax.get_xlabel() == "t (s)", (stem, ax.get_xlabel())
            assert ax.get_ylabel().endswith(")") and " (" in ax.get_ylabel(), (stem, ax.get_ylabel())
    assert [ax.get_ylabel() for ax in _main_axes(saved["fig07_u2"])] == ["$u_2$ (N·m)"] * 2 + [
        r"$\int u_2^2 dt$ (N²·m²·s)"
    ]
    assert [ax.get_ylabel() for ax in _main_axes(saved["fig10_u1"])] == ["$u_1$ (N)"] * 2 + [r"$\int u_1^2 dt$ (N²·s)"]
    assert _main_axes(saved["fig16_O_F1"])[0].get_ylabel() == "$O_{F_1}$ (rad)"
    # the sliding mode's inputs chatter, the ADRC's do not: the sliding-mode panel draws the running mean in
    # its min/max band, with an inset over INSET_WINDOW seconds showing the switching
    assert figures.chatters(results[1].signals["u_2"]) and figures.chatters(results[1].signals["u_1"])
    assert not figures.chatters(results[0].signals["u_2"]) and not figures.chatters(results[0].signals["u_1"])
    for stem in ("fig07_u2", "fig10_u1"):
        adrc_ax, smc_ax, _ = _main_axes(saved[stem])
        insets = smc_ax.child_axes
        assert len(insets) == 1 and insets[0].get_title().startswith("switching, t = ") and not adrc_ax.child_axes
        lo, hi = insets[0].get_xlim()
        assert hi - lo <= figures.INSET_WINDOW * 1.2
        assert any(isinstance(c, PolyCollection) for c in smc_ax.collections)  # the min/max band
        assert not any(isinstance(c, PolyCollection) for c in adrc_ax.collections)
        u = results[1].signals[f"u_{stem[-1]}"]
        mean = smc_ax.get_lines()[0].get_ydata()
        n = round(figures.ENVELOPE_WINDOW / 0.01)  # the centred running mean, the ends padded with u's end values
        padded = np.concatenate([[u[0]] * (n // 2), u, [u[-1]] * (n - 1 - n // 2)])
        np.testing.assert_allclose(mean, [padded[j : j + n].mean() for j in range(len(u))], rtol=1e-12)
        assert np.mean(mean != u) > 0.5  # a mean, not the raw switching


def test_map_axes_have_units(tmp_path, saved):
    m = stability_map("adrc", {"m_p": [0.25, 0.3, 0.35], "l_p": [0.45, 0.5]}, vary="plant", crossings=False)
    m.plot(tmp_path / "map.png")
    ax = _main_axes(saved["map"])[0]
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("m_p (kg)", "l_p (m)")
    one = stability_map("adrc", {"omega_n_alpha": [15.0, 20.0, 25.0]}, crossings=False)
    one.plot(tmp_path / "one.png")
    ax = _main_axes(saved["one"])[0]
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("omega_n_alpha (rad/s)", "max Re(eigenvalue) at hover (1/s)")


def test_sweep_distribution_labels_points_and_marks_what_diverged(tmp_path, saved):
    """adrc-printed diverges at 0.78 s (its loop is unstable at hover): its points are labelled, marked, counted."""
    gen = pvtol.default_generated()
    s = load_spec(
        {
            "name": "f",
            "controllers": ["adrc", "adrc-printed"],
            "seeds": 3,
            "scenario": {"horizon": 1.0},
            "axes": {"m_p": {"vary": "plant", "values": [0.25, 0.35]}},
        },
        gen,
    )
    store = Store(tmp_path, s, gen)
    store.open()
    points = list(s.points())
    for t in split(s):
        store.write(points[t.point], t, evaluate(s.arguments(points[t.point]), t.first, t.count, gen.fingerprint))
    blocks = [[t for t in split(s) if t.point == p.index] for p in points]
    store.write_summary([store.summary_row(p, blocks[p.index]) for p in points])
    plot_sweep(tmp_path)
    fig = saved["distribution_int_u2_sq"]
    ax = _main_axes(fig)[0]
    assert ax.get_ylabel() == "int_u2_sq (N²·m²·s)"
    ticks = [t.get_text() for t in ax.get_xticklabels()]
    assert ticks == ["adrc\nm_p=0.25", "adrc\nm_p=0.35", "adrc-printed\nm_p=0.25", "adrc-printed\nm_p=0.35"]
    assert "6 of 12 runs diverged" in ax.get_title()
    marks = [line for line in ax.get_lines() if line.get_label().startswith("runs diverged")]
    assert len(marks) == 1 and list(marks[0].get_xdata()) == [3, 4]  # the adrc-printed points, all diverged
    assert sorted(t.get_text() for t in ax.texts) == ["all 3", "all 3"]
    curve = _main_axes(saved["curve_adrc_int_u2_sq"])[0]
    assert (curve.get_xlabel(), curve.get_ylabel()) == ("m_p (kg)", "int_u2_sq (N²·m²·s)")


def test_where_limits_act_the_figures_show_commanded_and_applied(tmp_path, saved):
    """Fig. 7 with a 10 N m torque limit: the commanded u_2 (up to 51 N m at the start) and the applied one, each
    labelled; without limits or lags one curve, as before."""
    r = pvtol.simulate("adrc", horizon=3.0, sample_period=0.01, limits={"u2_max": 10.0})
    assert np.abs(r.signals["u_2"]).max() > 10.0 >= np.abs(r.u[:, 1]).max()
    figures.write_figures([r], tmp_path / "limited")
    (ax,) = [a for a in _main_axes(saved["fig07_u2"])][:1]
    labels = [line.get_label() for line in ax.get_lines()]
    assert any(label.endswith("commanded") for label in labels) and any("applied" in label for label in labels)
    applied = next(line for line in ax.get_lines() if "applied" in line.get_label())
    assert np.abs(applied.get_ydata()).max() <= 10.0
    plain = pvtol.simulate("adrc", horizon=3.0, sample_period=0.01)
    figures.write_figures([plain], tmp_path / "plain")
    ax = _main_axes(saved["fig07_u2"])[0]
    assert not any("applied" in line.get_label() for line in ax.get_lines())
    fig = r.plot(tmp_path / "run.png")
    assert (tmp_path / "run.png").stat().st_size > 1000 and any(
        "applied" in line.get_label() for a in fig.axes for line in a.get_lines()
    )
