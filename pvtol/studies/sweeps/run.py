"""The sweep driver: tasks on Dask's distributed scheduler, results streamed to the store.

Without a scheduler address it starts a ``distributed.LocalCluster`` on this
machine (on 127.0.0.1, one single-threaded worker process per core); with
one it submits to that cluster, whose workers need only pvtol installed.
The driver keeps a bounded window of tasks in flight, writes each result as
it arrives (the workers return rows, so they need no access to ``out``) and,
after the last one, summarizes every complete point. If a worker dies, the
scheduler runs its tasks again elsewhere; a task's result is written once,
under the task's name. A local cluster whose start fails (a worker killed as
it starts) is started again (``_local_cluster``); a resume computes again the
blocks of the parts it finds damaged (``Store.check``, and the summary's
reads), which the store sets aside.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import tempfile
import time
import warnings
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from ...contract.errors import InputError
from ...core.implementation import KEYWORDS as IMPLEMENTATION_KEYWORDS
from ...core.options import split as split_shorthand
from .spec import load_spec
from .store import DamagedPart, Store
from .tasks import evaluate, prepare, split

#: seconds to wait for a scheduler to answer before saying it is unreachable
CONNECT_TIMEOUT = 5
#: seconds to wait for the workers asked for (``workers=`` with a scheduler)
WORKERS_TIMEOUT = 60
#: attempts at starting the local cluster (``_local_cluster``): the last with half the workers
START_ATTEMPTS = 3
#: the environment variable naming, while the local cluster starts, the directory where a worker process that ran
#: the script's unguarded call of pvtol.sweep says so (``_refuse_in_bootstrap``)
BOOTSTRAP_REPORT = "PVTOL_SWEEP_BOOTSTRAP_REPORT"
#: Dask settings of the local cluster (not of a cluster given by address). Its workers share the machine's cores
#: with the driver, the scheduler and the nannies, which run in this process: no dashboard, hence no statistical
#: profiler sampling each worker's stack every 10 ms for it, and the event-loop tick and system and memory monitors
#: at a tenth of their rates (20 ms, 500 ms, 100 ms by default).
LOCAL_CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "200ms",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
}


#: what a worker logs (as an error, with a traceback) when the scheduler closes during one of its heartbeats: a
#: race of distributed's shutdown (dask/distributed#7105), harmless once every result is in
HEARTBEAT_LOST = "Failed to communicate with scheduler during heartbeat."


class _ClosingHeartbeat(logging.Filter):
    """Drops ``HEARTBEAT_LOST`` from a worker's log: installed by ``quiet_shutdown`` once a sweep is complete."""

    def filter(self, record: logging.LogRecord) -> bool:
        return record.msg != HEARTBEAT_LOST


def quiet_shutdown() -> None:
    """Run on each worker of a local cluster (``client.run``) after the last result, before the cluster closes:
    the heartbeat that the closing scheduler may cut is then not reported as an error. Until then it is."""
    log = logging.getLogger("distributed.worker")
    if not any(isinstance(f, _ClosingHeartbeat) for f in log.filters):
        log.addFilter(_ClosingHeartbeat())


class SweepError(RuntimeError):
    """A sweep that could not finish: a task failed on the workers (the message says which and why)."""


@dataclass
class SweepResult:
    """What a sweep did.

    Attributes
    ----------
    directory : pathlib.Path
        The sweep's sub-directory of ``out`` (runs/, summary.parquet, spec.json).
    tasks, skipped : int
        Tasks of the spec, and those found already written (resumed).
    runs, runs_done : int
        Runs of the spec, and those computed now.
    elapsed : float
        Wall time of the whole call (s), the cluster's start included.
    compute_elapsed : float
        From the first task submitted to the last result written (s).
    math : dict
        Tasks computed now per evaluation path ('libmvec', 'libm', 'casadi-vm').
    workers : dict
        Tasks computed now per worker (host:pid).
    damaged : list of pvtol.studies.sweeps.store.Damaged
        The parts found damaged and set aside into ``damaged/`` (``part``,
        ``reason``, ``kept``: where it is now, ``task``: the block computed
        again, or None for a file whose name is no task's of the sweep).
    """

    directory: object
    tasks: int
    skipped: int
    runs: int
    runs_done: int
    elapsed: float
    compute_elapsed: float
    math: dict = field(default_factory=dict)
    workers: dict = field(default_factory=dict)
    damaged: list = field(default_factory=list)

    def __repr__(self) -> str:
        return (
            f"SweepResult({self.directory}: {self.tasks} tasks ({self.skipped} resumed), {self.runs} runs, "
            f"{self.runs_done} now in {self.elapsed:.1f} s"
            + (f", {len(self.damaged)} damaged part(s) computed again" if self.damaged else "")
            + ")"
        )

    def to_dataframe(self, summary: bool = False):
        """The sweep's runs (or its per-point summary) as a pandas DataFrame: ``pvtol.read_sweep(directory)``, the
        units in ``DataFrame.attrs["units"]`` ({column: unit})."""
        from ...core.units import unit
        from .store import read_sweep

        df = read_sweep(self.directory, summary=summary)
        df.attrs["units"] = {c: u for c in df.columns if (u := unit(c))}
        return df

    @property
    def runs_per_s(self) -> float:
        """Runs computed now per second of ``compute_elapsed``."""
        return self.runs_done / self.compute_elapsed if self.compute_elapsed > 0 else float("nan")


