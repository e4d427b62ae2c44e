"""Ensembles: many realisations of a case with ``[[fracture_sets]]``, one grid each, on
this machine or a Dask cluster (issue 17).

Realisation ``k`` of an ensemble of seed ``S`` draws its fractures with the seed
``SeedSequence([S, k])`` (independent streams; the same ``S`` and ``k``, the same grid,
bit for bit, wherever it runs), builds the grid in a fresh Python process of its own
(``python -m pebigrid.cases.ensemble``: a time-out and a memory cap that hold, and a
crash that cannot take the others down), and writes ``realisation_<k>.npz`` in the output
folder.  The table ``results.csv`` beside them gets one row per realisation: the seed,
the status (``ok``, ``error`` with its message, ``timeout``), cells, faces, fractures,
seconds, and the cell-shape figures; a rerun skips the realisations that have a row and,
for ``ok``, their file (resumable after an interruption).

The tasks run on Dask (``dask.distributed``): a ``LocalCluster`` of ``workers`` processes
by default, or the scheduler at ``scheduler`` (``tcp://host:8786``), whose workers must
see the output folder (shared storage) and have pebigrid installed.  Without Dask,
``workers=1`` runs them here one after the other.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .._options import child_seed
from ..errors import CaseFileError, OptionError, PebigridError

__all__ = ["COLUMNS", "ensemble", "realisation_seed"]

#: the columns of ``results.csv``
COLUMNS = ("realisation", "seed", "status", "error", "cells", "faces", "fractures",
           "seconds", "max_elongation", "max_neighbour_volume_ratio",
           "min_cell_volume_relative", "file")


def realisation_seed(seed: int, k: int) -> int:
    """The seed of realisation ``k`` of an ensemble of seed ``seed``.

    Examples
    --------
    >>> realisation_seed(0, 1) == realisation_seed(0, 1) != realisation_seed(0, 2)
    True
    """
    return child_seed(seed, k)


def _run_realisation(case_path: str, overrides: dict, k: int, seed: int, out_dir: str,
                     timeout: float | None, memory_mb: int | None,
                     one_thread: bool = False) -> dict[str, Any]:
    """Realisation ``k`` in a subprocess (a Dask task, or called here): its result row.

    ``one_thread``: the process computes on one core (numba's kernels, scipy's k-d tree
    queries, BLAS), as a task beside others on a worker's cores should."""
    out = Path(out_dir) / f"realisation_{k}.npz"
    cmd = [sys.executable, "-m", "pebigrid.cases.ensemble", case_path, json.dumps(overrides),
           str(seed), str(out)]
    t0 = time.perf_counter()
    row: dict[str, Any] = {"realisation": k, "seed": seed, "status": "ok", "error": "",
                           "file": out.name}
    env = dict(os.environ)
    if memory_mb:
        env["PEBIGRID_MEMORY_MB"] = str(int(memory_mb))
    if one_thread:
        for var in _THREAD_VARIABLES:
            env[var] = "1"
    try:
        run = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        row.update(status="timeout", error=f"no grid within {timeout:g} s", file="")
        row["seconds"] = round(time.perf_counter() - t0, 3)
        return row
    row["seconds"] = round(time.perf_counter() - t0, 3)
    lines = run.stdout.strip().splitlines()
    if run.returncode != 0 or not lines:
        err = (run.stderr.strip().splitlines() or ["the build process died"])[-1]
        row.update(status="error", error=err[:500], file="")
        return row
    row.update(json.loads(lines[-1]))
    return row


#: the thread counts a realisation's process reads: numba's kernels (and through
#: :func:`pebigrid._threads.query_workers` scipy's k-d tree queries), OpenMP, BLAS
_THREAD_VARIABLES = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                     "MKL_NUM_THREADS")

_INTS = ("realisation", "seed", "cells", "faces", "fractures")
_FLOATS = ("seconds", "max_elongation", "max_neighbour_volume_ratio",
           "min_cell_volume_relative")


def _typed(row: dict[str, Any]) -> dict[str, Any]:
    """A row with numbers as numbers (a row read back from the CSV holds text)."""
    out: dict[str, Any] = {}
    for c in COLUMNS:
        v = row.get(c, "")
        if v in ("", None):
            out[c] = None if c in _INTS or c in _FLOATS else ""
        elif c in _INTS:
            out[c] = int(v)
        elif c in _FLOATS:
            out[c] = float(v)
        else:
            out[c] = str(v)
    return out


def _read_table(path: Path) -> dict[int, dict[str, Any]]:
    if not path.is_file():
        return {}
    with path.open(newline="") as f:
        return {int(r["realisation"]): _typed(r) for r in csv.DictReader(f)}


