"""The sampled-data closed loop as one RK4 step of the plant: CasADi functions shared by generator and runtime.

A flight computer samples at t_k = k T_s: it reads the measurements (with
their noise and quantization), computes u_k from its observer state
(``sampled_law_<c>``), advances its observers by one discrete step

    xo_{k+1} = Phi xo_k + Gamma_m m_k + Gamma_0 nu_k + Gamma_1 nu_{k-1}

(Phi and the Gammas from a discretization of ``observer_matrices_<c>``, see
pvtol/core/implementation.py), and holds u_k: it reaches the actuators
``delay`` after t_k, u_{k-1} acting until then. The actuators clip the command
to their limits and follow it with a first-order lag (rate-limited), which the
controller does not know. The plant is integrated by fixed-step RK4 with dt
dividing T_s, the input it receives held over each step.

So that one function serves every sample period and delay, the sampling is a
schedule of flags in the per-step input ``d`` (``D_ROWS``): the wind, the noise
added at the step's sample, and whether the step starts with a sample, with the
delayed command taking over before or after it, and whether it is the first.
The implementation's numbers (the discrete observer, lags, limits, quantization
steps) follow the gains in ``k`` (``kq = (k, q)``, ``Q_LAYOUT``), so that the
step has the continuous step's signature, ``(xa, t, d, p, p_model, kq, dt)``,
and every chunked function of pvtol/contract/rk4.py (monitored step, trajectory,
index fold) and every driver of the runtime apply to it unchanged.

The state xa is (plant, observers, actuators, held commands and the actuators'
target, last observer inputs, the controller's actuator model, held signals,
index integrals) (``state_names``).
"""

from __future__ import annotations

import casadi as ca

from . import rk4

#: rows of the per-step input d: the wind, the measurement noise added at a sample, and the schedule
D_ROWS = (
    "d_x",
    "d_y",
    "d_alpha",
    "noise_x_v",
    "noise_y_v",
    "noise_alpha",
    "noise_theta",
    "sample",
    "switch_before",
    "switch_after",
    "first",
)
#: the measured channels, in the order of the noise and quantization entries
CHANNELS = ("x_v", "y_v", "alpha", "theta")
#: the implementation's numbers after the discrete observer's entries in q: (name, entries). The plant's
#: actuators (inv_tau .. f_max: a box or rotors, lags per input or per rotor), the quantization, then the
#: controller's own: whether its observers take
#: the applied input and start at the measurements (the current estimator is its gain L, zero otherwise); its
#: model of the actuators
#: (the limits it knows, which inputs it models lagged, and per input the lag model's coefficients
#: MODEL_LAG over one period)
Q_TAIL = (
    ("inv_tau", 2),
    ("lagged", 2),
    ("u1_min", 1),
    ("u1_max", 1),
    ("u2_max", 1),
    ("rate_max", 2),
    ("rotors", 1),
    ("mixer", 2),
    ("moment_arm", 1),
    ("f_max", 1),
    ("quantization", 4),
    ("observer_applied", 1),
    ("observer_measured_start", 1),
    ("model_u1_min", 1),
    ("model_u1_max", 1),
    ("model_u2_max", 1),
    ("model_rotors", 1),
    ("model_mixer", 2),
    ("model_moment_arm", 1),
    ("model_f_max", 1),
    ("model_lagged", 2),
    ("model_lag", 12),
)
#: the flags of the mixer in q (``mix``): (thrust priority, clip each rotor); neither: attitude priority
MIXER_FLAGS = {"attitude": (0.0, 0.0), "thrust": (1.0, 0.0), "clip": (0.0, 1.0)}
#: the controller's lag model of one input over a period [t_k, t_k + T_s), the command c_{k-1} driving it until
#: the delay, c_k after: a_{k+1} = phi a_k + g_0 c_k + g_1 c_{k-1}, and its mean output over the period
#: mean_k = s a_k + s_0 c_k + s_1 c_{k-1} (pvtol.core.implementation.lag_model)
MODEL_LAG = ("phi", "g_0", "g_1", "s", "s_0", "s_1")
#: the observers' discrete matrices in q, on the manifest's patterns (L: the current estimator's gain)
PATTERNS = ("Phi", "Gamma_m", "Gamma_0", "Gamma_1", "L")
#: the controller's actuator model's state: its lagged output a and the last clipped command c, per input
MODEL_STATE = ("model_u_1", "model_u_2", "model_c_1_last", "model_c_2_last")


