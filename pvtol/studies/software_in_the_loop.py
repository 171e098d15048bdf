"""Software in the loop: an exported flight library flown against the simulation's plant (``pvtol sil DIR``).

The library that ``pvtol export`` wrote to DIR is built with the documented flags
(pvtol/engines/flight_code.py ``build_library``) and loaded with ctypes. At every
sample the library's ``step`` runs on the measurements (with their noise, as the
simulation's sample adds it); between samples the plant side of the sampled step
(``plant_step`` of pvtol/contract/sampled.py: the actuators, the wind, RK4) runs in
CasADi's virtual machine with the library's results. Beside it runs
``pvtol.simulate`` of the same controller, gains, model parameters and
implementation (rebuilt from DIR's pvtol_<c>.json: the sample period, delay,
quantization, discretization, estimator, observer input and start, the actuator
model), with the plant's own noise, lags and limits as the caller gives them. The
result is the largest difference per output: each plant state, each observer state,
the input the plant receives, each held signal. A double-precision library built so
computes the simulation's bits: every difference is 0.
"""

from __future__ import annotations

import ctypes
import json
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..contract import sampled
from ..contract.errors import InputError
from ..core import gains as gains_mod
from ..core import implementation as implementation_model
from ..core.implementation import Implementation
from ..core.validation import check_generated
from ..engines.flight_code import build_library
from ..engines.vm import sampled_parts
from .simulation import simulate


@dataclass(frozen=True)
class SilResult:
    """A software-in-the-loop replay.

    Attributes
    ----------
    controller, precision : str
    differences : dict
        {output: the largest absolute difference, library run minus simulate} over the run: plant states,
        observer states, u_1 and u_2 received, held signals.
    steps : int
        RK4 steps replayed (until the simulation ended or diverged).
    bit_for_bit : bool
        Every difference is 0.
    """

    controller: str
    precision: str
    differences: dict
    steps: int

    @property
    def bit_for_bit(self) -> bool:
        return all(v == 0 for v in self.differences.values())


class Library:
    """An exported library loaded with ctypes: its parameter, controller and output structs, init and step.

    The structs follow pvtol_<c>.h as the export writes it (flight.in.h), their sizes from the metadata.
    """

    def __init__(self, path, meta: dict):
        real = ctypes.c_double if meta["real"] == "double" else ctypes.c_float
        sz = meta["sizes"]
        self.meta, self.real = meta, real
        n_o, n_nu, n_a, n_l = (max(sz[key], 1) for key in ("xo", "nu", "model", "L"))
        n_ch = len(implementation_model.CHANNELS)

        class Params(ctypes.Structure):
            _fields_ = [
                ("k", real * sz["k"]),
                ("p_model", real * sz["p_model"]),
                ("sample_period", real),
                ("delay", real),
                ("quantization", real * n_ch),
                ("observer_applied", ctypes.c_int),
                ("observer_measured_start", ctypes.c_int),
                ("model_limits", real * 3),
                ("rotors", ctypes.c_int),
                ("mixer", ctypes.c_int),
                ("moment_arm", real),
                ("f_max", real),
                ("model_lagged", ctypes.c_int * 2),
                ("model_lag", real * 12),
                ("current_gain", real * n_l),
            ]

        class Controller(ctypes.Structure):
            _fields_ = [
                ("kq", real * sz["kq"]),
                ("p_model_c", real * sz["p_model"]),
                ("xo", real * n_o),
                ("nu_last", real * n_nu),
                ("model", real * n_a),
                ("first", ctypes.c_int),
            ]

        class Output(ctypes.Structure):
            _fields_ = [("u", real * 2), ("f", real * 2), ("signals", real * sz["y"]), ("estimates", real * n_o)]

        self.lib = ctypes.CDLL(str(path))
        P = meta["prefix"]
        self.params = Params.in_dll(self.lib, f"{P}default_params")
        self.ctl, self.out = Controller(), Output()
        self.Params = Params
        self._init, self._step = getattr(self.lib, f"{P}init"), getattr(self.lib, f"{P}step")
        self._init.restype = ctypes.c_int
        self._step.argtypes = [ctypes.c_void_p, real, ctypes.c_void_p, ctypes.c_void_p]
        self._z = (real * sz["z"])()

    def init(self, params=None) -> int:
        return self._init(ctypes.byref(self.ctl), ctypes.byref(params or self.params))

    def step(self, t, z) -> tuple:
        """(u, xo after the step, nu, held signals, the actuator model's state after the step)."""
        self._z[:] = list(z)
        self._step(ctypes.byref(self.ctl), t, ctypes.byref(self._z), ctypes.byref(self.out))
        sz = self.meta["sizes"]
        return (
            np.array(self.out.u[:]),
            np.array(self.ctl.xo[: sz["xo"]]),
            np.array(self.ctl.nu_last[: sz["nu"]]),
            np.array(self.out.signals[:]),
            np.array(self.ctl.model[: sz["model"]]),
        )