def _warm_cache(spec, gen):
    """Compile the spec's kernels into this machine's cache once, before the local workers start."""
    from ...core.controllers import SAMPLED
    from ...engines.select import default_backend
    from ...engines.toolchain import CompilerUnavailable

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            be = default_backend(gen)
            if hasattr(be, "batch"):
                for c in spec.controllers:
                    be.batch(c, spec.math)
                    if spec.sampled:
                        be.library(c, SAMPLED)
    except CompilerUnavailable:
        pass  # the workers fall back to the virtual machine and the sweep says so


class _WorkerExits(logging.Handler):
    """Keeps what distributed's nannies say of a worker process that ended ("Worker process 4242 was killed by
    signal 9"): while the local cluster starts, the reason its start failed."""

    def __init__(self):
        super().__init__(logging.INFO)
        self.seen = []

    def emit(self, record: logging.LogRecord) -> None:
        text = record.getMessage()
        if text.startswith("Worker process "):
            self.seen.append(text)


def _causes(exc) -> str:
    """The messages of an exception and its causes, outermost first (distributed's "Nanny failed to start." says
    little without "Nanny failed to start worker process" or a worker's own error under it)."""
    texts = []
    while exc is not None:
        text = " ".join(str(exc).split()).rstrip(".") or type(exc).__name__
        if text not in texts:
            texts.append(text)
        exc = exc.__cause__ or exc.__context__
    return ": ".join(texts)


def _main_module(name="__main__") -> str:
    main = sys.modules.get(name)
    return getattr(main, "__file__", None) or getattr(getattr(main, "__spec__", None), "name", None) or "?"


def _refuse_in_bootstrap() -> None:
    """Refuse a sweep called while this process, spawned by multiprocessing, runs its parent's main module.

    A spawned process (each worker of a local cluster is one) imports the main module of its parent before it
    runs its target; a script that calls ``pvtol.sweep`` outside ``if __name__ == '__main__':`` therefore calls
    it again in every worker, where it would start a cluster of its own. This is the state that makes
    multiprocessing refuse to start a process ("An attempt has been made to start a new process before the
    current process has finished its bootstrapping phase", its flag ``_inheriting``). The refusal is also
    written into the directory ``$PVTOL_SWEEP_BOOTSTRAP_REPORT`` names, which the starting driver reads: so it
    tells this cause of a failed start from the others.
    """
    import multiprocessing

    if not getattr(multiprocessing.current_process(), "_inheriting", False):
        return
    message = (
        f"pvtol.sweep was called while this process, spawned by multiprocessing, imported its parent's main "
        f"module ({_main_module('__mp_main__')}): the script calls pvtol.sweep at import; call it under "
        "`if __name__ == '__main__':`"
    )
    report = os.environ.get(BOOTSTRAP_REPORT)
    if report:
        with contextlib.suppress(OSError):
            (Path(report) / f"{os.getpid()}").write_text(message + "\n")
    raise SweepError(message)


@contextlib.contextmanager
def _environment(name, value):
    old = os.environ.get(name)
    os.environ[name] = value
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = old