def q_layout(observer: dict) -> list:
    """(name, entries) of q: the discrete observer's matrices on their patterns (PATTERNS), then Q_TAIL.

    ``observer`` is the manifest's ``sampled`` entry of a controller: its ``patterns`` give the
    structural non-zeros (row, column) of Phi, Gamma_m, Gamma_0, Gamma_1 and L (empty without observer).
    """
    pat = observer["patterns"]
    return [(n, len(pat[n])) for n in PATTERNS] + list(Q_TAIL)


def q_size(observer: dict) -> int:
    """Entries of q (``q_layout``)."""
    return sum(n for _, n in q_layout(observer))


def state_names(plant_names, entry: dict) -> list:
    """Names of the entries of the sampled loop's state xa before its index integrals (``entry``: manifest's
    ``sampled``)."""
    nu = entry["nu_names"]
    return (
        list(plant_names)
        + list(entry["observer_names"])
        + ["actuator_u_1", "actuator_u_2"]
        + ["u_1_acting", "u_2_acting", "u_1_next", "u_2_next", "actuator_target_1", "actuator_target_2"]
        + [f"{n}_last" for n in nu]
        + (list(MODEL_STATE) if entry["observer_names"] else [])
        + [f"{n}_held" for n in entry["output_names"]]
    )


def _split(v, sizes):
    out, i = [], 0
    for n in sizes:
        out.append(v[i : i + n])
        i += n
    return out


def _on_pattern(values, pattern, shape):
    """The SX matrix of ``shape`` with ``values`` at the (row, column) entries of ``pattern``, zero elsewhere."""
    rows, cols = shape
    m = ca.SX.zeros(rows, cols)
    for i, (r, c) in enumerate(pattern):
        m[r, c] = values[i]
    return m


def _sat(v, lo, hi):
    return ca.fmin(ca.fmax(v, lo), hi)


def mix(u, arm, f_max, mixer):
    """The rotor thrusts (f_1, f_2) in [0, f_max] that give the command u = (u_1, u_2) as closely as the mixer does.

    u_1 = f_1 + f_2 and u_2 = arm (f_2 - f_1): the sum s = u_1 and the difference e = u_2 / arm. ``mixer`` =
    (thrust, clip) flags (MIXER_FLAGS): attitude priority (neither) keeps e, clipped to [-f_max, f_max], and
    clips s to [|e|, 2 f_max - |e|], the sums both rotors can give with that difference; thrust priority keeps
    s, clipped to [0, 2 f_max], and clips e to what is left, |e| <= min(s, 2 f_max - s); clip clips each rotor
    of the unconstrained split alone. Within the limits all three give the split itself.
    """
    s, e = u[0], u[1] / arm
    thrust, clip = mixer[0], mixer[1]
    e_att = _sat(e, -f_max, f_max)
    s_att = _sat(s, ca.fabs(e_att), 2 * f_max - ca.fabs(e_att))
    s_thr = _sat(s, 0, 2 * f_max)
    room = ca.fmin(s_thr, 2 * f_max - s_thr)
    e_thr = _sat(e, -room, room)
    s_k = ca.if_else(thrust > 0, s_thr, s_att)
    e_k = ca.if_else(thrust > 0, e_thr, e_att)
    kept = ca.vertcat((s_k - e_k) / 2, (s_k + e_k) / 2)
    split = ca.vertcat(_sat((s - e) / 2, 0, f_max), _sat((s + e) / 2, 0, f_max))
    return ca.if_else(clip > 0, split, kept)


def unmix(f, arm):
    """(u_1, u_2) = (f_1 + f_2, arm (f_2 - f_1)) of the rotor thrusts f."""
    return ca.vertcat(f[0] + f[1], arm * (f[1] - f[0]))


