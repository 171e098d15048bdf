"""The sweep's output directory: atomic Parquet files per task, resume, per-point summaries, read_sweep.

Layout of ``DIR``::

    DIR/sweep.json                  the study's name and its sweeps (one per spec and generated/)
    DIR/<fingerprint>/spec.json     the checked spec, the generated/ fingerprint, the points
    DIR/<fingerprint>/runs/*.parquet    one file per task, one row per run (a Parquet dataset)
    DIR/<fingerprint>/summary.parquet   one row per point, written when every task is done

``<fingerprint>`` is the first 16 hex digits of ``Spec.fingerprint``: a
changed spec or a re-derived generated/ gets another sub-directory, and the
same command finds its own again and skips every task whose file exists. A
task's file is written under a temporary name starting with '.' (which
Parquet readers skip) and renamed when complete, so an interrupted sweep
leaves whole files only; temporary leftovers are removed on the next start.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from ..monte_carlo import FLAGS, PERCENTILES, summarize
from ..simulation import metric_keys

MARKER = "sweep.json"
STATS = ("mean", "std", *[f"p{q}" for q in PERCENTILES], "worst")


class SweepDirectoryError(ValueError):
    """The output directory cannot take this sweep (another study's, or not a sweep directory)."""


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
        import pyarrow as pa
        import pyarrow.parquet  # noqa: F401
        import pandas  # noqa: F401 - now, not at the first pa.table() (pyarrow imports it then): 0.8 s of CPU that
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
                    f"(from {spec.source}): give another --out for {spec.name!r}, or remove {root}")
        elif root.is_dir() and any(p.name != ".DS_Store" for p in root.iterdir()):
            raise SweepDirectoryError(f"{root}: not empty and not a sweep directory (no {MARKER}); give another --out")
        else:
            info = {"name": spec.name, "source": spec.source, "sweeps": {}}
        self.directory.mkdir(parents=True, exist_ok=True)
        self.runs_dir.mkdir(exist_ok=True)
        current = info.get("current")
        if current and current != self.fingerprint[:16]:
            self.previous = current
        info.setdefault("sweeps", {}).setdefault(self.fingerprint[:16], {
            "fingerprint": self.fingerprint, "generated": self.gen.fingerprint, "created": time.time()})
        info["current"], info["source"] = self.fingerprint[:16], spec.source
        spec_file = self.directory / "spec.json"
        if not spec_file.is_file():
            _write_json(spec_file, {"spec": spec.canonical(), "generated": self.gen.fingerprint,
                                    "fingerprint": self.fingerprint,
                                    "points": [{"point": p.index, "controller": p.controller, **p.coords}
                                               for p in spec.points()]})
        _write_json(marker, info)
        for leftover in self.runs_dir.glob(".*"):
            leftover.unlink(missing_ok=True)
        for leftover in self.directory.glob(".*"):
            leftover.unlink(missing_ok=True)

    def path(self, task) -> Path:
        """The Parquet file of a task."""
        return self.runs_dir / f"{task.name}.parquet"

    def done(self) -> set:
        """Names of the tasks whose file is written."""
        return {p.stem for p in self.runs_dir.glob("p*.parquet")}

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
        pq.write_table(table, tmp)
        os.replace(tmp, final)

    def read_point(self, point, tasks) -> dict:
        """Per-run arrays of one point (the indices of its controller) from its tasks' files, in run order."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        keys = metric_keys(self.gen, point.controller)
        table = pa.concat_tables([pq.read_table(self.path(t), columns=keys) for t in tasks])
        return {k: table.column(k).to_numpy().astype(float) for k in keys}

    def summary_row(self, point, tasks) -> dict:
        """The summary of one point: counts and statistics of every index over its completed runs."""
        runs = self.read_point(point, tasks)
        s = summarize(runs)
        row = {"point": point.index, "controller": point.controller, **point.coords,
               "runs": int(runs["diverged"].size), "completed": s["completed"], "diverged": s["diverged"],
               "below_ground": s["below_ground"]}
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
        raise SweepDirectoryError(f"fingerprint {fingerprint!r}: {'no' if not found else 'more than one'} sweep in "
                                  f"{root} starts so; there are: {', '.join(info.get('sweeps', {}))}")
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
    """
    import pyarrow.dataset as ds

    d = sweep_directory(out, fingerprint)
    if summary:
        import pandas as pd

        path = d / "summary.parquet"
        if not path.is_file():
            raise SweepDirectoryError(f"{d}: no summary.parquet: the sweep is not finished; run it again to finish")
        return pd.read_parquet(path)
    files = sorted(str(p) for p in (d / "runs").glob("p*.parquet"))
    if not files:
        raise SweepDirectoryError(f"{d}: no runs written yet")
    df = ds.dataset(files, format="parquet").to_table().to_pandas()
    return df.sort_values(["point", "run"], kind="stable").reset_index(drop=True)