def _write_table(path: Path, rows: dict[int, dict[str, Any]]) -> None:
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
        w.writeheader()
        for k in sorted(rows):
            w.writerow({c: "" if rows[k].get(c) is None else rows[k][c] for c in COLUMNS})
    tmp.replace(path)  # a complete table at every moment (an interruption loses no row)


def ensemble(case: str | os.PathLike, realisations: int, *, seed: int = 0,
             out_dir: str | os.PathLike = "ensemble", overrides: dict | None = None,
             scheduler: str | None = None, workers: int | None = None,
             timeout: float | None = None, memory_mb: int | None = None,
             progress: Callable[[int, int, dict], None] | None = None,
             dashboard: Callable[[str], None] | None = None,
             retry_failed: bool = False
             ) -> list[dict[str, Any]]:
    """Grid ``realisations`` realisations of a case file's ``[[fracture_sets]]``.

    Parameters
    ----------
    case : path
        A case file (read by every worker: shared storage on a cluster).
    realisations : int
        How many; realisation ``k`` has the seed :func:`realisation_seed` ``(seed, k)``.
    seed : int
    out_dir : path
        Grid files ``realisation_<k>.npz`` and the table ``results.csv``.
    overrides : dict, optional
        ``--set`` overrides of the case (``{"grid.cell_size": 3.0}``).
    scheduler : str, optional
        Address of a running Dask scheduler; default a ``LocalCluster``.
    workers : int, optional
        Worker processes of the ``LocalCluster`` (default: the CPU count); 1 without a
        scheduler runs here, without Dask.
    timeout : float [s], optional
        Per realisation: one that takes longer is stopped and recorded as ``timeout``.
    memory_mb : int, optional
        Per realisation: the address-space cap of its process (an out-of-memory
        realisation is an ``error``, not a dead machine).
    progress : callable, optional
        ``progress(done, total, row)`` after each realisation.
    dashboard : callable, optional
        ``dashboard(address)`` once the Dask cluster is up, with the address of its
        dashboard (a web page of the tasks and workers) when it has one: a
        ``LocalCluster`` has one when bokeh is installed (it is, with the ``ensemble``
        extra), a scheduler when it was started with one.
    retry_failed : bool
        Run again the realisations recorded as ``error`` or ``timeout`` (say with a
        longer ``timeout``); by default a rerun keeps them.

    Returns
    -------
    list of dict
        The table's rows, by realisation (also in ``results.csv``).

    Notes
    -----
    On Dask each realisation computes on one core (``NUMBA_NUM_THREADS=1`` and the like
    in its process): the ensemble's parallelism is the workers', and threads beside them
    would only compete for the same cores.  ``workers=1`` without a scheduler runs the
    realisations here, one after the other, each on all cores.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (folder / "case.toml").write_text('''
    ... [domain]
    ... size = [100.0, 80.0]
    ... [[fracture_sets]]
    ... density = 0.01
    ... orientation = [35.0, 8.0]
    ... size = ["constant", 30.0]
    ... [grid]
    ... cell_size = 10.0
    ... ''')
    >>> rows = ensemble(folder / "case.toml", 2, seed=1, out_dir=folder / "runs", workers=1)
    >>> [(r["realisation"], r["status"]) for r in rows]
    [(0, 'ok'), (1, 'ok')]

    Raises
    ------
    CaseFileError
        The case cannot be read, or has no ``[[fracture_sets]]``.
    OptionError
        ``out_dir`` holds an ensemble of another case, other overrides or another seed
        (``ensemble.json`` there says which): resuming it would mix two ensembles.
    """
    from .casefile import load_case

    if isinstance(realisations, bool) or not isinstance(realisations, (int, np.integer)) \
            or realisations < 1:
        raise CaseFileError(f"realisations must be a positive integer, got {realisations!r}")
    overrides = dict(overrides or {})
    loaded = load_case(case, overrides)  # bad input: an error here, before any task
    if not loaded.fracture_sets:
        raise CaseFileError(f"{loaded.source}: an ensemble needs [[fracture_sets]] (the "
                            f"stochastic fractures each realisation draws)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    table = out / "results.csv"
    _claim(out, case, overrides, seed)
    rows = _read_table(table)
    redo = ("error", "timeout") if retry_failed else ()
    todo = [k for k in range(int(realisations))
            if k not in rows or rows[k].get("status") in redo
            or (rows[k].get("status") == "ok" and
                not (out / rows[k].get("file", "")).is_file())]
    args = [(str(Path(case).resolve()), overrides, k, realisation_seed(seed, k),
             str(out.resolve()), timeout, memory_mb) for k in todo]
    done = int(realisations) - len(todo)

    def record(row: dict[str, Any]) -> None:
        nonlocal done
        row = _typed(row)
        rows[int(row["realisation"])] = row
        _write_table(table, rows)
        done += 1
        if progress is not None:
            progress(done, int(realisations), row)

    if args and scheduler is None and workers == 1:
        for a in args:
            record(_run_realisation(*a))
    elif args:
        _on_dask(args, record, scheduler, workers, dashboard)
    return [rows[k] for k in sorted(rows) if k < int(realisations)]


def _claim(out: Path, case: str | os.PathLike, overrides: dict, seed: int) -> None:
    """Write ``out/ensemble.json`` (what the folder's ensemble is: the case file's
    content, the overrides, the seed), or check that it describes this ensemble."""
    text = Path(case).read_bytes()
    what = {"case": str(Path(case).resolve()),
            "case_sha256": hashlib.sha256(text).hexdigest(),
            "overrides": {k: overrides[k] for k in sorted(overrides)}, "seed": int(seed)}
    path = out / "ensemble.json"
    if path.is_file():
        try:
            old = json.loads(path.read_text())
        except (OSError, ValueError):
            old = None
        if isinstance(old, dict):
            differ = [k for k in ("case_sha256", "overrides", "seed")
                      if old.get(k) != json.loads(json.dumps(what[k]))]
            if differ:
                names = {"case_sha256": "case file's content", "overrides": "overrides",
                         "seed": "seed"}
                raise OptionError(
                    f"{out} holds another ensemble (its {', '.join(names[k] for k in differ)}"
                    f" differ: see {path}): resuming it would mix the two; use another "
                    f"output folder, or delete that one")
            return
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(what, indent=1))
    tmp.replace(path)


