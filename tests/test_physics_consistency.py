"""Independent physics checks between generated functions (not each against its own sympy source).

* ``reduced_model`` (18)-(24) is ``plant_ode`` with u_1 = sqrt(r_1^2 + r_2^2) and
  alpha = atan2(r_2, r_1): the reduced model assumes alpha = alpha_d.
* The plant part (first entries) of every closed loop's xdot is ``plant_ode``
  driven by the loop's own control law (``controller_<c>``), for every
  controller the manifest lists, with the controller's model p_model apart
  from the plant's p: the law sees p_model only, the plant p only.

Tolerance 1e-12 relative to the size of the entries: the same quantity
computed by different expression trees, in double precision.
"""

import numpy as np

N_STATES = 100


def _close(a, b, what):
    scale = max(1.0, np.abs(b).max())
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * scale, err_msg=what)


def test_reduced_model_is_plant_under_18(case):
    gen = case.gen
    red, plant = gen.load("reduced_model"), gen.load("plant_ode")
    plant_names = ["x_v", "y_v", "alpha", "theta", "dx_v", "dy_v", "dalpha", "dtheta"]
    # the reduced state (x_1, x_2, y_1, y_2, theta_1, theta_2) in plant_ode's names
    reduced_names = ["x_v", "dx_v", "y_v", "dy_v", "theta", "dtheta"]
    pick = [plant_names.index(n) for n in reduced_names]
    rng = np.random.default_rng(18)
    for _ in range(N_STATES):
        p = case.p * rng.uniform(0.8, 1.2, case.p.size)
        x = rng.uniform(-1, 1, 8)
        r = np.array([rng.uniform(0.2, 3.0) * p[case.gen.parameter_names().index("g")], rng.uniform(-5, 5)])
        d = rng.uniform(-1, 1, 3)
        x[plant_names.index("alpha")] = np.arctan2(r[1], r[0])
        u = [np.hypot(r[0], r[1]), rng.uniform(-10, 10)]  # u_2 drives alpha only
        want = np.array(plant(x, u, d, p)).ravel()[pick]
        got = np.array(red(x[pick], r, d, p)).ravel()
        _close(got, want, f"reduced_model at x={x}, r={r}")


def _controller_args(fn, x, n_plant, names, t, p_model, k):
    plant = x[:n_plant]
    values = {
        "x": plant,
        "z": plant[[names.index(n) for n in ("x_v", "y_v", "alpha", "theta")]],
        "xo": x[n_plant:],
        "t": t,
        "p_model": p_model,
        "k": k,
    }
    return [values[n] for n in fn.name_in()]


def test_closed_loop_plant_part_is_plant_ode(case):
    import pvtol

    gen = case.gen
    plant = gen.load("plant_ode")
    rng = np.random.default_rng(3)
    controllers = gen.controller_names()
    assert {"adrc", "adrc-printed", "smc"} <= set(controllers)
    for c in controllers:
        info = gen.controller(c)
        n_plant = gen.plant_states(c)
        tag = info["function"].removeprefix("closed_loop_")
        loop, law = gen.load(info["function"]), gen.load(f"controller_{tag}")
        k0 = pvtol.core.gains.default_gains(gen, c, case.p)
        for _ in range(N_STATES // 4):
            x = rng.uniform(-0.5, 0.5, loop.size1_in("x"))
            t, d = rng.uniform(0, 30), rng.uniform(-1, 1, 3)
            pm = case.p * rng.uniform(0.7, 1.3, case.p.size)  # the controller's (wrong) model
            u = np.array(law(*_controller_args(law, x, n_plant, info["state_names"], t, pm, k0))).ravel()
            want = np.array(plant(x[:n_plant], u, d, case.p)).ravel()
            got = np.array(loop(x=x, t=t, d=d, p=case.p, p_model=pm, k=k0)["xdot"]).ravel()[:n_plant]
            _close(got, want, f"{c}: closed-loop plant part at x={x}, t={t}")
