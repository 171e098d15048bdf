"""The exported flight code (issue 25): warning-free C99, no heap, and in the loop equal to ``pvtol.simulate``.

Software in the loop: the library, compiled and loaded with ctypes, runs at the samples; the plant
side of the sampled step (``sampled.plant_step``, the wind, the noise, the actuators, RK4) runs in
the CasADi VM between them. In double precision the run is ``simulate(..., sample_period=T_s)``
bit for bit: the library's step is CasADi's C of ``controller_step``, the same operations as
the simulation's sample, and init computes the discrete observer with numpy's operations, all
built with -ffp-contract=off (no FMA contraction) and without -ffast-math.
"""

import importlib.util
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import pvtol
from pvtol.core import gains, implementation
from pvtol.engines import flight_code
from pvtol.interface.cli import main
from pvtol.studies.software_in_the_loop import Library, replay

T_S = 0.02
#: the scenario of the software-in-the-loop runs: wind, noise on every channel, a delay, a quantization
SCENARIO = {
    "wind_seed": 3,
    "noise": {"x_v": 0.002, "y_v": 0.002, "alpha": 0.001, "theta": 0.001},
    "delay": 0.01,
    "quantization": {"alpha": 1e-4},
}
CC = shutil.which("gcc") or shutil.which("cc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (apt-get install gcc)")


def _load_bench_flight():
    """bench/flight.py (the cost and cross builds of make bench and make flight-cross), as a module."""
    spec = importlib.util.spec_from_file_location(
        "bench_flight_under_test", Path(__file__).resolve().parent.parent / "bench" / "flight.py"
    )
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


FLIGHT = _load_bench_flight()


def _compile(src_dir, stem, out, extra=(), cc=None):
    cmd = [
        cc or CC,
        *flight_code.WARNING_FLAGS,
        *flight_code.MATH_FLAGS,
        "-O2",
        *extra,
        str(src_dir / f"{stem}.c"),
        "-o",
        str(out),
    ]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return out


def _build(tmp_path_factory, controller, precision="double", sample_period=T_S, extra=(), scenario=SCENARIO, **kw):
    d = tmp_path_factory.mktemp(f"flight_{controller}_{precision}")
    exp = pvtol.export(
        controller,
        sample_period,
        d,
        precision=precision,
        delay=scenario["delay"],
        quantization=scenario.get("quantization"),
        **kw,
    )
    so = _compile(d, f"pvtol_{exp.meta['c_name']}", d / "lib.so", ("-shared", "-fPIC", *extra))
    return exp, Library(so, exp.meta)


def sil(gen, lib, controller, sample_period=T_S, discretization=None, scenario=SCENARIO, coefficients=None):
    """(simulate's result, the software-in-the-loop states (n_steps + 1, n_x), held signals and u received)."""
    res = pvtol.simulate(controller, sample_period=sample_period, discretization=discretization, **scenario)
    assert not res.metrics["diverged"]
    k = gains.gain_vector(gen, controller, res.model_parameters)  # simulate's: the design's gains at the model
    assert lib.init() == 0
    if coefficients is not None:  # the controller's coefficients replaced after init (kq: gains, then q)
        lib.ctl.kq[:] = list(coefficients)
    X, Y, parts = replay(gen, controller, lib, res, k, scenario["wind_seed"])
    return res, X, Y, parts


@needs_cc
@pytest.mark.parametrize("controller", ["adrc", "smc"])
def test_sil_reproduces_simulate_bit_for_bit(gen, tmp_path_factory, controller):
    exp, lib = _build(tmp_path_factory, controller)
    res, X, Y, parts = sil(gen, lib, controller)
    n_p, n_o = parts.n_plant, parts.n_o
    assert np.array_equal(X[:, :n_p], res.x)
    assert np.array_equal(X[:, n_p : n_p + n_o], res.observer)
    n_y = parts.n_y
    assert np.array_equal(Y[:, n_y:], res.u[:-1])
    for i, name in enumerate(exp.meta["signal_names"]):
        assert np.array_equal(Y[:, i], res.signals[name][:-1]), name


