"""pvtol.sweep (pvtol/studies/sweeps/): spec checks, blocks = one batch, the store, sweeps on a local Dask cluster.

The cluster tests run on 127.0.0.1 only: a worker process is killed mid-sweep
(Dask reschedules its tasks; every run is in the dataset exactly once and
equal to pvtol.montecarlo of its point), the driver is killed mid-sweep
(the rerun skips what was written, leaves no partial file), a worker without
a C compiler completes on the CasADi VM, an unreachable scheduler fails fast.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import pvtol
from pvtol.interface import cli
from pvtol.studies.monte_carlo import montecarlo, run_seed, summarize
from pvtol.studies.sweeps import SpecError, SweepDirectoryError, load_spec, read_sweep, sweep
from pvtol.studies.sweeps.store import Store
from pvtol.studies.sweeps.tasks import split

ROOT = Path(__file__).resolve().parent.parent

BASE = {
    "name": "t",
    "controllers": ["adrc"],
    "seeds": 4,
    "scenario": {"horizon": 1.0},
    "axes": {"m_p": {"vary": "plant", "values": [0.25, 0.35]}},
}


def spec(**changes):
    out = {**BASE, **changes}
    return {k: v for k, v in out.items() if v is not None}


# --- blocks -------------------------------------------------------------------------------------------------


def test_blocks_are_the_runs_of_one_batch():
    gen = pvtol.default_generated()
    whole = montecarlo("adrc", runs=20, seed=5, horizon=2.0, threads=1, progress=False)
    parts = [
        montecarlo("adrc", runs=b - a, seed=5, first_run=a, horizon=2.0, threads=1, progress=False)
        for a, b in ((0, 7), (7, 8), (8, 20))
    ]
    for key in whole.runs:
        np.testing.assert_array_equal(np.concatenate([p.runs[key] for p in parts]), whole.runs[key], err_msg=key)
    # run 13 is simulate with wind seed run_seed(5, 13) (the exact kernel is simulate bit for bit)
    one = montecarlo("smc", runs=1, seed=5, first_run=13, horizon=2.0, threads=1, progress=False, math="exact")
    sim = pvtol.simulate("smc", wind_seed=run_seed(5, 13), horizon=2.0, generated=gen)
    for key in ("ise_ey", "int_u2_sq", "max_abs_theta", "min_y"):
        assert one.runs[key][0] == sim.metrics[key], key
    with pytest.raises(ValueError, match="first_run"):
        montecarlo("adrc", runs=1, first_run=-1)


def test_points_vary_plant_model_or_both():
    gen = pvtol.default_generated()
    s = load_spec(
        spec(
            controllers=["adrc", "smc"],
            axes={
                "m_p": {"vary": "plant", "values": [0.2, 0.4]},
                "l_p": {"vary": "model", "range": [0.4, 0.6], "num": 3},
                "m_v": {"vary": "both", "uniform": [0.8, 1.0], "samples": 2, "seed": 3},
                "sigma_1": {"values": [1.5]},
            },
        ),
        gen,
    )
    assert s.n_points == 2 * 2 * 3 * 2 * 1 and s.n_runs == 4 * s.n_points
    pts = list(s.points())
    assert [p.controller for p in pts[:12]] == ["adrc"] * 12 and pts[-1].controller == "smc"
    assert s.axes[1].values == (0.4, 0.5, 0.6)
    drawn = np.sort(np.random.default_rng(3).uniform(0.8, 1.0, 2))
    assert s.axes[2].values == tuple(drawn)
    a = s.arguments(pts[5])
    c = pts[5].coords
    assert a["parameters"] == {"m_p": c["m_p"], "m_v": c["m_v"]}
    assert a["model_parameters"] == {"l_p": c["l_p"], "m_v": c["m_v"]}
    assert a["gains_override"] == {"sigma_1": 1.5} and a["scenario"] == pvtol.Scenario(horizon=1.0, dt=0.01, theta0=0.1)
    tasks = split(load_spec(spec(seeds=10, block=4), gen))
    assert [(t.point, t.first, t.count) for t in tasks] == [
        (0, 0, 4),
        (0, 4, 4),
        (0, 8, 2),
        (1, 0, 4),
        (1, 4, 4),
        (1, 8, 2),
    ]


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"colour": 1}, "unknown key 'colour'"),
        ({"controllers": ["adrc", "pid"]}, "unknown controller 'pid'"),
        ({"seeds": 0}, "seeds = 0"),
        ({"seeds": -3}, "seeds = -3"),
        ({"name": None}, "missing key 'name'"),
        ({"scenario": {"horizon": 1.0, "dtt": 0.1}}, r"\[scenario\]: unknown key 'dtt'"),
        ({"scenario": {"horizon": 1.005}}, "horizon"),
        ({"axes": {"mass": {"values": [1.0]}}}, "unknown axis 'mass'"),
        ({"axes": {"m_p": {"vary": "plant", "values": []}}}, "axes.m_p is empty"),
        ({"axes": {"m_p": {"vary": "plant", "range": [0.1, 0.2], "num": 0}}}, "axes.m_p is empty"),
        ({"axes": {"m_p": {"vary": "plant", "values": [0.3, -0.1]}}}, "m_p = -0.1 is not physical"),
        ({"axes": {"m_p": {"values": [0.3]}}}, "axes.m_p.vary = None"),
        ({"axes": {"m_p": {"vary": "controller", "values": [0.3]}}}, "allowed: plant, model, both"),
        ({"axes": {"m_p": {"vary": "plant", "values": [0.3], "colour": 2}}}, r"\[axes.m_p\]: unknown key 'colour'"),
        ({"axes": {"sigma_1": {"values": [1.0, 0.0]}}}, r"gains_override\['sigma_1'\] = 0.0"),
        ({"axes": {"c_1": {"values": [5.0, 25.0]}}}, r"point 1 \(adrc, c_1 = 25.0\)"),
        ({"controllers": ["adrc", "smc"], "axes": {"omega_n_y": {"values": [1.0]}}}, "not a gain of smc"),
        ({"math": "quick"}, "math = 'quick'"),
        ({"axes": {"m_p": {"vary": "plant", "uniform": [0.2, 0.4], "samples": 3}}}, "needs samples .* and seed"),
    ],
)
def test_bad_spec_is_named_before_anything_runs(changes, message, tmp_path):
    with pytest.raises(SpecError, match=message):
        load_spec(spec(**changes), pvtol.default_generated())
    with pytest.raises(ValueError, match=message):
        sweep(spec(**changes), tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_cli_bad_spec_file(tmp_path, capsys):
    bad = tmp_path / "s.toml"
    bad.write_text('name = "x"\ncontrollers = ["adrc"]\nseeds = 2\n[axes.m_p]\nvary = "plant"\nvalues = []\n')
    assert cli.main(["sweep", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "axes.m_p is empty" in err and "Traceback" not in err
    assert cli.main(["sweep", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "cannot be read" in capsys.readouterr().err
    (tmp_path / "broken.toml").write_text("name = \n")
    assert cli.main(["sweep", str(tmp_path / "broken.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "not valid TOML" in capsys.readouterr().err


def test_store_refuses_another_study_and_moves_on_when_the_spec_changes(tmp_path):
    gen = pvtol.default_generated()
    a = Store(tmp_path, load_spec(spec(), gen), gen)
    a.open()
    b = Store(tmp_path, load_spec(spec(name="other"), gen), gen)
    with pytest.raises(SweepDirectoryError, match=r"holds the sweep 't' \(from <dict>\), not 'other'"):
        b.open()
    c = Store(tmp_path, load_spec(spec(seeds=5), gen), gen)
    c.open()
    assert c.directory != a.directory and c.previous == a.directory.name
    (tmp_path / "plain").mkdir()
    (tmp_path / "plain" / "notes.txt").write_text("x")
    with pytest.raises(SweepDirectoryError, match="not a sweep directory"):
        Store(tmp_path / "plain", load_spec(spec(), gen), gen).open()


def test_store_summary_and_plots_of_blocks_evaluated_in_process(tmp_path, capsys):
    """The store and the figures without a cluster: blocks evaluated here as a worker would."""
    from pvtol.studies.sweeps.tasks import evaluate

    gen = pvtol.default_generated()
    s = load_spec(
        spec(
            controllers=["adrc", "smc"],
            seeds=5,
            block=2,
            axes={
                "m_p": {"vary": "plant", "values": [0.25, 0.35]},
                "l_p": {"vary": "both", "values": [0.45, 0.5, 0.55]},
            },
        ),
        gen,
    )
    store = Store(tmp_path, s, gen)
    store.open()
    points = list(s.points())
    for t in split(s):
        store.write(points[t.point], t, evaluate(s.arguments(points[t.point]), t.first, t.count, gen.fingerprint))
    blocks = [[t for t in split(s) if t.point == p.index] for p in points]
    store.write_summary([store.summary_row(p, blocks[p.index]) for p in points])
    df = read_sweep(tmp_path)
    assert len(df) == 60 and set(zip(df["point"], df["run"])) == {(p, i) for p in range(12) for i in range(5)}
    ref = montecarlo(
        "smc",
        runs=5,
        seed=0,
        horizon=1.0,
        parameters={"m_p": 0.35, "l_p": 0.5},
        model_parameters={"l_p": 0.5},
        threads=1,
        progress=False,
    )
    rows = df[(df["controller"] == "smc") & (df["m_p"] == 0.35) & (df["l_p"] == 0.5)]
    np.testing.assert_array_equal(rows["int_u2_sq"].to_numpy(), ref.runs["int_u2_sq"])
    summ = read_sweep(tmp_path, summary=True)
    row = summ[(summ["controller"] == "smc") & (summ["m_p"] == 0.35) & (summ["l_p"] == 0.5)].iloc[0]
    np.testing.assert_equal(row["int_u2_sq_p95"], ref.summary["indices"]["int_u2_sq"]["p95"])
    assert row["completed"] == ref.summary["completed"] and np.isnan(row["ise_e_alpha_mean"])
    assert cli.main(["sweep-plot", str(tmp_path)]) == 0
    plots = {p.name for p in tmp_path.glob("*/plots/*.png")}
    assert {"heatmap_adrc_ise_ey.png", "heatmap_smc_diverged.png", "distribution_ise_ey.png"} <= plots
    assert "heatmap_smc_ise_e_alpha.png" not in plots
    assert f"{len(plots)} figures written" in capsys.readouterr().out


def test_unreachable_scheduler_fails_fast(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("pvtol.studies.sweeps.run.CONNECT_TIMEOUT", 2)
    with socket.socket() as s:  # a port on loopback that nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=f"tcp://127.0.0.1:{port}.*no Dask scheduler answered"):
        sweep(spec(), tmp_path / "o", scheduler=f"tcp://127.0.0.1:{port}")
    assert time.perf_counter() - t0 < 10
    assert cli.main(["sweep-plot", str(tmp_path / "nothing")]) == 2
    assert "not a sweep directory" in capsys.readouterr().err


# --- on a local cluster -------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cluster():
    from distributed import Client, LocalCluster

    with (
        LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None) as c,
        Client(c) as client,
    ):
        yield c, client


FAULT = {
    "name": "fault",
    "controllers": ["adrc", "smc"],
    "seeds": 400,
    "block": 20,
    "axes": {"m_p": {"vary": "plant", "values": [0.25, 0.35]}},
}


def check_exactly_once(out, s):
    df = read_sweep(out)
    assert len(df) == s["seeds"] * 4
    pairs = set(zip(df["point"], df["run"]))
    assert len(pairs) == len(df) == 4 * s["seeds"]
    assert pairs == {(p, i) for p in range(4) for i in range(s["seeds"])}
    return df


def test_killed_worker_every_run_exactly_once(cluster, tmp_path):
    c, client = cluster
    out = tmp_path / "out"
    pids = client.run(os.getpid)
    results, errors = [], []

    def driver():
        try:
            results.append(sweep(FAULT, out, scheduler=c.scheduler_address, progress=False))
        except Exception as exc:
            errors.append(exc)

    th = threading.Thread(target=driver)
    th.start()
    victim = sorted(pids.values())[0]
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(out.glob("*/runs/p*.parquet"))) < 4:
        time.sleep(0.02)
    written_before = len(list(out.glob("*/runs/p*.parquet")))
    os.kill(victim, signal.SIGKILL)
    th.join(180)
    assert not errors, errors
    res = results[0]
    assert written_before < res.tasks, "the sweep ended before the worker was killed"
    df = check_exactly_once(out, FAULT)
    # every run of a point is pvtol.montecarlo's run of that point (same kernel, same seeds)
    for point, controller, m_p in ((1, "adrc", 0.35), (2, "smc", 0.25)):
        ref = montecarlo(
            controller,
            runs=FAULT["seeds"],
            seed=0,
            threads=2,
            progress=False,
            parameters={"m_p": m_p},
            model_parameters={},
        )
        rows = df[df["point"] == point].sort_values("run")
        assert (rows["controller"] == controller).all() and (rows["m_p"] == m_p).all()
        for key in ("ise_ey", "int_u1_sq", "max_abs_theta", "min_y", "t_end"):
            np.testing.assert_array_equal(rows[key].to_numpy(), ref.runs[key], err_msg=key)
        np.testing.assert_array_equal(rows["diverged"].to_numpy(), ref.runs["diverged"] > 0)
    assert df.loc[df["controller"] == "smc", "ise_e_alpha"].isna().all()
    # the summary is the per-point statistics of the rows
    summ = read_sweep(out, summary=True)
    assert len(summ) == 4 and (summ["runs"] == FAULT["seeds"]).all()
    for _, row in summ.iterrows():
        rows = df[df["point"] == row["point"]]
        keys = [k for k in pvtol.studies.simulation.metric_keys(pvtol.default_generated(), row["controller"])]
        s = summarize({k: rows[k].to_numpy(dtype=float) for k in keys})
        assert row["diverged"] == s["diverged"] == rows["diverged"].sum()
        assert row["completed"] == (~rows["diverged"]).sum()
        np.testing.assert_equal(row["ise_ey_p95"], s["indices"]["ise_ey"]["p95"])
        ok = rows.loc[~rows["diverged"], "ise_ey"].to_numpy()
        np.testing.assert_allclose(row["ise_ey_mean"], ok.mean() if ok.size else np.nan, rtol=1e-12)
    # the nanny restarted the killed worker
    assert victim not in client.run(os.getpid).values()
    # a cluster given by address keeps its workers' logs as they were
    assert not any(client.run(_quieted).values())
    # the same command again: every task skipped, nothing computed
    again = sweep(FAULT, out, scheduler=c.scheduler_address, progress=False)
    assert again.skipped == again.tasks and again.runs_done == 0


def test_killed_worker_of_the_local_cluster_every_run_exactly_once(tmp_path):
    """The local cluster's path (no scheduler address, the cluster started by the sweep): a worker process
    killed mid-sweep, its tasks rescheduled by Dask, every run in the dataset exactly once."""
    import psutil

    out = tmp_path / "out"
    before = {c.pid for c in psutil.Process().children(recursive=True)}
    results, errors = [], []

    def driver():
        try:
            results.append(sweep(FAULT, out, progress=False))
        except Exception as exc:
            errors.append(exc)

    th = threading.Thread(target=driver)
    th.start()
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(out.glob("*/runs/p*.parquet"))) < 4:
        time.sleep(0.02)
    workers = [
        c
        for c in psutil.Process().children(recursive=True)
        if c.pid not in before and "spawn_main" in " ".join(c.cmdline())
    ]
    assert workers, "no worker process of the local cluster found"
    written_before = len(list(out.glob("*/runs/p*.parquet")))
    workers[0].kill()
    th.join(180)
    assert not errors, errors
    assert written_before < results[0].tasks, "the sweep ended before the worker was killed"
    check_exactly_once(out, FAULT)


@pytest.mark.slow
def test_interrupted_driver_resumes_without_partial_rows(cluster, tmp_path):
    c, _ = cluster
    out = tmp_path / "out"
    code = (
        "import pvtol\nif __name__ == '__main__':\n"
        f"    pvtol.sweep({FAULT!r}, {str(out)!r}, workers=2, progress=False)\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen(
        [sys.executable, "-c", code], env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(list(out.glob("*/runs/p*.parquet"))) < 6:
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the driver, its scheduler and its workers: no clean-up at all
        proc.wait()
        proc.stderr.close()
    written = len(list(out.glob("*/runs/p*.parquet")))
    assert 6 <= written < 4 * FAULT["seeds"] // FAULT["block"]
    res = sweep(FAULT, out, scheduler=c.scheduler_address, progress=False)
    assert res.skipped >= written and res.runs_done == res.runs - FAULT["block"] * res.skipped
    check_exactly_once(out, FAULT)
    assert not [p for p in out.rglob(".*")], "temporary files left"


def _quieted() -> bool:
    """On a worker: does its log drop HEARTBEAT_LOST (pvtol.studies.sweeps.run.quiet_shutdown ran there)?"""
    import logging

    from pvtol.studies.sweeps.run import _ClosingHeartbeat

    return any(isinstance(f, _ClosingHeartbeat) for f in logging.getLogger("distributed.worker").filters)


def test_quiet_shutdown_drops_only_the_heartbeat_lost_at_close():
    import logging

    from pvtol.studies.sweeps.run import HEARTBEAT_LOST, _ClosingHeartbeat, quiet_shutdown

    log = logging.getLogger("distributed.worker")
    seen = []

    class Keep(logging.Handler):
        def emit(self, record):
            seen.append(record.getMessage())

    handler, filters = Keep(), list(log.filters)
    log.addHandler(handler)
    try:
        log.error(HEARTBEAT_LOST)
        assert seen == [HEARTBEAT_LOST]  # reported until the sweep is complete: mid-sweep it is a real loss
        quiet_shutdown()
        quiet_shutdown()
        assert sum(isinstance(f, _ClosingHeartbeat) for f in log.filters) == 1
        log.error(HEARTBEAT_LOST)
        log.error("Failed to communicate with scheduler during heartbeat")
        log.warning("another")
        assert seen == [HEARTBEAT_LOST, "Failed to communicate with scheduler during heartbeat", "another"]
    finally:
        log.removeHandler(handler)
        log.filters[:] = filters


def test_worker_without_compiler_completes_on_the_vm(tmp_path, monkeypatch, capsys):
    import distributed

    from pvtol.studies.sweeps.run import quiet_shutdown

    calls, real = [], distributed.Client.run

    def run(self, fn, *args, **kwargs):  # what the driver runs on the workers, in order
        calls.append(fn)
        return real(self, fn, *args, **kwargs)

    monkeypatch.setattr(distributed.Client, "run", run)
    monkeypatch.setenv("PVTOL_CC", str(tmp_path / "no-such-cc"))
    s = spec(controllers=["adrc"], seeds=6, block=3)
    res = sweep(s, tmp_path / "o", workers=1, progress=False)
    assert calls[-1] is quiet_shutdown  # the local cluster's workers, after the last result
    assert res.math == {"casadi-vm": 4}
    assert "4 of 4 tasks ran on the CasADi virtual machine" in capsys.readouterr().err
    df = read_sweep(tmp_path / "o")
    assert (df["math"] == "casadi-vm").all() and len(df) == 12
    monkeypatch.delenv("PVTOL_CC")
    ref = montecarlo(
        "adrc", runs=6, seed=0, horizon=1.0, parameters={"m_p": 0.35}, model_parameters={}, math="exact", progress=False
    )
    np.testing.assert_allclose(df[df["point"] == 1]["ise_ey"].to_numpy(), ref.runs["ise_ey"], rtol=1e-10)


# --- the local cluster's start --------------------------------------------------------------------------------

KILL_AT_START = """\
import os
import signal