def _local_cluster(n: int):
    """Start the local cluster of ``n`` workers, retrying a start that fails (say, a worker killed by the
    out-of-memory killer while it starts: distributed then fails the whole start and does not retry it).

    Up to ``START_ATTEMPTS`` attempts, the last with half the workers (at least one); between two, the delay of
    Dask's retries (``distributed.comm.retry.delay.min``), doubled each time, at most ``...delay.max``. Each failure
    is said on stderr with its cause and what is tried next. A start that fails because the worker processes
    ran the script's unguarded call of ``pvtol.sweep`` (``_refuse_in_bootstrap``) is not retried: the error
    says so, and only then mentions ``__main__``.
    """
    import dask
    from dask.utils import parse_timedelta
    from distributed import LocalCluster

    delay = parse_timedelta(dask.config.get("distributed.comm.retry.delay.min"), default="s")
    longest = parse_timedelta(dask.config.get("distributed.comm.retry.delay.max"), default="s")
    plan = [n] * (START_ATTEMPTS - 1) + [max(1, n // 2)]
    failures = []
    nanny_log = logging.getLogger("distributed.nanny")
    with tempfile.TemporaryDirectory(prefix="pvtol-sweep-start-") as report:
        for attempt, count in enumerate(plan, 1):
            exits = _WorkerExits()
            nanny_log.addHandler(exits)
            try:
                # no dashboard; the scheduler's HTTP server (health and metrics routes, always started) on a free
                # port: with dashboard_address=None it takes 8787, and a second sweep on the machine warns
                with _environment(BOOTSTRAP_REPORT, report):
                    cluster = LocalCluster(
                        n_workers=count,
                        threads_per_worker=1,
                        processes=True,
                        host="127.0.0.1",
                        dashboard_address="127.0.0.1:0",
                        scheduler_kwargs={"dashboard": False},
                        silence_logs=logging.ERROR,
                    )
            except (RuntimeError, OSError, TimeoutError) as exc:
                why = _causes(exc) + "".join(f"; {e}" for e in exits.seen)
            else:
                if failures:
                    print(
                        f"pvtol sweep: the local cluster started at attempt {attempt} of {START_ATTEMPTS}, with "
                        f"{count} worker(s)",
                        file=sys.stderr,
                    )
                return cluster
            finally:
                nanny_log.removeHandler(exits)
            if any(Path(report).iterdir()):
                raise SweepError(
                    f"the local cluster did not start: its worker processes, which are spawned and so "
                    f"import the main module ({_main_module()}) first, called pvtol.sweep there; a "
                    "script must call pvtol.sweep under `if __name__ == '__main__':`"
                ) from None
            failures.append(why)
            if attempt == len(plan):
                break
            print(
                f"pvtol sweep: the local cluster did not start (attempt {attempt} of {START_ATTEMPTS}, {count} "
                f"worker(s): {why}); starting it again in {delay:g} s with {plan[attempt]} worker(s)",
                file=sys.stderr,
            )
            time.sleep(delay)
            delay = min(2 * delay, longest)
    raise SweepError(
        f"the local cluster did not start in {START_ATTEMPTS} attempts (with "
        f"{', '.join(map(str, plan[:-1]))} and {plan[-1]} worker(s)); the last: {failures[-1]}. Is the "
        "machine short of memory (a worker killed as it starts)? Ask for fewer workers (--workers), or "
        "give a cluster's address (--scheduler)"
    )


def _client(scheduler, workers, spec, gen):
    """(client, cluster or None): connect to ``scheduler``, or start a local cluster."""
    from distributed import Client

    if scheduler is None:
        _warm_cache(spec, gen)
        cluster = _local_cluster(workers or os.cpu_count() or 1)
        return Client(cluster), cluster
    if isinstance(scheduler, str):
        try:
            client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT}s")
        except (OSError, TimeoutError) as exc:
            raise InputError(
                f"scheduler {scheduler!r}: no Dask scheduler answered within {CONNECT_TIMEOUT} s "
                f"({exc}); start one (`dask scheduler`) or check the address"
            ) from None
        if workers:
            try:
                client.wait_for_workers(workers, timeout=WORKERS_TIMEOUT)
            except (TimeoutError, OSError):
                have = len(client.scheduler_info()["workers"])
                client.close()
                raise InputError(
                    f"workers = {workers}: the scheduler {scheduler} has {have} worker(s) after {WORKERS_TIMEOUT} s"
                ) from None
        return client, None
    raise InputError(
        f"scheduler = {scheduler!r}: expected an address such as 'tcp://host:8786', or None for a local cluster"
    )


def _check_arguments(scheduler, workers, progress):
    from ...core.validation import integer

    workers = integer("workers", workers, 1, allow_none=True)
    if scheduler is not None:
        if not isinstance(scheduler, str) or "://" not in scheduler and ":" not in scheduler:
            raise InputError(
                f"scheduler = {scheduler!r}: expected an address such as 'tcp://host:8786', or None for a local cluster"
            )
    if progress is not None and not isinstance(progress, bool):
        raise InputError(f"progress = {progress!r}; allowed: True, False or None")
    return workers


def sweep(
    spec, out, scheduler=None, workers=None, progress=None, *, implementation=None, scenario=None, **shorthand
) -> SweepResult:
    """Run a sweep: every grid point of ``spec`` over its wind seeds, on Dask, into a Parquet dataset in ``out``.

    Parameters
    ----------
    spec : str, os.PathLike or dict
        A sweep spec (TOML file, or a dict of the same keys; see pvtol.studies.sweeps.spec).
    out : str or os.PathLike
        Output directory. Rerunning the same spec into it resumes (tasks
        already written are skipped); a changed spec or a re-derived
        generated/ starts afresh in another sub-directory; a directory of
        another study (another ``name``) is refused.
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:8786``); default: a
        ``distributed.LocalCluster`` on this machine.
    workers : int, optional
        Worker processes of the local cluster (default: one per core); with
        ``scheduler``, wait until the cluster has this many workers.
    progress : bool, optional
        Progress bar on stderr (tasks, runs, runs per second); default when
        stderr is a terminal.
    implementation : pvtol.Implementation, optional
        The implementation under the spec's ``[implementation]`` table and its implementation
        axes (default design.toml's ``[implementation]``).
    scenario : pvtol.Scenario, optional
        The scenario under the spec's ``[scenario]`` table (its reference and crosswind model).
    **shorthand
        Implementation keywords (sample_period, delay, noise, ...: pvtol.core.implementation)
        set over the spec's ``[implementation]`` table, key by key, for every point (the command
        line's flags).

    Returns
    -------
    SweepResult

    Raises
    ------
    ValueError
        For a bad spec, argument or output directory, or an unreachable
        scheduler (within a few seconds), before any task starts.
    SweepError
        If a task fails on the workers, or the local cluster did not start
        (after ``START_ATTEMPTS`` attempts; at once for a script that calls
        ``sweep`` outside ``if __name__ == '__main__':``).
    """
    from ...core.generated import default_generated

    _refuse_in_bootstrap()
    t0 = time.perf_counter()
    workers = _check_arguments(scheduler, workers, progress)
    gen = default_generated()
    _, keywords = split_shorthand(shorthand, "sweep", IMPLEMENTATION_KEYWORDS)
    s = load_spec(spec, gen, keywords, implementation, scenario)
    store = Store(out, s, gen)
    store.open()
    if store.previous:
        print(
            f"pvtol sweep: the spec or generated/ changed since the last sweep in {store.root} "
            f"({store.previous}): this one is {store.directory.name}, started afresh",
            file=sys.stderr,
        )
    points = list(s.points())
    tasks = split(s)
    written, damaged = store.check(tasks, points)
    _say_damaged(damaged)
    todo = [t for t in tasks if t.name not in written]  # a damaged part's block included
    blocks = defaultdict(list)
    for t in tasks:
        blocks[t.point].append(t)
    left = Counter(t.point for t in todo)
    math, by_worker = Counter(), Counter()
    runs_done, computed = 0, 0
    compute = 0.0
    recomputed = set()  # the blocks found damaged by a summary's read in this call, computed again
    show = progress  # None: tqdm's own test, a bar only when stderr is a terminal
    with contextlib.ExitStack() as stack:
        client = cluster = None
        while True:
            if todo:
                if client is None:
                    import dask
                    import distributed  # noqa: F401 - its defaults in dask.config first: set() then changes them,
                    # and restores them

                    stack.enter_context(dask.config.set(LOCAL_CLUSTER_CONFIG if scheduler is None else {}))
                    client, cluster = _client(scheduler, workers, s, gen)
                    stack.callback(_close, client, cluster)
                n, elapsed = _drive(client, s, gen, store, points, blocks, todo, left, math, by_worker, show)
                runs_done, compute, computed = runs_done + n, compute + elapsed, computed + len(todo)
            # the summaries of the complete points, after the compute: reading their files back takes the
            # driver's CPU, which on a local cluster the workers use. Their reads are the first of the index
            # columns since the parts were checked: a part whose pages turn out damaged is computed again.
            rows, found = _summaries(store, points, blocks, left)
            if not found:
                break
            again = [d.task.name for d in found if d.task.name in recomputed]
            damaged += found
            _say_damaged(found)
            if again:
                raise SweepError(
                    f"{len(again)} part(s) computed again in this sweep are damaged again "
                    f"({', '.join(again[:3])}): is the disk of {store.directory} failing?"
                )
            todo = [d.task for d in found]
            recomputed.update(t.name for t in todo)
            for t in todo:
                left[t.point] += 1
        if cluster is not None:  # every result is in: the local cluster's close is not an error
            with contextlib.suppress(OSError):  # a worker already gone (CommClosedError is an OSError)
                client.run(quiet_shutdown)
    store.write_summary(rows)
    if math.get("casadi-vm"):
        print(
            f"pvtol sweep: {math['casadi-vm']} of {sum(math.values())} tasks ran on the CasADi virtual machine "
            "(no working C compiler on their worker): completed, exact, slower",
            file=sys.stderr,
        )
    return SweepResult(
        store.directory,
        len(tasks),
        len(tasks) - computed,
        s.n_runs,
        runs_done,
        time.perf_counter() - t0,
        compute,
        dict(math),
        dict(by_worker),
        damaged,
    )


def _close(client, cluster) -> None:
    client.close()
    if cluster is not None:
        cluster.close()


def _say_damaged(damaged) -> None:
    """One line on stderr per part set aside: the file, why, where it is kept, what is computed again."""
    for d in damaged:
        then = f"its block ({d.task.runs}) is computed again" if d.task else "nothing is computed for it"
        print(f"pvtol sweep: {d.part}: {d.reason}; set aside as {d.kept}; {then}", file=sys.stderr)


def _summaries(store, points, blocks, left) -> tuple:
    """(the summary rows of the complete points, a ``Damaged`` per part found damaged by the read and set aside)."""
    rows, found = [], []
    for p in sorted(blocks):
        if left[p]:
            continue
        try:
            rows.append(store.summary_row(points[p], blocks[p]))
        except DamagedPart as exc:
            found += [store.set_aside(path, reason, task) for path, reason, task in exc.parts]
    return rows, found


def _drive(client, s, gen, store, points, blocks, todo, left, math, by_worker, show):
    from distributed import as_completed
    from tqdm import tqdm

    # every worker present loads pvtol and its kernels now, not inside the first task
    prepared = client.run(prepare, s.controllers, s.math, gen.fingerprint, s.sampled, on_error="return")
    for worker, answer in sorted(prepared.items()):
        if isinstance(answer, OSError):  # the worker ended (CommClosedError is an OSError): the scheduler gives its
            # tasks to the others; restarted by its nanny, it loads its kernels in its first task, as a worker that
            # joins later does
            print(
                f"pvtol sweep: worker {worker} ended while it loaded its kernels ({type(answer).__name__}: "
                f"{answer}); the sweep goes on with the others (and with it again if its nanny restarts it)",
                file=sys.stderr,
            )
        elif isinstance(answer, BaseException):  # a worker's own error, e.g. WorkerMismatch
            raise SweepError(f"preparing the workers failed: {type(answer).__name__}: {answer}")
    n_workers = max(len(client.scheduler_info()["workers"]), 1)
    window = max(4 * n_workers, 8)
    n_tasks = sum(len(b) for b in blocks.values())
    by_key = {}
    queue = iter(todo)
    fingerprint = gen.fingerprint

    def submit(task):
        key = f"pvtol-sweep-{store.fingerprint[:16]}-{task.name}"
        by_key[key] = task
        return client.submit(
            evaluate, s.arguments(points[task.point]), task.first, task.count, fingerprint, pure=False, key=key
        )

    bar = tqdm(
        total=sum(t.count for t in todo),
        unit="run",
        disable=None if show is None else not show,
        file=sys.stderr,
        smoothing=0.1,
        desc=f"{n_tasks - len(todo)}/{n_tasks} tasks",
    )
    t0 = time.perf_counter()
    pending = as_completed([submit(t) for _, t in zip(range(window), queue)])
    done = n_tasks - len(todo)
    runs_done = 0
    try:
        for fut in pending:
            task = by_key.pop(fut.key)
            if fut.status == "error":
                exc = fut.exception()
                raise SweepError(f"task {task.name} ({task.runs}) failed: {type(exc).__name__}: {exc}")
            result = fut.result()
            fut.release()
            store.write(points[task.point], task, result)
            math[result["math"]] += 1
            by_worker[result["worker"]] += 1
            left[task.point] -= 1
            nxt = next(queue, None)
            if nxt is not None:
                pending.add(submit(nxt))
            done += 1
            runs_done += task.count
            bar.set_description(f"{done}/{n_tasks} tasks", refresh=False)
            bar.update(task.count)
    finally:
        bar.close()
    return runs_done, time.perf_counter() - t0