@needs_cc
def test_sil_fails_for_a_changed_gain_or_sample_period(gen, tmp_path_factory):
    """The comparison can fail: a gain changed in the export, or the export's wrong sample period."""
    name = gen.controller("adrc")["gain_names"][2]
    k = dict(zip(gen.controller("adrc")["gain_names"], pvtol.default_gains("adrc")))
    _, lib = _build(tmp_path_factory, "adrc", gains_override={name: k[name] * (1 + 1e-6)})
    res, X, _, parts = sil(gen, lib, "adrc")
    assert not np.array_equal(X[:, : parts.n_plant], res.x)
    _, lib = _build(tmp_path_factory, "adrc", sample_period=2 * T_S)
    res, X, _, parts = sil(gen, lib, "adrc")
    assert not np.array_equal(X[:, : parts.n_plant], res.x)


@needs_cc
def test_single_precision_flies_the_scenario(gen, tmp_path_factory):
    """Single precision flies the scenario; its deviation from double, state by state and index by index, is
    below what the scenario's own sensor noise changes (the double run with noise against the one without)."""
    _, lib = _build(tmp_path_factory, "adrc", precision="single", extra=("-Wdouble-promotion",))
    res, X, _, parts = sil(gen, lib, "adrc")
    quiet = pvtol.simulate("adrc", sample_period=T_S, **{**SCENARIO, "noise": None})
    dev = np.abs(X[:, :4] - res.x[:, :4]).max(axis=0)
    noise_effect = np.abs(quiet.x[:, :4] - res.x[:, :4]).max(axis=0)
    names = gen.controller("adrc")["index_names"]
    single = dict(zip(names, X[-1, parts.n_x :]))
    print("state: single - double | noise's effect (max over the run)")
    for n, a, b in zip(res.state_names, dev, noise_effect):
        print(f"  {n}: {a:.3g} | {b:.3g}")
    print("index: double, single, relative deviation | noise's relative effect")
    band = gen.design["simulation"]["settle_band"]
    for n in names:
        rel = abs(single[n] - res.metrics[n]) / abs(res.metrics[n])
        eff = abs(quiet.metrics[n] - res.metrics[n]) / abs(res.metrics[n])
        print(f"  {n}: {res.metrics[n]:.9g}, {single[n]:.9g}, {rel:.3g} | {eff:.3g}")
        if n.startswith("hover_"):
            # the hover window's integrals of alpha^2, theta^2 sum squares of angles of 1e-3 rad: their relative
            # deviation is no test of precision; what they feed, the RMS against settle_band, moves by far less
            # than the band
            rms = [np.sqrt(v / 5.0) for v in (single[n], res.metrics[n])]
            assert abs(rms[0] - rms[1]) < 1e-3 * band, n
            continue
        assert rel < eff, n
    assert np.all(np.isfinite(X)) and np.all(dev < noise_effect), (dev, noise_effect)
    assert np.any(dev > 0)  # it is float: not the double bits


@needs_cc
@pytest.mark.parametrize(
    ("cc", "precision"),
    [
        ("gcc", "double"),  # the default suite builds one case; the other compilers and precisions are slow
        pytest.param("gcc", "single", marks=pytest.mark.slow),
        pytest.param("clang", "double", marks=pytest.mark.slow),
        pytest.param("clang", "single", marks=pytest.mark.slow),
    ],
)
def test_warning_free_sanitized_and_no_heap(tmp_path, cc, precision):
    """Every controller (and adrc's zero-order hold) builds warning-free, without heap or writable data; the
    example runs under ASan and UBSan: every export in the slow cases, in the default one (gcc, double) those
    whose C differs (the printed variants have the same template and the same kind of law as theirs)."""
    if shutil.which(cc) is None:
        pytest.skip(f"{cc} is not installed (apt-get install {cc})")
    extra = ("-Wdouble-promotion",) if precision == "single" else ()
    default_case = (cc, precision) == ("gcc", "double")
    for controller, discretization in [(c, None) for c in pvtol.controller_names()] + [("adrc", "zoh")]:
        d = tmp_path / f"{controller}-{discretization or 'default'}"
        exp = pvtol.export(controller, T_S, d, precision=precision, discretization=discretization)
        stem = f"pvtol_{exp.meta['c_name']}"
        obj = _compile(d, stem, d / f"{stem}.o", ("-c", *extra), cc=cc)
        symbols = subprocess.run(["nm", str(obj)], check=True, capture_output=True, text=True).stdout
        undefined = {ln.split()[-1] for ln in symbols.splitlines() if " U " in ln}
        assert not undefined & {"malloc", "free", "calloc", "realloc"}, undefined
        # the compilers may turn the zeroing loops into memset (which every C environment, freestanding too, has)
        allowed = set(flight_code.MATH_FUNCTIONS) | {f + "f" for f in flight_code.MATH_FUNCTIONS} | {"memset", "memcpy"}
        assert undefined <= allowed, undefined
        assert not [ln for ln in symbols.splitlines() if ln.split()[-2:-1] in (["B"], ["b"], ["D"], ["d"])], symbols
        if default_case and controller.endswith("-printed"):
            continue
        exe = d / "example"
        subprocess.run(
            [
                cc,
                *flight_code.WARNING_FLAGS,
                *extra,
                "-O1",
                "-g",
                "-fsanitize=address,undefined",
                "-fno-sanitize-recover=all",
                str(d / f"example_{exp.meta['c_name']}.c"),
                str(d / f"{stem}.c"),
                "-lm",
                "-o",
                str(exe),
            ],
            check=True,
        )
        run = subprocess.run([str(exe)], capture_output=True, text=True, check=True)
        assert run.stdout.count("u_1 =") == 5