def read_export(directory) -> dict:
    """The metadata pvtol_<c>.json of the one export in ``directory`` (InputError naming what is wrong)."""
    d = Path(directory)
    if not d.is_dir():
        raise InputError(f"{directory}: no such directory (give the --out of pvtol export)")
    found = sorted(d.glob("pvtol_*.json"))
    if len(found) != 1:
        raise InputError(
            f"{directory}: {len(found)} exports (pvtol_<c>.json) there"
            + (f" ({', '.join(p.name for p in found)})" if found else "")
            + "; allowed: the directory of one pvtol export"
        )
    try:
        meta = json.loads(found[0].read_text())
        missing = [key for key in ("controller", "defaults", "sizes", "prefix", "gain_names") if key not in meta]
        if missing:
            raise KeyError(", ".join(missing))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{found[0]}: not the metadata of a pvtol export ({exc}); export again") from None
    return meta


def controller_implementation(meta: dict, plant: Implementation | None = None) -> Implementation:
    """The Implementation of an export's controller (its metadata's defaults) with the plant's noise, lags and
    limits of ``plant`` (default none)."""
    d = meta["defaults"]
    plant = Implementation() if plant is None else plant
    applied = d["observer_input"] == "applied"
    box = (
        {"f_max": d["f_max"]}
        if d["actuators"] == "rotors"
        else dict(zip(("u1_min", "u1_max", "u2_max"), d["model_limits"]))
    )
    return Implementation(
        sample_period=d["sample_period"],
        discretization=d["discretization"],
        delay=d["delay"],
        quantization=dict(zip(implementation_model.CHANNELS, d["quantization"])),
        noise=plant.noise,
        actuator_lag=plant.actuator_lag,
        limits=plant.limits,
        observer_input=d["observer_input"],
        observer_start=d["observer_start"],
        estimator=d["estimator"],
        controller_limits=box if applied else None,
        controller_actuator_lag=tuple(d["controller_actuator_lag"]) if applied else (0.0, 0.0),
        actuators=d["actuators"],
        mixer=d["mixer_name"],
    )


def replay(gen, controller: str, lib: Library, res, k, noise_seed) -> tuple:
    """(X, Y, parts): the closed loop of the simulation ``res`` flown again with the initialized library ``lib``
    at the samples and ``plant_step`` between them, k the gains ``res`` ran; X the sampled loop's states
    (n_steps + 1, n_x + n_L), Y the held signals and the input received at each step (n_steps, n_y + 2)."""
    parts = sampled_parts(gen, controller)
    ps = sampled.plant_step(parts, "sil_plant_step")
    dt = res.t[1] - res.t[0]
    impl = res.implementation
    n_steps = res.t.size - 1
    ds = implementation_model.step_inputs(impl, res.wind, n_steps, dt, noise_seed, gen)
    p, pm = res.parameters, res.model_parameters
    kq = np.concatenate([k, implementation_model.q_vector(gen, controller, pm, k, impl)])
    xa = np.zeros(parts.n_x + parts.n_L)
    xa[: parts.n_plant] = res.x[0]
    X, Y = [xa], []
    held = (np.zeros(2), np.zeros(parts.n_o), np.zeros(parts.n_nu), np.zeros(parts.n_y), np.zeros(parts.n_a))
    for j in range(n_steps):
        if ds[j, 7]:
            z = xa[: parts.n_z].copy()
            z[parts.measured] += ds[j, 3:7]  # the measurement with its noise, as the sample adds it
            held = lib.step(res.t[j], z)
        xa_next, y_out = ps(xa, res.t[j], ds[j], p, kq, dt, *held)
        Y.append(np.array(y_out).ravel())
        xa = np.array(xa_next).ravel()
        X.append(xa)
    return np.array(X), np.array(Y).reshape(n_steps, parts.n_y + 2), parts


