"""The paper's scenario as a flight computer runs it: sample rates, sensor noise, motor lag, limits.

The paper claims its scheme "behaves well even in this undesirable realistic
scenario" of random crosswind, but every loop it simulates is ideal: the
controller evaluated continuously, perfect measurements, instantaneous
actuators. ``flight_computer_study`` runs Section 4's scenario (Monte Carlo
over crosswind seeds) for ``adrc`` and ``smc`` under the implementation models
of ``CONFIGURATIONS`` at the rates of ``RATES``, against the ideal loop;
``chattering_study`` measures what a sampled sign law does to u_2;
``bandwidth_study`` what the observers' bandwidth costs under noise. The
numbers are in docs/vehicle.md, made by ``pvtol vehicle`` (``make vehicle``).

The sensor and actuator figures (``SENSORS``, ``MOTORS``, ``limits``) are
typical of a small UAV, chosen as follows:

* x_v, y_v: 0.5 mm std, the position jitter of a motion-capture system
  (OptiTrack and Vicon quote sub-millimetre precision over a small volume);
* alpha: 0.2 deg std (3.5e-3 rad), the attitude noise of a MEMS IMU with an
  attitude filter (roll noise of a few tenths of a degree);
* theta: a 12-bit magnetic angle encoder on the pendulum's pivot (AS5600
  class): quantization 2 pi / 4096 = 1.53e-3 rad, plus 0.5e-3 rad std;
* motors: first-order lags of 20 ms (small brushless rotors) and 50 ms
  (larger propellers, slow electronic speed controllers);
* limits: thrust u_1 in [0, 2 g (m_v + m_p)] (thrust-to-weight ratio 2, no
  reverse thrust) and |u_2| <= 10 N m (two rotors of half that thrust at about
  1 m from the axis: i_v = 1 kg m^2 is a vehicle of that size).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.generated import default_generated
from ..core.implementation import Implementation
from ..core.scenario import Scenario
from .monte_carlo import montecarlo, run_seed
from .simulation import simulate

#: flight-computer sample rates (Hz)
RATES = (100, 200, 500)
#: RK4 step of every run: divides 1/100, 1/200, 1/500 s and the wind period (0.01 s)
DT = 0.001
#: measurement noise std per channel (m, m, rad, rad), see the module docstring
SENSORS = {"x_v": 5e-4, "y_v": 5e-4, "alpha": math.radians(0.2), "theta": 5e-4}
#: quantization of the pendulum encoder: 12 bits a turn
QUANTIZATION = {"theta": 2 * math.pi / 4096}
#: motor time constants (s)
MOTORS = (0.02, 0.05)
#: torque limit (N m); the thrust limits follow from the hover thrust (``limits``)
U2_MAX = 10.0


def limits(gen=None) -> dict:
    """Thrust in [0, 2 g (m_v + m_p)] at the nominal parameters, |u_2| <= U2_MAX."""
    gen = gen or default_generated()
    p = dict(zip(gen.parameter_names(), gen.manifest["parameters"]["defaults"]))
    return {"u1_min": 0.0, "u1_max": 2 * p["g"] * (p["m_v"] + p["m_p"]), "u2_max": U2_MAX}


def configurations(
    gen=None, rate=None, base: Implementation | None = None, motors=MOTORS, limits_override=None
) -> dict:
    """The implementation models of the study at ``rate`` (Hz): name -> Implementation, each ``base`` (default
    the ideal loop's fields: forward Euler, no delay) with the configuration's fields and T_s = 1 / rate set;
    ``motors`` the two lags (s) of its motor rows, ``limits_override`` entries replacing ``limits``."""
    lim = {**limits(gen), **(limits_override or {})}
    base = Implementation() if base is None else base
    sensors = {"noise": SENSORS, "quantization": QUANTIZATION}
    slow, fast = (f"{v * 1000:g} ms" for v in (motors[0], motors[1]))
    kw = {
        "sampled": {},
        "sensors": sensors,
        f"sensors, {slow} motors": {**sensors, "actuator_lag": motors[0]},
        f"sensors, {fast} motors": {**sensors, "actuator_lag": motors[1]},
        "sensors, limits": {**sensors, "limits": lim},
        f"sensors, {slow} motors, limits": {**sensors, "actuator_lag": motors[0], "limits": lim},
    }
    period = None if rate is None else 1 / rate
    return {name: base.replace(sample_period=period, **k) for name, k in kw.items()}


@dataclass
class Row:
    """One Monte Carlo of the study: its controller, rate, configuration and summary."""

    controller: str
    rate: float | None  # Hz; None: the ideal (continuous) loop
    configuration: str
    runs: int
    diverged: int
    below_ground: int
    indices: dict  # index -> {mean, p95, worst}
    unsettled: int = 0


#: the controller's choices of issue 32 (pvtol.Implementation), each a row of ``controller_choices_study``; a
#: lag model of None is the motors' own lag (the controller told its actuators' time constant)
CHOICES = {
    "paper: commanded, zero start, predictive": {},
    "applied input": {"observer_input": "applied"},
    "measured start": {"observer_start": "measured"},
    "applied, measured start": {"observer_input": "applied", "observer_start": "measured"},
    "current estimator": {"estimator": "current"},
    "current, measured start": {"estimator": "current", "observer_start": "measured"},
    "applied, current": {"observer_input": "applied", "estimator": "current"},
    "applied, lag model = motors": {"observer_input": "applied", "controller_actuator_lag": None},
    "applied, lag model = motors, current": {
        "observer_input": "applied",
        "controller_actuator_lag": None,
        "estimator": "current",
    },
    "applied, lag model 20 ms": {"observer_input": "applied", "controller_actuator_lag": 0.02},
    "rotors, attitude priority": {"actuators": "rotors"},
    "rotors, thrust priority": {"actuators": "rotors", "mixer": "thrust"},
    "rotors, attitude priority, current": {"actuators": "rotors", "estimator": "current"},
    "rotors, attitude priority, applied, current": {
        "actuators": "rotors",
        "observer_input": "applied",
        "estimator": "current",
    },
}


def rotor_limits(gen=None) -> dict:
    """The rotors of the study: each f_max = g (m_v + m_p), so that u_1 spans [0, 2 g (m_v + m_p)] as ``limits``
    (thrust-to-weight 2); the torque they give, a (f_2 - f_1), depends on the thrust (a: [rotors] moment_arm)."""
    gen = gen or default_generated()
    p = dict(zip(gen.parameter_names(), gen.manifest["parameters"]["defaults"]))
    return {"f_max": p["g"] * (p["m_v"] + p["m_p"])}


#: the configurations of ``controller_choices_study``: the motors' lag (s) with the sensors and the limits
CHOICE_MOTORS = (0.02, 0.035, 0.05)


def controller_choices_study(
    runs=200,
    seed=1,
    *,
    rates=RATES,
    motors=CHOICE_MOTORS,
    choices=None,
    scenario=None,
    implementation=None,
    gains_override=None,
    limits_override=None,
    threads=None,
    progress=False,
    generated=None,
) -> list:
    """Monte Carlo of ``adrc`` under the sensors and the limits with each motor lag of ``motors``, for each of
    the controller's choices ``choices`` (default CHOICES) at each rate: the rows of docs/vehicle.md's
    "The controller's choices". A choice with rotors has ``rotor_limits`` in place of the box (a lag per rotor).
    ``implementation`` (default the ideal loop's fields) is the base;
    ``limits_override`` replaces the study's ``limits``. Returns Rows, the configuration named
    "<motors> ms motors, limits: <choice>"; a row's ``indices`` also hold ``peak_u2_first_second`` (the
    largest |u_2| the controller commands over t <= 1 s of the run of seed ``run_seed(seed, 0)``)."""
    gen = generated or default_generated()
    scn = study_scenario(scenario)
    lim = {**limits(gen), **(limits_override or {})}
    base = Implementation() if implementation is None else implementation
    rows = []
    for rate in rates:
        for tau in motors:
            for name, kw in (choices or CHOICES).items():
                kw = dict(kw)
                if "controller_actuator_lag" in kw and kw["controller_actuator_lag"] is None:
                    kw["controller_actuator_lag"] = tau
                rotors = kw.get("actuators") == "rotors"
                impl = Implementation(
                    **{
                        **base.as_dict(),
                        "sample_period": 1 / rate,
                        "noise": SENSORS,
                        "quantization": QUANTIZATION,
                        "actuator_lag": tau,
                        "limits": rotor_limits(gen) if rotors else lim,
                        **kw,
                    }
                )
                mc = montecarlo(
                    "adrc",
                    runs=runs,
                    seed=seed,
                    scenario=scn,
                    implementation=impl,
                    threads=threads,
                    progress=progress,
                    generated=gen,
                    gains_override=gains_override,
                )
                row = _row("adrc", rate, f"{tau * 1000:g} ms motors, limits: {name}", mc)
                one = simulate(
                    "adrc",
                    wind_seed=run_seed(seed, 0),
                    scenario=scn,
                    generated=gen,
                    implementation=impl,
                    gains_override=gains_override,
                )
                first = one.t <= 1.0
                row.indices["peak_u2_first_second"] = {"mean": float(np.abs(one.signals["u_2"][first]).max())}
                rows.append(row)
    return rows


def render_choices(rows) -> str:
    """The rows of ``controller_choices_study`` as a Markdown table."""
    lines = [
        "### The controller's choices under the sensors, the motors and the limits (adrc, Monte Carlo)",
        "",
        "| rate | motors | choices | runs | diverged | unsettled | int_alpha_sq mean | ise_ey mean | int_u2_sq mean "
        "| peak u_2 commanded, t <= 1 s (one run, abs, N m) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        motors, choice = r.configuration.split(", limits: ")
        ia, ie, iu = (r.indices[k]["mean"] for k in ("int_alpha_sq", "ise_ey", "int_u2_sq"))
        lines.append(
            f"| {r.rate:g} Hz | {motors} | {choice} | {r.runs} | {r.diverged} | {r.unsettled} | {ia:.4g} | {ie:.4g} "
            f"| {iu:.4g} | {r.indices['peak_u2_first_second']['mean']:.3g} |"
        )
    return "\n".join(lines) + "\n"


def study_scenario(scenario: Scenario | None) -> Scenario:
    """The study's scenario: ``scenario`` (default design.toml's) at the RK4 step DT unless it gives its own dt."""
    scenario = Scenario() if scenario is None else scenario
    return scenario if scenario.dt is not None else scenario.replace(dt=DT)


def flight_computer_study(
    controllers=("adrc", "smc"),
    runs=100,
    seed=1,
    *,
    scenario=None,
    implementation=None,
    gains_override=None,
    rates=RATES,
    motors=MOTORS,
    limits_override=None,
    threads=None,
    progress=False,
    generated=None,
) -> list:
    """Monte Carlo of Section 4 (crosswind seeds ``run_seed(seed, i)``) for every controller, rate and configuration.

    Parameters
    ----------
    controllers : sequence of str
    runs, seed : int
        Runs a configuration, and the seed of their crosswind and noise streams.
    scenario : pvtol.Scenario, optional
        Default design.toml's at dt = DT (``study_scenario``).
    implementation : pvtol.Implementation, optional
        The base of every configuration (``configurations``): e.g. the zoh discretization or a delay;
        default the ideal loop's fields.
    gains_override : dict, optional
        Gains of the ADRC variants (a tuned gains file); the sliding mode keeps its own.
    rates : sequence of float
        Sample rates (Hz).
    motors : (float, float)
        The motor lags (s) of the configurations (``configurations``).
    limits_override : dict, optional
        Entries replacing the study's actuator ``limits``.
    threads, progress, generated
        As for ``pvtol.montecarlo``.

    Returns
    -------
    list of Row
        The ideal loop first for each controller (at the same dt), then every rate and configuration.
    """
    gen = generated or default_generated()
    scn = study_scenario(scenario)
    rows = []
    for c in controllers:
        over = gains_override if c.startswith("adrc") else None
        mc = montecarlo(
            c,
            runs=runs,
            seed=seed,
            scenario=scn,
            implementation=Implementation(),
            threads=threads,
            progress=progress,
            generated=gen,
            gains_override=over,
        )
        rows.append(_row(c, None, "ideal (continuous)", mc))
        for rate in rates:
            for name, impl in configurations(gen, rate, implementation, motors, limits_override).items():
                mc = montecarlo(
                    c,
                    runs=runs,
                    seed=seed,
                    scenario=scn,
                    implementation=impl,
                    threads=threads,
                    progress=progress,
                    generated=gen,
                    gains_override=over,
                )
                rows.append(_row(c, rate, name, mc))
    return rows


def _row(controller, rate, name, mc) -> Row:
    sm = mc.summary
    return Row(
        controller,
        rate,
        name,
        len(mc.runs["diverged"]),
        sm["diverged"],
        sm["below_ground"],
        {k: {"mean": s["mean"], "p95": s["p95"], "worst": s["worst"]} for k, s in sm["indices"].items()},
        sm.get("unsettled") or 0,
    )


def switching_rate(u2: np.ndarray, t: np.ndarray) -> float:
    """Sign changes of u_2 per second over the samples ``t``."""
    s = np.sign(u2)
    return float(np.count_nonzero(s[1:] * s[:-1] < 0) / (t[-1] - t[0]))


def chattering_study(
    controller="smc",
    rates=RATES,
    seed=1,
    window=(12.0, 18.0),
    generated=None,
    *,
    scenario=None,
    implementation=None,
) -> list:
    """What a sampled sign law does to u_2: its switching rate and rms on the plateau, and the indices.

    Returns dicts (rate, switching per s, rms u_2, int_u2_sq, int_alpha_sq, ise_ey, diverged), the
    continuous loop (rate None) first; ``window`` is the part of the plateau examined (s).
    ``scenario`` (default ``study_scenario``) and ``implementation`` (default the ideal loop; its
    sample period replaced by each rate) are the study's base; the rate-None row is the ideal loop.
    """
    gen = generated or default_generated()
    scn = study_scenario(scenario)
    base = Implementation() if implementation is None else implementation
    out = []
    for rate in (None, *rates):
        r = simulate(
            controller,
            wind_seed=run_seed(seed, 0),
            scenario=scn,
            generated=gen,
            implementation=Implementation() if rate is None else base.replace(sample_period=1 / rate),
        )
        on = (r.t >= window[0]) & (r.t <= window[1])
        u2 = r.u[on, 1]
        out.append(
            {
                "rate": rate,
                "switching_per_s": switching_rate(u2, r.t[on]),
                "rms_u2": float(np.sqrt(np.mean(u2**2))),
                "diverged": r.metrics["diverged"],
                **{k: r.metrics[k] for k in ("int_u2_sq", "int_alpha_sq", "ise_ey")},
            }
        )
    return out


def bandwidth_study(
    omega_alpha=(15.0, 20.0, 40.0),
    omega_F3=(0.25, 0.5, 1.0),
    rate=200,
    seeds=8,
    seed=1,
    window=(12.0, 18.0),
    generated=None,
    *,
    scenario=None,
    implementation=None,
) -> list:
    """What the observer bandwidth costs under noise: u_2's variance and int alpha^2 against omega_n of the
    alpha and F3 observers, adrc at ``rate`` Hz with the SENSORS noise, mean over ``seeds`` crosswind seeds.

    Returns dicts (omega_n_alpha, omega_n_F3, var_u2 on the plateau ``window``, int_alpha_sq, ise_ey,
    diverged runs), with and without noise (``noise`` True/False). ``scenario`` (default
    ``study_scenario``) and ``implementation`` (default the ideal loop; its sample period set to
    1/``rate``, and with noise its noise and quantization to the study's) are the study's base.
    """
    gen = generated or default_generated()
    scn = study_scenario(scenario)
    base = Implementation() if implementation is None else implementation
    out = []
    for wa in omega_alpha:
        for wf in omega_F3:
            for noisy in (False, True):
                var, ia, ie, div = [], [], [], 0
                impl = base.replace(
                    sample_period=1 / rate, **({"noise": SENSORS, "quantization": QUANTIZATION} if noisy else {})
                )
                for i in range(seeds):
                    r = simulate(
                        "adrc",
                        wind_seed=run_seed(seed, i),
                        scenario=scn,
                        generated=gen,
                        implementation=impl,
                        gains_override={"omega_n_alpha": wa, "omega_n_F3": wf},
                    )
                    div += bool(r.metrics["diverged"])
                    on = (r.t >= window[0]) & (r.t <= window[1])
                    var.append(float(np.var(r.u[on, 1])) if on.any() else math.nan)
                    ia.append(r.metrics["int_alpha_sq"])
                    ie.append(r.metrics["ise_ey"])
                out.append(
                    {
                        "omega_n_alpha": wa,
                        "omega_n_F3": wf,
                        "noise": noisy,
                        "var_u2": float(np.mean(var)),
                        "int_alpha_sq": float(np.mean(ia)),
                        "ise_ey": float(np.mean(ie)),
                        "diverged": div,
                    }
                )
    return out


def render(rows, chatter, bandwidth) -> str:
    """The three studies as Markdown tables."""
    lines = [
        "### Section 4 under implementation models (Monte Carlo over crosswind seeds)",
        "",
        "| controller | rate | configuration | runs | diverged | int_alpha_sq mean | p95 | ise_ey mean | p95 "
        "| int_u2_sq mean |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ia, ie, iu = r.indices["int_alpha_sq"], r.indices["ise_ey"], r.indices["int_u2_sq"]
        rate = "continuous" if r.rate is None else f"{r.rate:g} Hz"
        lines.append(
            f"| {r.controller} | {rate} | {r.configuration} | {r.runs} | {r.diverged} | {ia['mean']:.4g} "
            f"| {ia['p95']:.4g} | {ie['mean']:.4g} | {ie['p95']:.4g} | {iu['mean']:.4g} |"
        )
    lines += [
        "",
        "### The sampled sign law (smc, one crosswind seed, plateau 12-18 s)",
        "",
        "| rate | u_2 sign changes per s | rms u_2 (N m) | int_u2_sq | int_alpha_sq | ise_ey | diverged |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in chatter:
        rate = "continuous (every RK4 stage)" if c["rate"] is None else f"{c['rate']:g} Hz"
        lines.append(
            f"| {rate} | {c['switching_per_s']:.0f} | {c['rms_u2']:.3g} | {c['int_u2_sq']:.4g} "
            f"| {c['int_alpha_sq']:.4g} | {c['ise_ey']:.4g} | {c['diverged']} |"
        )
    lines += [
        "",
        "### Observer bandwidth under noise (adrc, 200 Hz, mean over seeds)",
        "",
        "| omega_n_alpha | omega_n_F3 | noise | var u_2 on the plateau (N^2 m^2) | int_alpha_sq | ise_ey | diverged |",
        "|---|---|---|---|---|---|---|",
    ]
    for b in bandwidth:
        lines.append(
            f"| {b['omega_n_alpha']:g} | {b['omega_n_F3']:g} | {'yes' if b['noise'] else 'no'} "
            f"| {b['var_u2']:.4g} | {b['int_alpha_sq']:.4g} | {b['ise_ey']:.4g} | {b['diverged']} |"
        )
    return "\n".join(lines) + "\n"