def expm_tolerance(A, tau, unit):
    """The relative error allowed between two matrix exponentials of A tau (the library's and the runtime's), of
    unit roundoff ``unit``: unit ||A tau||_1 (s + 1), s = ceil(log2(||A tau||_1 / (1/2))) the squarings of the
    library's scaling (each squaring can double the relative error of the step before; the condition of exp
    at A tau is about ||A tau||_1 for these observers' companion blocks: Higham 2005, section 2)."""
    norm = np.linalg.norm(A * tau, 1)
    s = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0 else 0
    return unit * norm * (s + 1)


def _zoh_reference(gen, exp, T, delay):
    """(Phi, Gamma_m, Gamma_0, Gamma_1) of discrete_observer (the simulation's: pvtol.core.exponential on the
    observer's blocks), as the entries of kq; A_o."""
    pm, k = np.array(exp.meta["defaults"]["p_model"]), np.array(exp.meta["defaults"]["k"])
    A, Bm, Bnu = implementation.observer_matrices(gen, exp.meta["controller"], pm, k)
    mats = implementation.discrete_observer(
        A, Bm, Bnu, T, delay, "zoh", implementation.observer_blocks(gen, exp.meta["controller"])
    )
    pat = gen.controller(exp.meta["controller"])["sampled"]["patterns"]
    return {
        key: np.array([M[r, c] for r, c in pat[key]]) for key, M in zip(("Phi", "Gamma_m", "Gamma_0", "Gamma_1"), mats)
    }, A


@needs_cc
@pytest.mark.parametrize("precision", ["double", "single"])
@pytest.mark.parametrize("delay", [0.0, 0.01, T_S])
def test_zoh_init_matches_the_simulations_within_its_conditioning(gen, tmp_path_factory, precision, delay):
    """init's zero-order hold (its own scaling and squaring in C, block by block) against discrete_observer (the
    same algorithm in numpy, other operation order): each of Phi, Gamma_m, Gamma_0, Gamma_1 within expm_tolerance of the
    largest entry of the matrix, and no more (a wrong sample period is out)."""
    d = tmp_path_factory.mktemp(f"zoh_{precision}")
    exp = pvtol.export("adrc", T_S, d, discretization="zoh", delay=delay, precision=precision)
    lib = Library(_compile(d, "pvtol_adrc", d / "lib.so", ("-shared", "-fPIC", "-Wdouble-promotion")), exp.meta)
    assert lib.init() == 0
    ref, A = _zoh_reference(gen, exp, T_S, delay)
    unit = np.finfo(np.float64 if precision == "double" else np.float32).eps / 2
    tol = expm_tolerance(A, T_S, unit)
    kq = np.array(lib.ctl.kq[:])
    offsets = dict(zip(*zip(*[(n, o) for n, o in _offsets(exp.meta)])))
    for key, want in ref.items():
        got = kq[offsets[key] : offsets[key] + want.size]
        scale = np.abs(want).max()
        err = np.abs(got - want).max() / scale if scale else np.abs(got).max()
        print(f"{precision}, delay {delay}: {key} relative error {err:.3g} (tolerance {tol:.3g})")
        assert err <= tol, (key, err, tol)
    wrong, _ = _zoh_reference(gen, exp, 1.01 * T_S, delay)
    assert (
        np.abs(kq[offsets["Phi"] : offsets["Phi"] + wrong["Phi"].size] - wrong["Phi"]).max()
        > tol * np.abs(wrong["Phi"]).max()
    )