def _quantized(z, step):
    """``z`` rounded to the nearest multiple of ``step`` where step > 0, ``z`` itself where step is 0."""
    return ca.if_else(step > 0, step * ca.floor(z / ca.if_else(step > 0, step, 1) + 0.5), z)


class Parts:
    """The generated functions of one sampled loop and their sizes (from the manifest's ``sampled`` entry)."""

    def __init__(self, plant, law, integrands, entry: dict, n_plant: int, n_k: int, applied=None):
        self.plant, self.law, self.integrands, self.entry = plant, law, integrands, entry
        self.applied = applied
        self.n_plant, self.n_k = n_plant, n_k
        self.n_o = len(entry["observer_names"])
        self.n_m, self.n_nu, self.n_y = len(entry["m_names"]), len(entry["nu_names"]), len(entry["output_names"])
        self.n_a = len(MODEL_STATE) if self.n_o else 0
        if self.n_o and applied is None:
            raise ValueError("Parts: a loop with observers needs its applied-input function (sampled_applied_<c>)")
        self.n_z = law.size1_in("z")
        self.n_L = integrands.size1_out("L")
        self.n_x = self.n_plant + self.n_o + 2 + 6 + self.n_nu + self.n_a + self.n_y
        self.i_alpha_d = entry["output_names"].index("alpha_d")
        # the applied input reads the law's r_2delta from its held signals
        self.i_r_2 = entry["output_names"].index("r_2") if self.n_o else None
        self.measured = [list(entry["reads"]).index(c) for c in CHANNELS]


def _stage_rhs(parts: Parts, x, a, u_cmd, alpha_d, tau, d, p, k, inv_tau, lagged, rate, rotors, arm):
    """(plant state, actuators, index integrals)' at one RK4 stage, the actuators' target ``u_cmd`` held (the
    clipped command of the box, or the rotor thrusts of the mixer: then the actuators are the rotors)."""
    out = ca.if_else(lagged > 0, a, u_cmd)
    u_plant = ca.if_else(rotors > 0, unmix(out, arm), out)
    xdot = parts.plant(x, u_plant, d, p)
    adot = ca.if_else(lagged > 0, _sat((u_cmd - a) * inv_tau, -rate, rate), 0)
    L = parts.integrands(x, u_plant, tau, alpha_d, k)
    return ca.vertcat(xdot, adot, L), u_plant


