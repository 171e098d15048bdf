"""The sweep's output directory: atomic Parquet files per task, resume, per-point summaries, read_sweep.

Layout of ``DIR``::

    DIR/sweep.json                  the study's name and its sweeps (one per spec and generated/)
    DIR/<fingerprint>/spec.json     the checked spec, the generated/ fingerprint, the points
    DIR/<fingerprint>/runs/*.parquet    one file (a part) per task, one row per run (a Parquet dataset)
    DIR/<fingerprint>/runs/_common_metadata   the dataset's schema (Parquet's convention)
    DIR/<fingerprint>/summary.parquet   one row per point, written when every task is done
    DIR/<fingerprint>/damaged/          parts found damaged, set aside: <part>.parquet.<UTC time>

``<fingerprint>`` is the first 16 hex digits of ``Spec.fingerprint``: a
changed spec or a re-derived generated/ gets another sub-directory, and the
same command finds its own again and skips every task whose file exists. A
task's file is written under a temporary name starting with '.' (which
Parquet readers skip) and renamed when complete, so an interrupted sweep
leaves whole files only; temporary leftovers are removed on the next start.

A part can still be damaged after it was written (a full disk, a copy gone
wrong): every page is written with its CRC (Parquet's page checksums) and
verified whenever it is read, so a damaged byte is an error rather than a
wrong number. A resume checks each part (``part_problem``: its footer, its
schema, and its rows' point, runs and controller against the block its name
gives), sets a bad one aside into ``damaged/`` (never deleted) and computes
its block again; a part whose index columns turn out damaged when the
summary reads them is set aside and computed again the same way.
``read_sweep`` names a damaged part instead of pyarrow's error.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...contract.errors import InputError
from ..monte_carlo import FLAGS, PERCENTILES, summarize
from ..simulation import metric_keys
from .tasks import blocks

MARKER = "sweep.json"
STATS = ("mean", "std", *[f"p{q}" for q in PERCENTILES], "worst")
#: the columns that tie a part to its block, read (with the footer) by each resume's check and by read_sweep
BLOCK_COLUMNS = ("point", "controller", "run")
#: where the damaged parts of a sweep are set aside, beside runs/
DAMAGED = "damaged"
#: the schema of the runs dataset, in runs/ (Parquet's ``_common_metadata``: readers skip names starting with '_')
COMMON_METADATA = "_common_metadata"
#: every page of a part with its CRC-32, verified on every read: of 654 single-byte damages to a part of 1,000 rows
#: and 4 columns written without them, 586 read back as other numbers without an error; with them, none did
WRITE_OPTIONS = {"write_page_checksum": True}
READ_OPTIONS = {"page_checksum_verification": True}


class SweepDirectoryError(InputError):
    """The output directory cannot take this sweep (another study's, or not a sweep directory)."""


class DamagedPart(SweepDirectoryError):
    """Parts of runs/ that are not their blocks': they do not read, their columns are not the sweep's, or their
    rows are another block's. ``parts``: [(path, reason, task or None)]; the message names the first."""

    def __init__(self, parts, hint=""):
        self.parts = list(parts)
        path, reason, _ = self.parts[0]
        more = f" (and {len(self.parts) - 1} other part(s))" if len(self.parts) > 1 else ""
        super().__init__(f"{path}: {reason}{more}{hint}")


@dataclass(frozen=True)
class Damaged:
    """A part set aside: where it was, why, where it is now, and the task that writes it again (None if its name is
    no task's of the sweep)."""

    part: Path
    reason: str
    kept: Path
    task: object


def _message(exc) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _blocks(values) -> str:
    """'runs 0..999' of a run column, in words (its distinct ranges, at most three)."""
    runs = np.unique(values)
    if runs.size == 0:
        return "no runs"
    cuts = np.flatnonzero(np.diff(runs) != 1) + 1
    spans = [f"{r[0]}..{r[-1]}" if r.size > 1 else f"{r[0]}" for r in np.split(runs, cuts)]
    return "runs " + ", ".join(spans[:3]) + (", ..." if len(spans) > 3 else "")


def part_problem(path, task, controller, schema=None):
    """Why the file at ``path`` is not the part of ``task``'s block, or None if it is.

    Reads the footer and the columns ``BLOCK_COLUMNS`` only (their pages' checksums verified): the file must
    read, have ``schema`` (if given), ``task.count`` rows, and be the rows of point ``task.point``, runs
    ``task.first`` .. ``task.first + task.count - 1`` in order, of ``controller``.

    Parameters
    ----------
    path : pathlib.Path
    task : pvtol.studies.sweeps.tasks.Task
    controller : str
    schema : pyarrow.Schema, optional

    Returns
    -------
    str or None
        The reason, in words.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        with pq.ParquetFile(path, **READ_OPTIONS) as f:
            found = f.schema_arrow
            if schema is not None and not found.equals(schema):
                return f"its columns are not the sweep's ({_schema_difference(found, schema)})"
            rows = f.metadata.num_rows
            if rows != task.count:
                return f"{rows} rows, its block ({task.runs}) has {task.count}"
            table = f.read(columns=list(BLOCK_COLUMNS), use_threads=False)  # threads: 4 times slower, small files
    except (OSError, pa.ArrowException) as exc:
        return f"does not read ({_message(exc)})"
    point = table.column("point").to_numpy(zero_copy_only=False)
    run = table.column("run").to_numpy(zero_copy_only=False)
    names = table.column("controller").unique().to_pylist()
    if not (
        (point == task.point).all()
        and np.array_equal(run, np.arange(task.first, task.first + task.count))
        and names == [controller]
    ):
        points = ", ".join(str(p) for p in np.unique(point)[:3])
        return (
            f"its rows are another block's (point {points}, {_blocks(run)}, {', '.join(map(str, names))}), "
            f"not its name's ({task.runs}, {controller})"
        )
    return None


def part_problems(files, tasks, controllers, schema=None):
    """(path, reason, task) for every part in ``files``: ``part_problem``'s reason (None for a good part); a
    file whose name is no task's of ``tasks`` ({name: Task}) has task None. ``controllers[point]`` is
    each point's controller."""
    for path in files:
        task = tasks.get(path.stem)
        if task is None:
            yield path, "its name is no task's of this sweep", None
        else:
            yield path, part_problem(path, task, controllers[task.point], schema), task


def _schema_difference(found, schema) -> str:
    have = {f.name: f.type for f in found}
    want = {f.name: f.type for f in schema}
    diff = [f"no {n}" for n in want if n not in have]
    diff += [f"{n} is {have[n]}, not {want[n]}" for n in want if n in have and have[n] != want[n]]
    diff += [f"an extra {n}" for n in have if n not in want]
    return ", ".join(diff[:4]) + (", ..." if len(diff) > 4 else "") if diff else "the columns' order differs"


def _write_json(path: Path, data) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def columns(spec, gen) -> list:
    """Index columns of the runs table: every metric of every controller of the spec, first seen first."""
    keys = []
    for c in spec.controllers:
        keys += [k for k in metric_keys(gen, c) if k not in keys]
    return keys


class Store:
    """The sweep directory of one spec and generated/ (created or found again).

    Parameters
    ----------
    out : str or os.PathLike
        The output directory ``DIR``.
    spec : pvtol.studies.sweeps.spec.Spec
    gen : pvtol.Generated

    Raises
    ------
    SweepDirectoryError
        If ``out`` is a file, a non-empty directory that is not a sweep
        directory, or holds a sweep of another study (both names are given).
    """

    def __init__(self, out, spec, gen):
        import pandas  # noqa: F401 - now, not at the first pa.table() (pyarrow imports it then): 0.8 s of CPU that
        import pyarrow as pa
        import pyarrow.parquet
        # would be taken from the workers of a local cluster in the middle of the sweep

        self.root = Path(out)
        self.spec, self.gen = spec, gen
        self.fingerprint = spec.fingerprint(gen)
        self.directory = self.root / self.fingerprint[:16]
        self.runs_dir = self.directory / "runs"
        self.keys = columns(spec, gen)
        fields = [pa.field("point", pa.int64()), pa.field("controller", pa.string())]
        fields += [pa.field(a.name, pa.float64()) for a in spec.axes]
        fields += [pa.field("run", pa.int64()), pa.field("math", pa.string())]
        fields += [pa.field(k, pa.bool_() if k in ("diverged", "below_ground") else pa.float64()) for k in self.keys]
        self.schema = pa.schema(fields)
        self.previous = None  # the fingerprint of the study's last sweep, if it was another

    def open(self) -> None:
        """Create or check the directory; remove temporary leftovers of an interrupted sweep."""
        root, spec = self.root, self.spec
        if root.exists() and not root.is_dir():
            raise SweepDirectoryError(f"--out {root}: exists and is not a directory")
        marker = root / MARKER
        if marker.is_file():
            try:
                info = json.loads(marker.read_text())
                name = info["name"]
            except (OSError, ValueError, KeyError, TypeError) as exc:
                raise SweepDirectoryError(f"{marker}: not a sweep marker ({exc}); give another --out") from None
            if name != spec.name:
                raise SweepDirectoryError(
                    f"{root} holds the sweep {name!r} (from {info.get('source', '?')}), not {spec.name!r} "
                    f"(from {spec.source}): give another --out for {spec.name!r}, or remove {root}"
                )
        elif root.is_dir() and any(p.name != ".DS_Store" for p in root.iterdir()):
            raise SweepDirectoryError(f"{root}: not empty and not a sweep directory (no {MARKER}); give another --out")
        else:
            info = {"name": spec.name, "source": spec.source, "sweeps": {}}
        self.directory.mkdir(parents=True, exist_ok=True)
        self.runs_dir.mkdir(exist_ok=True)
        current = info.get("current")
        if current and current != self.fingerprint[:16]:
            self.previous = current
        info.setdefault("sweeps", {}).setdefault(
            self.fingerprint[:16],
            {"fingerprint": self.fingerprint, "generated": self.gen.fingerprint, "created": time.time()},
        )
        info["current"], info["source"] = self.fingerprint[:16], spec.source
        spec_file = self.directory / "spec.json"
        if not spec_file.is_file():
            _write_json(
                spec_file,
                {
                    "spec": spec.canonical(),
                    "generated": self.gen.fingerprint,
                    "fingerprint": self.fingerprint,
                    "points": [{"point": p.index, "controller": p.controller, **p.coords} for p in spec.points()],
                },
            )
        _write_json(marker, info)
        for leftover in self.runs_dir.glob(".*"):
            leftover.unlink(missing_ok=True)
        for leftover in self.directory.glob(".*"):
            leftover.unlink(missing_ok=True)
        self._write_common_metadata()

    def _write_common_metadata(self) -> None:
        import pyarrow.parquet as pq

        final = self.runs_dir / COMMON_METADATA
        tmp = final.with_name(f".{final.name}.{os.getpid()}.tmp")
        pq.write_metadata(self.schema, tmp)
        os.replace(tmp, final)

    def path(self, task) -> Path:
        """The Parquet file of a task."""
        return self.runs_dir / f"{task.name}.parquet"

    def check(self, tasks, points) -> tuple:
        """Check every part of runs/ against its block (``part_problem``); set aside each that is not its block's.

        Parameters
        ----------
        tasks : list of pvtol.studies.sweeps.tasks.Task
            The sweep's tasks.
        points : list of pvtol.studies.sweeps.spec.Point

        Returns
        -------
        (set, list)
            The names of the good parts, and a ``Damaged`` per part set aside (a file whose name is no task's
            of the sweep included).
        """
        files = sorted(self.runs_dir.glob("p*.parquet"))
        controllers = [p.controller for p in points]
        good, damaged = set(), []
        for path, reason, task in part_problems(files, {t.name: t for t in tasks}, controllers, self.schema):
            if reason is None:
                good.add(path.stem)
            else:
                damaged.append(self.set_aside(path, reason, task))
        return good, damaged

    def set_aside(self, path, reason, task) -> Damaged:
        """Move a damaged part into damaged/ (as ``<part>.parquet.<UTC time>``), out of the dataset; kept."""
        folder = self.directory / DAMAGED
        folder.mkdir(exist_ok=True)
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        kept = folder / f"{path.name}.{stamp}"
        n = 1
        while kept.exists():
            n += 1
            kept = folder / f"{path.name}.{stamp}-{n}"
        os.replace(path, kept)
        return Damaged(Path(path), reason, kept, task)

    def table(self, point, task, result):
        """The rows of a task's result: one per run, the point's coordinates, the run index, every index."""
        import pyarrow as pa

        n = task.count
        runs = result["runs"]
        cols = {"point": np.full(n, point.index, dtype=np.int64), "controller": [point.controller] * n}
        for a in self.spec.axes:
            cols[a.name] = np.full(n, point.coords[a.name])
        cols["run"] = np.arange(task.first, task.first + n, dtype=np.int64)
        cols["math"] = [result["math"]] * n
        for k in self.keys:
            if k in runs:
                v = np.asarray(runs[k])
                if v.shape != (n,):
                    raise RuntimeError(f"task {task.name}: {k} has shape {v.shape}, expected ({n},)")
                cols[k] = v > 0 if k in ("diverged", "below_ground") else v.astype(float)
            else:  # an index another controller of the sweep defines
                cols[k] = pa.nulls(n, self.schema.field(k).type)
        return pa.table(cols, schema=self.schema)

    def write(self, point, task, result) -> None:
        """Write a task's rows atomically (temporary name, then rename)."""
        import pyarrow.parquet as pq

        table = self.table(point, task, result)
        final = self.path(task)
        tmp = final.with_name(f".{final.name}.{os.getpid()}.tmp")
        pq.write_table(table, tmp, **WRITE_OPTIONS)
        os.replace(tmp, final)

    def read_point(self, point, tasks) -> dict:
        """Per-run arrays of one point (the indices of its controller) from its tasks' files, in run order.

        Raises
        ------
        DamagedPart
            Naming every part of the point that does not read (a page whose checksum fails included).
        """
        import pyarrow as pa
        import pyarrow.parquet as pq

        keys = metric_keys(self.gen, point.controller)
        tables, bad = [], []
        for t in tasks:
            try:
                tables.append(pq.read_table(self.path(t), columns=keys, use_threads=False, **READ_OPTIONS))
            except (OSError, pa.ArrowException) as exc:
                bad.append((self.path(t), f"does not read ({_message(exc)})", t))
        if bad:
            raise DamagedPart(bad)
        table = pa.concat_tables(tables)
        return {k: table.column(k).to_numpy().astype(float) for k in keys}

    def summary_row(self, point, tasks) -> dict:
        """The summary of one point: counts and statistics of every index over its completed runs."""
        runs = self.read_point(point, tasks)
        s = summarize(runs)
        row = {
            "point": point.index,
            "controller": point.controller,
            **point.coords,
            "runs": int(runs["diverged"].size),
            "completed": s["completed"],
            "diverged": s["diverged"],
            "unsettled": s["unsettled"],
            "below_ground": s["below_ground"],
        }
        times = s["divergence_times"] or {}
        row.update({f"t_diverged_{q}": times.get(q, float("nan")) for q in ("min", "p50", "max")})
        for k in self.keys:
            if k in FLAGS:
                continue
            st = s["indices"].get(k)
            for h in STATS:
                row[f"{k}_{h}"] = st[h] if st else float("nan")
        return row

    def write_summary(self, rows) -> Path:
        """Write the per-point summary (summary.parquet) atomically."""
        import pandas as pd

        path = self.directory / "summary.parquet"
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        pd.DataFrame(rows).to_parquet(tmp, index=False)
        os.replace(tmp, path)
        return path


def sweep_directory(out, fingerprint=None) -> Path:
    """The sub-directory of a sweep in ``out``: the last one run, or the one of ``fingerprint`` (a prefix).

    Parameters
    ----------
    out : str or os.PathLike
        An output directory of ``pvtol sweep``, or one of its sub-directories.
    fingerprint : str, optional
        A prefix of the sweep's fingerprint (a sub-directory name).

    Returns
    -------
    pathlib.Path
    """
    root = Path(out)
    if (root / "runs").is_dir() and (root / "spec.json").is_file():
        return root
    marker = root / MARKER
    if not marker.is_file():
        raise SweepDirectoryError(f"{root}: not a sweep directory (no {MARKER}); run `pvtol sweep SPEC --out {root}`")
    info = json.loads(marker.read_text())
    if fingerprint is None:
        return root / info["current"]
    found = [k for k in info.get("sweeps", {}) if k.startswith(fingerprint)]
    if len(found) != 1:
        raise SweepDirectoryError(
            f"fingerprint {fingerprint!r}: {'no' if not found else 'more than one'} sweep in "
            f"{root} starts so; there are: {', '.join(info.get('sweeps', {}))}"
        )
    return root / found[0]


def read_sweep(out, summary=False, fingerprint=None):
    """The runs (or the per-point summary) of a sweep as a pandas DataFrame.

    Parameters
    ----------
    out : str or os.PathLike
        The sweep's output directory (``--out``), or one of its sub-directories.
    summary : bool
        False: one row per run (point, controller, the axes, run, math, every
        index); True: one row per point (counts; mean, std, p5, p50, p95 and
        worst of every index over the completed runs).
    fingerprint : str, optional
        Which sweep of the directory (a prefix of its sub-directory's name);
        default: the last one run.

    Returns
    -------
    pandas.DataFrame
        The runs sorted by point and run.

    Raises
    ------
    DamagedPart
        If a part of runs/ is damaged (it does not read, its columns are not
        the sweep's, its rows are not its block's): the message names the
        file and why. Running the sweep again sets it aside and recomputes it.
    """
    import pyarrow as pa
    import pyarrow.dataset as ds
    import pyarrow.parquet as pq

    d = sweep_directory(out, fingerprint)
    if summary:
        import pandas as pd

        path = d / "summary.parquet"
        if not path.is_file():
            raise SweepDirectoryError(f"{d}: no summary.parquet: the sweep is not finished; run it again to finish")
        return pd.read_parquet(path)
    runs = d / "runs"
    files = sorted(runs.glob("p*.parquet"))
    if not files:
        raise SweepDirectoryError(f"{d}: no runs written yet")
    hint = "; run the sweep again (the same spec and --out): it sets the part aside and computes its block again"
    try:
        info = json.loads((d / "spec.json").read_text())
        controllers = {p["point"]: p["controller"] for p in info["points"]}
        tasks = {t.name: t for t in blocks(len(controllers), info["spec"]["seeds"], info["spec"]["block"])}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SweepDirectoryError(f"{d / 'spec.json'}: not a sweep's spec ({_message(exc)})") from None
    schema = None
    if (runs / COMMON_METADATA).is_file():  # written by every sweep since the parts are checked
        try:
            schema = pq.read_schema(runs / COMMON_METADATA)
        except (OSError, pa.ArrowException) as exc:
            raise SweepDirectoryError(
                f"{runs / COMMON_METADATA}: does not read ({_message(exc)}); run the sweep again to write it again"
            ) from None
    for path, reason, task in part_problems(files, tasks, controllers, schema):
        if reason is not None:
            raise DamagedPart([(path, reason, task)], hint)
    scan = ds.ParquetFileFormat(default_fragment_scan_options=ds.ParquetFragmentScanOptions(**READ_OPTIONS))
    try:
        table = ds.dataset([str(p) for p in files], schema=schema, format=scan).to_table()
    except (OSError, pa.ArrowException):  # a page of an index column: which file?
        for path in files:
            try:
                pq.read_table(path, schema=schema, **READ_OPTIONS)
            except (OSError, pa.ArrowException) as exc:
                raise DamagedPart([(path, f"does not read ({_message(exc)})", tasks[path.stem])], hint) from None
        raise
    df = table.to_pandas()
    return df.sort_values(["point", "run"], kind="stable").reset_index(drop=True)