MARKER = {marker!r}


def dask_setup(worker):  # a worker preload: runs in each worker process as it starts, before it joins
    if MARKER:
        try:
            os.close(os.open(MARKER, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        except FileExistsError:
            return  # killed once already: this start succeeds
    os.kill(os.getpid(), signal.SIGKILL)  # as the out-of-memory killer would
"""


def _kill_at_start(tmp_path, marker):
    """dask config: a worker preload that kills its worker process as it starts (the first start only, with a
    marker file: the first worker to create it dies; every start, without one), and short waits between the
    attempts (Dask's distributed.comm.retry.delay.min, which the start's retries take)."""
    import distributed  # noqa: F401 - its defaults in dask.config before dask.config.set, which would drop them after

    preload = tmp_path / "kill_at_start.py"
    preload.write_text(KILL_AT_START.format(marker=str(marker) if marker else ""))
    return {"distributed.worker.preload": [str(preload)], "distributed.comm.retry.delay.min": "0.1s"}


def _spec_file(tmp_path, seeds=4):
    path = tmp_path / "spec.toml"
    path.write_text(
        f'name = "t"\ncontrollers = ["adrc"]\nseeds = {seeds}\nblock = 2\n[scenario]\nhorizon = 1.0\n'
        '[axes.m_p]\nvary = "plant"\nvalues = [0.25, 0.35]\n'
    )
    return path


def test_worker_killed_as_the_local_cluster_starts_is_retried(tmp_path, capsys):
    import dask

    marker = tmp_path / "killed-once"
    with dask.config.set(_kill_at_start(tmp_path, marker)):
        status = cli.main(
            ["sweep", str(_spec_file(tmp_path)), "--out", str(tmp_path / "o"), "--workers", "2", "--no-progress"]
        )
    err = capsys.readouterr().err
    assert status == 0, err
    assert marker.exists(), "no worker was killed"
    assert "the local cluster did not start (attempt 1 of 3, 2 worker(s): Nanny failed to start" in err
    assert "was killed by signal 9" in err and "starting it again in 0.1 s with 2 worker(s)" in err
    assert "started at attempt 2 of 3, with 2 worker(s)" in err
    assert "__main__" not in err and "Traceback" not in err
    df = read_sweep(tmp_path / "o")
    assert sorted(zip(df["point"], df["run"])) == [(p, i) for p in range(2) for i in range(4)]
    ref = montecarlo("adrc", runs=4, seed=0, horizon=1.0, parameters={"m_p": 0.35}, model_parameters={}, progress=False)
    np.testing.assert_array_equal(df[df["point"] == 1]["ise_ey"].to_numpy(), ref.runs["ise_ey"])


def test_local_cluster_that_never_starts_is_a_clear_error(tmp_path, capsys):
    import dask

    with dask.config.set(_kill_at_start(tmp_path, None)):
        status = cli.main(["sweep", str(_spec_file(tmp_path)), "--out", str(tmp_path / "o"), "--workers", "2"])
    err = capsys.readouterr().err
    assert status == 2
    lines = err.strip().splitlines()
    assert lines[0].startswith("pvtol sweep: the local cluster did not start (attempt 1 of 3, 2 worker(s): ")
    assert lines[1].startswith("pvtol sweep: the local cluster did not start (attempt 2 of 3, 2 worker(s): ")
    assert "starting it again in 0.2 s with 1 worker(s)" in lines[1]  # the wait doubles; the last, half the workers
    assert lines[-1].startswith(
        "pvtol: error: the local cluster did not start in 3 attempts (with 2, 2 and 1 "
        "worker(s)); the last: Nanny failed to start"
    )
    assert "was killed by signal 9" in lines[-1] and "fewer workers" in lines[-1]
    assert "__main__" not in err and "Traceback" not in err
    assert not list((tmp_path / "o").glob("*/runs/*.parquet"))


def test_script_calling_sweep_unguarded_is_told_of_main(tmp_path):
    """The one cause of a failed start that is the script's: pvtol.sweep outside `if __name__ == '__main__':`,
    called again by every spawned worker as it imports the main module. Said once, not retried."""
    script = tmp_path / "unguarded.py"
    script.write_text(f"import pvtol\npvtol.sweep({spec()!r}, {str(tmp_path / 'o')!r}, workers=1, progress=False)\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    last = proc.stderr.strip().splitlines()[-1]
    assert last == (
        "pvtol.studies.sweeps.run.SweepError: the local cluster did not start: its worker processes, "
        f"which are spawned and so import the main module ({script}) first, called pvtol.sweep there; "
        "a script must call pvtol.sweep under `if __name__ == '__main__':`"
    )
    # the worker says it too, before any cluster of its own; and the start is not retried
    assert f"imported its parent's main module ({script}): the script calls pvtol.sweep at import" in proc.stderr
    assert "attempt 1 of 3" not in proc.stderr and "bootstrapping phase" not in proc.stderr


def _prepare_killed_once(controllers, math, fingerprint, sampled, marker):
    """pvtol.studies.sweeps.tasks.prepare, but the first worker to run it is killed instead."""
    from pvtol.studies.sweeps.tasks import prepare

    try:
        os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return prepare(controllers, math, fingerprint, sampled)
    os.kill(os.getpid(), signal.SIGKILL)


def test_worker_killed_while_it_loads_its_kernels(tmp_path, monkeypatch, capsys):
    import functools

    import pvtol.studies.sweeps.run as run

    marker = tmp_path / "killed-once"
    monkeypatch.setattr(run, "prepare", functools.partial(_prepare_killed_once, marker=str(marker)))
    res = sweep(spec(seeds=6, block=2), tmp_path / "o", workers=2, progress=False)
    assert marker.exists() and res.runs_done == 12
    assert "ended while it loaded its kernels" in capsys.readouterr().err
    df = read_sweep(tmp_path / "o")
    assert sorted(zip(df["point"], df["run"])) == [(p, i) for p in range(2) for i in range(6)]


# --- damaged parts ------------------------------------------------------------------------------------------

DAMAGE = {
    "name": "damage",
    "controllers": ["adrc", "smc"],
    "seeds": 8,
    "block": 2,
    "scenario": {"horizon": 1.0},
    "axes": {"m_p": {"vary": "plant", "values": [0.25, 0.35]}},
}


def _column_chunk(path, name):
    """(offset, size) of a column's chunk in a one-row-group Parquet file."""
    import pyarrow.parquet as pq

    rg = pq.read_metadata(path).row_group(0)
    col = next(rg.column(i) for i in range(rg.num_columns) if rg.column(i).path_in_schema == name)
    start = col.dictionary_page_offset if col.has_dictionary_page else col.data_page_offset
    return start, col.total_compressed_size


def _damage(parts):
    """Damage five parts of a sweep's runs/ (sorted), each as the issue's faults would; {part: kind}."""
    import pyarrow.parquet as pq

    truncated, corrupted, other, moved, index = parts[0], parts[3], parts[6], parts[9], parts[12]
    pq.write_table(pq.read_table(other).drop_columns(["math"]), other)  # a part of another sweep's columns
    data = truncated.read_bytes()
    truncated.write_bytes(data[: len(data) // 2])  # a full disk, a copy cut short
    start, size = _column_chunk(corrupted, "run")  # bytes overwritten in a column a resume reads
    data = bytearray(corrupted.read_bytes())
    data[start + size // 2 : start + size // 2 + 16] = bytes(16)
    corrupted.write_bytes(bytes(data))
    moved.write_bytes(parts[1].read_bytes())  # the rows of another block under this one's name
    start, size = _column_chunk(index, "ise_ey")  # one byte of an index column, which a resume's check skips
    data = bytearray(index.read_bytes())
    data[start + size - 8] ^= 0x5A
    index.write_bytes(bytes(data))
    return {
        truncated: "magic bytes",
        corrupted: "does not read",
        other: "its columns are not the sweep's (no math)",
        moved: "another block's",
        index: "checksum",
    }


def test_damaged_parts_are_set_aside_and_computed_again(cluster, tmp_path, capsys):
    import pandas as pd

    c, _ = cluster
    ref = sweep(DAMAGE, tmp_path / "ref", scheduler=c.scheduler_address, progress=False)
    out = tmp_path / "out"
    first = sweep(DAMAGE, out, scheduler=c.scheduler_address, progress=False)
    parts = sorted(first.directory.glob("runs/p*.parquet"))
    assert len(parts) == 16
    kinds = _damage(parts)
    damaged_bytes = {p: p.read_bytes() for p in kinds}
    stray = first.directory / "runs" / "p0000000-r000000000-000000002 (copy).parquet"
    stray.write_bytes(parts[2].read_bytes())
    capsys.readouterr()
    # read_sweep names the first damaged part, in one line, before and after a damage earlier in the order
    with pytest.raises(
        SweepDirectoryError,
        match=r"^\S+p0000000-r000000000-000000002 \(copy\)\.parquet: its name "
        r"is no task's",
    ):
        read_sweep(out)
    stray.unlink()
    with pytest.raises(SweepDirectoryError) as err:
        read_sweep(out)
    assert str(err.value).startswith(f"{parts[0]}: does not read (Parquet magic bytes not found in footer")
    assert "\n" not in str(err.value) and "run the sweep again" in str(err.value)
    assert cli.main(["sweep-plot", str(out)]) == 2
    line = capsys.readouterr().err
    assert line.startswith(f"pvtol: error: {parts[0]}: does not read") and line.count("\n") == 1
    stray.write_bytes(parts[2].read_bytes())

    assert (
        cli.main(
            ["sweep", _toml(tmp_path, DAMAGE), "--out", str(out), "--scheduler", c.scheduler_address, "--no-progress"]
        )
        == 0
    )
    err = capsys.readouterr().err.splitlines()
    said = [line for line in err if line.startswith("pvtol sweep: ") and "set aside as" in line]
    assert len(said) == 6, err
    kept = sorted((first.directory / "damaged").iterdir())
    assert len(kept) == 6 and all(k.name.split(".parquet.")[1].endswith("Z") for k in kept)
    for part, kind in kinds.items():
        line = next(line for line in said if line.startswith(f"pvtol sweep: {part}: "))
        assert kind in line, line
        assert line.endswith("is computed again"), line
        copy = next(k for k in kept if k.name.startswith(part.name + "."))
        assert copy.read_bytes() == damaged_bytes[part] and line.split("set aside as ")[1].startswith(str(copy))
    assert "rows are another block's (point 0, runs 2..3, adrc), not its name's (point 2, runs 2..3, smc)" in next(
        line for line in said if str(parts[9]) in line
    )
    assert any(
        f"{stray}: its name is no task's of this sweep" in line and "nothing is computed for it" in line
        for line in said
    )
    # the dataset and the summary are those of the undamaged sweep, bit for bit
    for part in parts:
        good = ref.directory / "runs" / part.name
        assert part.read_bytes() == good.read_bytes(), part
    pd.testing.assert_frame_equal(read_sweep(out), read_sweep(ref.directory), check_exact=True)
    pd.testing.assert_frame_equal(
        read_sweep(out, summary=True), read_sweep(ref.directory, summary=True), check_exact=True
    )
    again = sweep(DAMAGE, out, scheduler=c.scheduler_address, progress=False)
    assert again.skipped == again.tasks and not again.damaged and len(list(kept[0].parent.iterdir())) == 6


def _toml(tmp_path, data) -> str:
    """A spec dict as a TOML file (flat tables only)."""
    lines = [f"{k} = {v!r}".replace("'", '"') for k, v in data.items() if not isinstance(v, dict)]
    lines += ["[scenario]"] + [f"{k} = {v!r}" for k, v in data["scenario"].items()]
    for name, ax in data["axes"].items():
        lines += [f"[axes.{name}]"] + [f"{k} = {v!r}".replace("'", '"') for k, v in ax.items()]
    path = tmp_path / "spec.toml"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def test_damage_found_by_the_summary_is_counted_and_computed_again(cluster, tmp_path, capsys):
    """A byte of an index column (pages the resume's check does not read): found by the summary's read, set aside,
    computed again on the same cluster; the result counts it as computed, not skipped."""
    c, _ = cluster
    first = sweep(DAMAGE, tmp_path / "o", scheduler=c.scheduler_address, progress=False)
    part = sorted(first.directory.glob("runs/p*.parquet"))[5]
    start, size = _column_chunk(part, "int_u2_sq")
    data = bytearray(part.read_bytes())
    data[start + size - 8] ^= 0x5A
    part.write_bytes(bytes(data))
    gen = pvtol.default_generated()
    s = load_spec(DAMAGE, gen)
    good, damaged = Store(tmp_path / "o", s, gen).check(split(s), list(s.points()))
    assert len(good) == 16 and not damaged  # the cheap check reads the footer and the block's columns only
    with pytest.raises(
        SweepDirectoryError,
        match=f"^{part}: does not read \\(could not verify page integrity, CRC checksum verification failed",
    ):
        read_sweep(tmp_path / "o")  # the whole read verifies every page's checksum, and names the part
    res = sweep(DAMAGE, tmp_path / "o", scheduler=c.scheduler_address, progress=False)
    assert [d.part for d in res.damaged] == [part] and res.damaged[0].task.name == part.stem
    assert "checksum" in res.damaged[0].reason
    assert res.skipped == 15 and res.runs_done == 2
    assert f"pvtol sweep: {part}: does not read (" in capsys.readouterr().err
    check_exactly_once_of(tmp_path / "o", DAMAGE)


def check_exactly_once_of(out, s):
    df = read_sweep(out)
    assert sorted(zip(df["point"], df["run"])) == [(p, i) for p in range(4) for i in range(s["seeds"])]


def test_sweeps_count_unsettled_runs_apart(tmp_path):
    """A point in a sustained oscillation (zoh at 29 ms) neither diverges nor settles: its runs say settled = False,
    its summary counts them as unsettled, and sweep-plot draws the fraction diverged or not settled."""
    from pvtol.interface.figures.sweeps import plot_sweep
    from pvtol.studies.sweeps.tasks import evaluate

    gen = pvtol.default_generated()
    s = load_spec(
        {
            "name": "settle",
            "controllers": ["adrc"],
            "seeds": 2,
            "scenario": {"horizon": 21.0, "dt": 0.001},
            "implementation": {"discretization": "zoh"},
            "axes": {"sample_period": {"values": [0.027, 0.029]}},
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
    runs = read_sweep(tmp_path)
    assert runs.groupby("sample_period")["settled"].apply(list).to_dict() == {0.027: [1.0, 1.0], 0.029: [0.0, 0.0]}
    summ = read_sweep(tmp_path, summary=True).sort_values("sample_period")
    assert summ["diverged"].tolist() == [0, 0] and summ["unsettled"].tolist() == [0, 2]
    names = {p.name for p in plot_sweep(tmp_path)}
    assert "curve_adrc_settled.png" in names and "curve_adrc_diverged.png" in names


def test_sweep_result_repr_and_table(tmp_path):
    from pvtol.studies.sweeps.run import SweepResult
    from pvtol.studies.sweeps.tasks import evaluate

    gen = pvtol.default_generated()
    s = load_spec(spec(seeds=2, block=2), gen)
    store = Store(tmp_path, s, gen)
    store.open()
    points = list(s.points())
    for t in split(s):
        store.write(points[t.point], t, evaluate(s.arguments(points[t.point]), t.first, t.count, gen.fingerprint))
    res = SweepResult(store.directory, 2, 0, 4, 4, 1.0, 0.9)
    assert repr(res).startswith(f"SweepResult({store.directory}: 2 tasks (0 resumed), 4 runs")
    df = res.to_dataframe()
    assert len(df) == 4 and df.attrs["units"]["int_alpha_sq"] == "rad²·s" and df.attrs["units"]["m_p"] == "kg"