def _sample(parts: Parts, x_meas, noise, xo, nu_last, model, t, pm, k, q, first):
    """The controller at a sample: measurements with noise and quantization, the law, the discrete observers.

    Returns (u_k, xo_{k+1}, nu_k, y_k, model_{k+1}, f_k), f_k the rotor commands. ``x_meas`` holds the plant
    state entries the law reads
    (``reads``: the positions for ADRC, every state for the sliding mode), ``noise`` the noise
    of CHANNELS, ``model`` the actuator model's state (MODEL_STATE), ``first`` 1 at the first sample
    (nu_{k-1} := nu_k: there is no earlier one).

    With q's flags (pvtol/core/implementation.py says what each does):

    * ``observer_measured_start``: at the first sample the states that estimate a measured output m_j
      (the manifest's ``estimates``) start at m_j, the rest as they are (zero);
    * the current estimator (q's L non-zero): the law reads xo corrected with this sample, xo + L (m - C xo),
      m of the corrected xo (in two stages, the manifest's ``m_dependent`` second), and the period predicts
      from it (q's Phi and Gamma_m then of the observers' model, Gamma_m its known inputs); otherwise (L = 0)
      the law reads xo and the period corrects, Phi xo + Gamma_m m (the predictive form);
    * ``observer_applied``: the observers take nu as the controller's actuator model says the input
      reaches the plant (``sampled_applied_<c>`` of the modelled input): the command clipped to the
      limits it knows, through its lag model where it has one (then the model's mean output over the
      period, which holds the delay in it), else with the delay split of the discretization.
    """
    z = [x_meas[i] for i in range(parts.n_z)]
    for j, i in enumerate(parts.measured):
        z[i] = _quantized(x_meas[i] + noise[j], q["quantization"][j])
    z = ca.vertcat(*z)
    if not parts.n_o:
        u_k, _, nu_k, y_k = parts.law(z, xo, t, pm, k)
        return u_k, xo, nu_k, y_k, model, _rotor_commands(u_k, q)[1]
    pat, est = parts.entry["patterns"], sorted(parts.entry["estimates"])
    dep = set(parts.entry["m_dependent"])
    gain = _on_pattern(q["L"], pat["L"], (parts.n_o, parts.n_m))
    on_gain = {(r, j) for r, j in pat["L"]}
    # flags of the first sample as selects, not products: a kernel's steps with first = 0 fold them away
    start = ca.if_else(first, q["observer_measured_start"], 0)
    estimate_of = {i: j for j, i in est}
    second = [r for r in range(parts.n_o) if any((r, j) in on_gain for j in dep)]
    first_rows = [r for r in range(parts.n_o) if r not in second]

    def stage(x, m, which):
        """x with the rows ``which`` started (at the first sample, where asked) and corrected by the current
        estimator's gain, x + L (m - C x) there (L is zero in the predictive form: x itself, bit for bit)."""
        x = [x[r] for r in range(parts.n_o)]
        for r in which:
            if r in estimate_of:
                x[r] = ca.if_else(start, m[estimate_of[r]], x[r])
        out = list(x)
        for r in which:
            out[r] = x[r] + sum(gain[r, j] * (m[j] - x[i]) for j, i in est if (r, j) in on_gain)
        return ca.vertcat(*out)

    # stage 1: the outputs that read no observer state (e_1y, F_1, F_3) start and correct their rows; stage 2:
    # the others (e_1alpha) read the rows of stage 1 (alpha_d of the corrected outer loops), then start and
    # correct theirs (derive/control/sampled.py checks the structure). The law's outer part is the same
    # expression in stage 2 and in the law that follows: computed once (ca.cse)
    x_1 = stage(xo, parts.law(z, xo, t, pm, k)[1], first_rows)
    x_used = stage(x_1, parts.law(z, x_1, t, pm, k)[1], second)
    u_k, m_k, nu_cmd, y_k = parts.law(z, x_used, t, pm, k)
    # the controller's model of its actuators: clipped to the box it knows, or mixed to its model of the rotors
    # (the rotor commands f_k: the flight code's output), then its lag model
    f_mixed, f_k = _rotor_commands(u_k, q)
    box = ca.vertcat(
        _sat(u_k[0], q["model_u1_min"], q["model_u1_max"]), _sat(u_k[1], -q["model_u2_max"], q["model_u2_max"])
    )
    c_k = ca.if_else(q["model_rotors"] > 0, unmix(f_mixed, q["model_moment_arm"]), box)
    a = ca.if_else(first, c_k, model[0:2])
    c_prev = ca.if_else(first, c_k, model[2:4])
    lag = [q["model_lag"][6 * i : 6 * i + 6] for i in range(2)]
    mean = ca.vertcat(*[lag[i][3] * a[i] + lag[i][4] * c_k[i] + lag[i][5] * c_prev[i] for i in range(2)])
    a_next = ca.vertcat(*[lag[i][0] * a[i] + lag[i][1] * c_k[i] + lag[i][2] * c_prev[i] for i in range(2)])
    u_model = ca.vertcat(*[ca.if_else(q["model_lagged"][i], mean[i], c_k[i]) for i in range(2)])
    applied = q["observer_applied"]
    nu_applied = parts.applied(nu_cmd, u_k, y_k[parts.i_r_2], pm, u_model)
    nu_k = ca.if_else(applied, nu_applied, nu_cmd)
    # nu_{k-1} of the delay split; an input through the lag model is the period's mean already
    whole = [ca.if_else(first, 1, applied * q["model_lagged"][i]) for i in parts.entry["nu_inputs"]]
    nu_prev = ca.vertcat(*[ca.if_else(whole[j] > 0, nu_k[j], nu_last[j]) for j in range(parts.n_nu)])
    xo_next = (
        ca.mtimes(_on_pattern(q["Phi"], pat["Phi"], (parts.n_o, parts.n_o)), x_used)
        + ca.mtimes(_on_pattern(q["Gamma_m"], pat["Gamma_m"], (parts.n_o, parts.n_m)), m_k)
        + ca.mtimes(_on_pattern(q["Gamma_0"], pat["Gamma_0"], (parts.n_o, parts.n_nu)), nu_k)
        + ca.mtimes(_on_pattern(q["Gamma_1"], pat["Gamma_1"], (parts.n_o, parts.n_nu)), nu_prev)
    )
    return u_k, xo_next, nu_k, y_k, ca.vertcat(a_next, c_k), f_k