def _on_dask(args: list[tuple], record: Callable[[dict], None], scheduler: str | None,
             workers: int | None, dashboard: Callable[[str], None] | None) -> None:
    import importlib.util

    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise PebigridError("ensembles on several workers need Dask: pip install "
                            "\"pebigrid[ensemble]\" (or pass workers=1)") from None
    cluster = None
    if scheduler is None:
        # a dashboard on a free port where bokeh can draw it (none otherwise: no warning)
        board = ":0" if importlib.util.find_spec("bokeh") is not None else None
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                               processes=True, dashboard_address=board)
    try:
        with Client(scheduler or cluster) as client:
            if dashboard is not None and _has_dashboard(client):
                dashboard(client.dashboard_link)
            futures = [client.submit(_run_realisation, *a, True, pure=False,
                                     key=f"realisation-{a[2]}") for a in args]
            for fut in as_completed(futures):
                record(fut.result())
    finally:
        if cluster is not None:
            cluster.close()


def _has_dashboard(client: Any) -> bool:
    """Whether the client's scheduler serves a dashboard."""
    try:
        services = client.scheduler_info().get("services", {})
    except Exception:  # noqa: BLE001 -- an old or foreign scheduler: no dashboard named
        return False
    return "dashboard" in services


def _build_one(case_path: str, overrides: dict, seed: int, out: str) -> dict[str, Any]:
    """In the realisation's own process: build, write, measure (the row's figures)."""
    from ..checks.metrics import quality
    from ..io import write
    from .casefile import build_case, load_case, realise

    case = realise(load_case(case_path, overrides), seed)
    grid = build_case(case)
    # written whole or not at all: an interrupted realisation leaves no half file that a
    # rerun could take for its grid
    part = Path(out).with_name(f".{Path(out).stem}.{os.getpid()}{Path(out).suffix}")
    try:
        write(grid, part)
        os.replace(part, out)
    finally:
        part.unlink(missing_ok=True)
    q = quality(grid)
    return {"cells": grid.num_cells, "faces": grid.num_faces,
            "fractures": len(case.faults), "max_elongation": round(q.max_elongation, 4),
            "max_neighbour_volume_ratio": round(q.max_neighbour_volume_ratio, 4),
            "min_cell_volume_relative": q.min_cell_volume_relative}


def _main(argv: list[str]) -> int:
    case_path, overrides, seed, out = argv
    cap = os.environ.get("PEBIGRID_MEMORY_MB")
    if cap:
        import resource

        limit = int(cap) * 1024 * 1024
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    try:
        row = _build_one(case_path, json.loads(overrides), int(seed), out)
    except (PebigridError, MemoryError) as e:
        print(f"{type(e).__name__}: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    print(json.dumps(row))
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