def sil(directory, *, implementation=None, scenario=None, wind_seed=3, noise_seed=None, generated=None) -> SilResult:
    """Replay ``pvtol.simulate`` against the library exported to ``directory``; the largest difference per output.

    Parameters
    ----------
    directory : str or Path
        The ``--out`` of one ``pvtol export`` (its pvtol_<c>.c and pvtol_<c>.json).
    implementation : pvtol.Implementation, optional
        The plant's side of the run: its noise, actuator lags and limits (default none). The controller's
        side (sample period, delay, quantization, discretization, estimator, observer input and start, the
        actuator model) is the library's and is taken from the export.
    scenario : pvtol.Scenario, optional
        Horizon, RK4 step (it must divide the library's sample period), reference, wind.
    wind_seed, noise_seed : int, optional
        As for ``pvtol.simulate``.
    generated : pvtol.Generated, optional
        Another generated/ directory (the export's manifest must be its own).

    Returns
    -------
    SilResult

    Raises
    ------
    ValueError
        For a directory without one export, or a scenario or plant the simulation refuses.
    CompilerUnavailable
        Without a C compiler, or where the library does not build with the documented flags.
    """
    from ..core.generated import default_generated

    gen = check_generated(generated) or default_generated()
    meta = read_export(directory)
    controller = meta["controller"]
    if controller not in gen.controller_names():
        raise InputError(f"{directory}: the export's controller {controller!r} is not in this generated/")
    if meta.get("manifest_sha256") != gen.manifest.get("manifest_sha256"):
        raise InputError(
            f"{directory}: exported from another generated/ (manifest {str(meta.get('manifest_sha256'))[:16]}, "
            f"here {str(gen.manifest.get('manifest_sha256'))[:16]}); export again"
        )
    impl = controller_implementation(meta, implementation)
    d = meta["defaults"]
    k_lib = dict(zip(meta["gain_names"], d["k"]))
    res = simulate(
        controller,
        implementation=impl,
        scenario=scenario,
        wind_seed=wind_seed,
        noise_seed=noise_seed,
        gains_override=k_lib,
        model_parameters=d["p_model"],
        generated=gen,
    )
    seed = (wind_seed if wind_seed is not None else 0) if noise_seed is None else noise_seed
    k = gains_mod.gain_vector(gen, controller, res.model_parameters, k_lib)
    with tempfile.TemporaryDirectory(prefix="pvtol-sil-") as tmp:
        lib = Library(build_library(directory, meta, tmp), meta)
        status = lib.init()
        if status != 0:
            raise InputError(f"{directory}: the library's init refused its own defaults (error {status})")
        X, Yr, parts = replay(gen, controller, lib, res, k, seed)
    n_steps = res.t.size - 1
    n_p, n_y = parts.n_plant, parts.n_y
    diff = {}
    for i, name in enumerate(res.state_names):
        diff[name] = float(np.max(np.abs(X[:, i] - res.x[:, i])))
    for i, name in enumerate(res.observer_names):
        diff[name] = float(np.max(np.abs(X[:, n_p + i] - res.observer[:, i])))
    for i, name in enumerate(("u_1", "u_2")):
        diff[f"{name} received"] = float(np.max(np.abs(Yr[:, n_y + i] - res.u[:-1, i]))) if n_steps else 0.0
    for i, name in enumerate(meta["signal_names"]):
        diff[name] = float(np.max(np.abs(Yr[:, i] - res.signals[name][:-1]))) if n_steps else 0.0
    return SilResult(controller, meta["precision"], diff, n_steps)