def _rotor_commands(u_k, q):
    """(mixed, f_k): the controller's model of the rotors' thrusts for u_k (``mix`` with its f_max and the plant's
    mixer and arm), and the rotor commands the flight code returns: those with rotors, the plain split
    ((u_1 - u_2/a)/2, (u_1 + u_2/a)/2) with the box."""
    arm = q["model_moment_arm"]
    mixed = mix(u_k, arm, q["model_f_max"], q["model_mixer"])
    split = ca.vertcat(u_k[0] - u_k[1] / arm, u_k[0] + u_k[1] / arm) / 2
    return mixed, ca.if_else(q["model_rotors"] > 0, mixed, split)


def _q_entries(parts: Parts, qv) -> dict:
    """The entries of the implementation vector ``qv`` by name (``q_layout``)."""
    layout = q_layout(parts.entry)
    return dict(zip([n for n, _ in layout], _split(qv, [n for _, n in layout])))


def controller_step(parts: Parts, name: str) -> ca.Function:
    """The controller alone at one sample, as the sampled step runs it: the flight code's step.

    ``name(z, noise, xo, nu_last, model, t, p_model, k, first) -> (u, xo_next, nu, y, model_next, f)``, z the
    plant state entries the law reads (before noise), model the actuator model's state (MODEL_STATE; empty
    without observer), k the gains then q, f the rotor commands (f_1, f_2) of the controller's actuator model.
    The same expressions as the sampled step's sample, so that code generated from it computes the
    simulation's bits.
    """
    z = ca.SX.sym("z", parts.n_z)
    noise = ca.SX.sym("noise", len(CHANNELS))
    xo, nu_last = ca.SX.sym("xo", parts.n_o), ca.SX.sym("nu_last", parts.n_nu)
    model = ca.SX.sym("model", parts.n_a)
    t, first = ca.SX.sym("t"), ca.SX.sym("first")
    pm = ca.SX.sym("p_model", parts.law.size1_in("p_model"))
    kq = ca.SX.sym("k", parts.n_k + sum(n for _, n in q_layout(parts.entry)))
    q = _q_entries(parts, kq[parts.n_k :])
    out = _sample(parts, z, noise, xo, nu_last, model, t, pm, kq[: parts.n_k], q, first)
    # one common-subexpression pass over every output: the stages' and the law's shared parts computed once
    merged = ca.cse(ca.vertcat(*out))
    out = _split(merged, [o.size1() for o in out])
    return ca.Function(
        name,
        [z, noise, xo, nu_last, model, t, pm, kq, first],
        out,
        ["z", "noise", "xo", "nu_last", "model", "t", "p_model", "k", "first"],
        ["u", "xo_next", "nu", "y", "model_next", "f"],
    )


def _step_symbols(parts: Parts):
    """The symbols of one sampled step, (xa, t, d, p, p_model, kq, dt), and kq's gains and q by name."""
    n_xa = parts.n_x + parts.n_L
    xa, t, dt = ca.SX.sym("xa", n_xa), ca.SX.sym("t"), ca.SX.sym("dt")
    d = ca.SX.sym("d", len(D_ROWS))
    p = ca.SX.sym("p", parts.plant.size1_in("p"))
    pm = ca.SX.sym("p_model", parts.law.size1_in("p_model"))
    kq = ca.SX.sym("k", parts.n_k + sum(n for _, n in q_layout(parts.entry)))
    return (xa, t, d, p, pm, kq, dt), kq[: parts.n_k], _q_entries(parts, kq[parts.n_k :])