def _offsets(meta):
    i = meta["sizes"]["k"]
    for name, n in meta["q_layout"]:
        yield name, i
        i += n


@needs_cc
@pytest.mark.slow
def test_zoh_closed_loop_within_the_loops_response_to_the_expm_tolerance(gen, tmp_path_factory):
    """The zoh export in the loop. With the simulation's coefficients put into the controller after init, the run
    is simulate(..., discretization='zoh') bit for bit: the step is the same, only init's exponentials differ. With
    init's own, the run deviates from it by no more than with the simulation's coefficients each moved by the expm
    tolerance (random signs): the loop's response to the coefficients' stated error. No quantization here: a
    measurement on the edge of a quantization step jumps by a whole step for a difference of one bit."""
    scenario = {k: v for k, v in SCENARIO.items() if k != "quantization"}
    exp, lib = _build(tmp_path_factory, "adrc", discretization="zoh", scenario=scenario)
    ref, A = _zoh_reference(gen, exp, T_S, scenario["delay"])
    assert lib.init() == 0
    kq = np.array(lib.ctl.kq[:])
    for name, o in _offsets(exp.meta):
        if name in ref:
            kq[o : o + ref[name].size] = ref[name]
    res, X, _, parts = sil(gen, lib, "adrc", discretization="zoh", scenario=scenario, coefficients=kq)
    n_p = parts.n_plant
    assert np.array_equal(X[:, :n_p], res.x)
    tol = expm_tolerance(A, T_S, np.finfo(np.float64).eps / 2)
    signs = np.random.default_rng(5).choice([-1.0, 1.0], kq.size)
    moved = kq.copy()
    q0 = exp.meta["sizes"]["k"]
    moved[q0:] *= 1 + tol * signs[q0:]
    _, Xm, _, _ = sil(gen, lib, "adrc", discretization="zoh", scenario=scenario, coefficients=moved)
    _, Xc, _, _ = sil(gen, lib, "adrc", discretization="zoh", scenario=scenario)
    bound = np.abs(Xm[:, :4] - res.x[:, :4]).max(axis=0)
    dev = np.abs(Xc[:, :4] - res.x[:, :4]).max(axis=0)
    print(f"zoh in the loop: |C - simulate| {dev} <= the response to the tolerance {tol:.3g}: {bound}")
    assert np.all(bound > 0) and np.all(dev <= bound), (dev, bound)


@needs_cc
def test_init_refuses_bad_parameters(tmp_path_factory):
    _, lib = _build(tmp_path_factory, "adrc")
    params = lib.Params.from_buffer_copy(lib.params)
    assert lib.init(params) == 0
    params.sample_period = 0.0
    assert lib.init(params) == -1
    params.sample_period, params.delay = T_S, 2 * T_S
    assert lib.init(params) == -2
    params.delay, params.quantization[1] = 0.0, -1.0
    assert lib.init(params) == -3


def test_export_refuses_with_reasons(tmp_path):
    with pytest.raises(ValueError, match="discretization = 'tustin'; allowed: 'forward-euler', 'zoh'"):
        pvtol.export("adrc", T_S, tmp_path, discretization="tustin")
    with pytest.raises(ValueError, match="controller = 'nope'; allowed: adrc"):
        pvtol.export("nope", T_S, tmp_path)
    with pytest.raises(ValueError, match="precision = 'half'"):
        pvtol.export("adrc", T_S, tmp_path, precision="half")
    with pytest.raises(ValueError, match="sample_period = -0.01; allowed: a number > 0"):
        pvtol.export("adrc", -0.01, tmp_path)
    with pytest.raises(ValueError, match=r"delay = 0.02 is outside \[0, sample_period\]"):
        pvtol.export("adrc", 0.015, tmp_path, delay=0.02)
    assert pvtol.export("adrc", 0.0025, tmp_path / "any-rate")  # a flight computer's rate needs no RK4 grid
    with pytest.raises(ValueError, match="none given"):
        pvtol.export("adrc", None, tmp_path)


def test_cli_export(tmp_path, capsys):
    assert (
        main(
            [
                "export",
                "--controller",
                "adrc",
                "--sample-period",
                "0.01",
                "--precision",
                "single",
                "--model-parameter",
                "m_p=0.3",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    meta = json.loads((tmp_path / "pvtol_adrc.json").read_text())
    assert meta["precision"] == "single" and meta["defaults"]["sample_period"] == 0.01
    names = meta["model_parameter_names"]
    assert meta["defaults"]["p_model"][names.index("m_p")] == 0.3
    for f in ("pvtol_adrc.h", "pvtol_adrc.c", "pvtol_adrc.md", "example_adrc.c"):
        assert (tmp_path / f).is_file()
    assert "wrote" in capsys.readouterr().out
    # refused by argparse, as on every command: exit status 2
    assert (
        main(
            [
                "export",
                "--controller",
                "adrc",
                "--sample-period",
                "0.01",
                "--discretization",
                "tustin",
                "--out",
                str(tmp_path),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert "--discretization" in err and "'tustin'" in err and "forward-euler" in err and "zoh" in err
    assert (
        main(
            [
                "export",
                "--controller",
                "adrc",
                "--sample-period",
                "0.01",
                "--discretization",
                "zoh",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    assert json.loads((tmp_path / "pvtol_adrc.json").read_text())["discretization"] == "zoh"


def _needs(*tools):
    why = FLIGHT.missing(*tools)
    if why:
        pytest.skip(why)


def test_cortex_m4f_build_is_warning_free_small_and_heap_free(tmp_path):
    """make flight-cross's Cortex-M4F build (single precision, hard float): -Werror with -Wdouble-promotion (no
    double arithmetic on a single-precision FPU), no heap, no writable data, and the stack targets of make bench."""
    _needs(FLIGHT.M4_CC, FLIGHT.M4_SIZE)
    cost = FLIGHT.m4_cost(tmp_path)
    print(f"Cortex-M4F: {cost}")
    assert cost["data"] == 0 and cost["bss"] == 0, cost
    assert 0 < cost["stack"]["step"] <= 1024 and 0 < cost["stack"]["init"] <= 1024, cost["stack"]
    assert cost["structs"]["state"] <= 512, cost["structs"]
    obj = next(tmp_path.glob("m4/*.o"))
    nm = shutil.which("arm-none-eabi-nm") or "nm"
    symbols = subprocess.run([nm, str(obj)], check=True, capture_output=True, text=True).stdout
    undefined = {ln.split()[-1] for ln in symbols.splitlines() if " U " in ln}
    allowed = {f + "f" for f in flight_code.MATH_FUNCTIONS} | {"memset", "memcpy"}
    assert undefined <= allowed, undefined  # float math only: no sin (double) where sinf is meant


def test_aarch64_replays_the_closed_loop_bit_for_bit(tmp_path):
    """The double-precision library on aarch64 (qemu-user) on the measurements of a recorded closed loop: its outputs
    (u, observer state, signals) at every sample are the x86-64 build's bit for bit, and those are pvtol.simulate's;
    a build that lets aarch64's gcc contract FMAs (-ffp-contract=fast, its default) is not: the comparison can fail."""
    _needs(FLIGHT.A64_CC, FLIGHT.QEMU)
    rec = FLIGHT.recorded_run()
    out = FLIGHT.aarch64_replay(tmp_path, rec)
    assert out["samples"] == len(rec[0]) > 100
    assert out["equal_to_simulate"] and out["equal_to_native"], out
    exp = FLIGHT.export(tmp_path / "fma", "double")
    samples = FLIGHT.samples_text(rec[0], rec[1])
    _, native = FLIGHT.replay(FLIGHT.build_harness(exp), samples)
    fused, lines = FLIGHT.replay(
        FLIGHT.build_harness(exp, FLIGHT.A64_CC, ("-static", "-ffp-contract=fast")),
        samples,
        (FLIGHT.QEMU, "-L", FLIGHT.A64_SYSROOT),
    )
    assert lines != native
    assert np.all(np.isfinite(fused))


def test_missing_cross_tools_are_named_with_their_debian_packages(monkeypatch):
    monkeypatch.setattr(FLIGHT.shutil, "which", lambda tool: None)
    why = FLIGHT.missing(FLIGHT.M4_CC, FLIGHT.A64_CC, FLIGHT.QEMU)
    assert why == (
        "arm-none-eabi-gcc, aarch64-linux-gnu-gcc, qemu-aarch64 not installed (apt-get install "
        "gcc-arm-none-eabi libnewlib-arm-none-eabi gcc-aarch64-linux-gnu qemu-user)"
    ), why
    assert FLIGHT.m4_cost("unused") is None and FLIGHT.aarch64_replay("unused") is None