def _split_state(parts: Parts, xa):
    """(x, xo, a, u_act, u_next, target, nu_last, model, y_h, L): the parts of the sampled loop's state xa."""
    return _split(xa, [parts.n_plant, parts.n_o, 2, 2, 2, 2, parts.n_nu, parts.n_a, parts.n_y, parts.n_L])


def _after_sample(parts: Parts, xa, t, d, p, k, q, dt, u_act, sampled_out):
    """The rest of one sampled step from the sample's results ``sampled_out`` = (u_k, xo_k, nu_k, y_k, model_k).

    The results are taken where the step starts with a sample; then the actuators and the
    plant over one RK4 step. Returns (xa_next, (held signals, u received)).
    """
    x, xo, a, _, u_next, target, nu_last, model, y_h, L = _split_state(parts, xa)
    sample, switch_after, first = d[7], d[9], d[10]
    u_k, xo_k, nu_k, y_k, model_k = sampled_out[:5]
    if parts.n_o:
        xo = ca.if_else(sample, xo_k, xo)
        nu_last = ca.if_else(sample, nu_k, nu_last)
        model = ca.if_else(sample, model_k, model)
    u_next = ca.if_else(sample, u_k, u_next)
    y_h = ca.if_else(sample, y_k, y_h)
    # without delay the new command acts at once
    u_act = ca.if_else(switch_after, u_next, u_act)
    # the actuators' target: the command clipped to the box, or mixed to rotor thrusts in [0, f_max], computed
    # where the acting command changes and held (a kernel's steps between the switches fold it away); a
    # first-order lag (rate-limited) of each input or rotor from the first command
    box = ca.vertcat(_sat(u_act[0], q["u1_min"], q["u1_max"]), _sat(u_act[1], -q["u2_max"], q["u2_max"]))
    new_target = ca.if_else(q["rotors"] > 0, mix(u_act, q["moment_arm"], q["f_max"], q["mixer"]), box)
    u_cmd = ca.if_else(ca.if_else(d[8] > 0, 1, switch_after), new_target, target)
    a = ca.if_else(first, u_cmd, a)
    alpha_d = y_h[parts.i_alpha_d]

    def f(z_, tau):
        return _stage_rhs(
            parts,
            z_[: parts.n_plant],
            z_[parts.n_plant : parts.n_plant + 2],
            u_cmd,
            alpha_d,
            tau,
            d[0:3],
            p,
            k,
            q["inv_tau"],
            q["lagged"],
            q["rate_max"],
            q["rotors"],
            q["moment_arm"],
        )

    s0 = ca.vertcat(x, a, L)
    k1, u_recv = f(s0, t)
    k2 = f(s0 + dt / 2 * k1, t + dt / 2)[0]
    k3 = f(s0 + dt / 2 * k2, t + dt / 2)[0]
    k4 = f(s0 + dt * k3, t + dt)[0]
    s1 = s0 + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    n_p = parts.n_plant
    nxt = ca.vertcat(s1[:n_p], xo, s1[n_p : n_p + 2], u_act, u_next, u_cmd, nu_last, model, y_h, s1[n_p + 2 :])
    return nxt, ca.vertcat(y_h, u_recv)


def _step_exprs(parts: Parts):
    """The symbols of one sampled step and its results: (inputs, xa_next, (held signals, u received))."""
    syms, k, q = _step_symbols(parts)
    xa, t, d, p, pm, _, dt = syms
    x, xo, _, u_act, u_next, _, nu_last, model, _, _ = _split_state(parts, xa)
    # the delayed command takes over at the sample that follows it (delay = T_s)
    u_act = ca.if_else(d[8], u_next, u_act)
    # the sample (pvtol's flight code runs the same: controller_step)
    out = _sample(parts, x, d[3:7], xo, nu_last, model, t, pm, k, q, d[10])
    nxt, y = _after_sample(parts, xa, t, d, p, k, q, dt, u_act, out)
    return syms, nxt, y


def plant_step(parts: Parts, name: str) -> ca.Function:
    """One sampled step with the sample's results as inputs: the plant side of a software-in-the-loop run.

    ``name(xa, t, d, p, k, dt, u_k, xo_k, nu_k, y_k, model_k) -> (xa_next, y)``: the step of ``step`` with
    the controller's results at the step's sample (``controller_step``: the flight code's) given
    instead of computed, so that [flight code at the samples] + [this at every step] is the
    sampled loop, operation for operation; they are read only where the step has a sample.
    y holds the held signals and the input the plant receives (as ``signals_step``).
    """
    syms, k, q = _step_symbols(parts)
    xa, t, d, p, _, kq, dt = syms
    _, _, _, u_act, u_next, _, _, _, _, _ = _split_state(parts, xa)
    u_act = ca.if_else(d[8], u_next, u_act)
    ins = (
        ca.SX.sym("u_k", 2),
        ca.SX.sym("xo_k", parts.n_o),
        ca.SX.sym("nu_k", parts.n_nu),
        ca.SX.sym("y_k", parts.n_y),
        ca.SX.sym("model_k", parts.n_a),
    )
    nxt, y = _after_sample(parts, xa, t, d, p, k, q, dt, u_act, ins)
    return ca.Function(
        name,
        [xa, t, d, p, kq, dt, *ins],
        [nxt, y],
        ["xa", "t", "d", "p", "k", "dt", "u_k", "xo_k", "nu_k", "y_k", "model_k"],
        ["xa_next", "y"],
    )


def step(parts: Parts, name: str) -> ca.Function:
    """One sampled step: ``name(xa, t, d, p, p_model, k, dt) -> xa_next`` (k: the gains, then q)."""
    syms, nxt, _ = _step_exprs(parts)
    return ca.Function(name, list(syms), [ca.cse(nxt)], rk4._STEP_NAMES, ["xa_next"])


def signals_step(parts: Parts, state_names, position_bound: float, rate_bound: float, name: str) -> ca.Function:
    """As rk4.signals_step: acc = (xa, y, SIGNALS_MONITOR), y the held signals and the input the plant receives."""
    (xa, *rest), nxt, y = _step_exprs(parts)
    n_xa = xa.size1()
    acc = ca.SX.sym("acc", n_xa + y.size1() + len(rk4.SIGNALS_MONITOR))
    alive, max_x, max_th, min_y = (acc[n_xa + y.size1() + i] for i in range(len(rk4.SIGNALS_MONITOR)))
    live = (alive > 0) * rk4.healthy(nxt, state_names, position_bound, rate_bound)
    out = ca.vertcat(nxt, y, live, *rk4._extremes(nxt, live, (max_x, max_th, min_y), state_names))
    out = ca.cse(ca.substitute(out, xa, acc[:n_xa]))
    return ca.Function(name, [acc, *rest], [out], ["acc", *rk4._STEP_NAMES[1:]], ["acc_next"])


def functions(parts: Parts, tag: str, state_names, position_bound: float, rate_bound: float) -> dict:
    """Every chunked function of the sampled loop, by role, as rk4.functions gives them for the continuous one.

    ``signals`` (the outputs of given states) has no sampled counterpart: the held signals are states.
    """
    st = step(parts, f"sampled_step_{tag}")
    mon = rk4.monitored_step(st, state_names, position_bound, rate_bound, f"sampled_monitored_step_{tag}")
    sig = signals_step(parts, state_names, position_bound, rate_bound, f"sampled_signals_step_{tag}")
    return {
        "step": st,
        "monitored_step": mon,
        "trajectory": rk4.trajectory(st, rk4.CHUNK, f"sampled_trajectory_{tag}"),
        "signals_step": sig,
        "trajectory_signals": rk4.trajectory_signals(sig, rk4.CHUNK, f"sampled_trajectory_signals_{tag}"),
        "indices": rk4.indices(mon, rk4.CHUNK, f"sampled_indices_{tag}"),
    }
