"""Ensembles of fracture realisations (pebigrid.cases.ensemble, ``pebigrid ensemble``):
recorded, identical to serial, resumable, failures and time-outs recorded."""

from __future__ import annotations

import csv
import doctest
import importlib.util
import warnings
from pathlib import Path

import numpy as np
import pytest

import pebigrid
from pebigrid.cases.ensemble import ensemble, realisation_seed
from pebigrid.cli import main

CASE = """
[domain]
size = [100.0, 80.0]

[[faults]]
points = [[10.0, 40.0], [90.0, 45.0]]

[[fracture_sets]]
name = "NE"
density = 0.02
orientation = [35.0, 8.0]
size = ["power_law", 2.5, 8.0, 40.0]

[grid]
builder = "pebi"
cell_size = 8.0
"""




@pytest.fixture
def case(tmp_path):
    path = tmp_path / "case.toml"
    path.write_text(CASE)
    return path


def _grids(folder, n):
    return [pebigrid.read(folder / f"realisation_{k}.npz") for k in range(n)]


def test_serial_ensemble_records_every_realisation(case, tmp_path):
    rows = ensemble(case, 3, seed=5, out_dir=tmp_path / "a", workers=1)
    assert [int(r["realisation"]) for r in rows] == [0, 1, 2]
    assert all(r["status"] == "ok" for r in rows), rows
    assert [int(r["seed"]) for r in rows] == [realisation_seed(5, k) for k in range(3)]
    grids = _grids(tmp_path / "a", 3)
    assert len({g.num_cells for g in grids}) > 1  # three different networks
    for g, r in zip(grids, rows):
        assert g.num_cells == r["cells"] and r["fractures"] >= 2  # the fault and the drawn
    with (tmp_path / "a" / "results.csv").open() as f:
        assert len(list(csv.DictReader(f))) == 3


def test_python_api_and_its_example():
    import pebigrid.cases.ensemble as module

    assert pebigrid.ensemble is ensemble
    assert doctest.testmod(module).failed == 0


def test_one_thread_per_task_reaches_the_kd_tree_queries():
    import numba

    from pebigrid._threads import query_workers

    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        assert query_workers(10**6) == 1  # NUMBA_NUM_THREADS=1: one core, queries too
    finally:
        numba.set_num_threads(before)
    assert query_workers(10) == 1
    assert query_workers(10**6) == (-1 if before > 1 else 1)


def test_rerun_skips_finished_realisations(case, tmp_path):
    out = tmp_path / "r"
    ensemble(case, 3, out_dir=out, workers=1)
    (out / "realisation_1.npz").unlink()  # as if interrupted while writing it
    ran = []
    rows = ensemble(case, 4, out_dir=out, workers=1,
                    progress=lambda done, total, row: ran.append(int(row["realisation"])))
    assert sorted(ran) == [1, 3] and len(rows) == 4
    assert all(r["status"] == "ok" for r in rows)


def test_failures_and_timeouts_are_recorded_not_fatal(case, tmp_path):
    rows = ensemble(case, 2, out_dir=tmp_path / "f", workers=1,
                    overrides={"grid.max_cells": 10})
    assert {r["status"] for r in rows} == {"error"}
    assert "max_cells" in rows[0]["error"] or "cells" in rows[0]["error"]
    rows = ensemble(case, 1, out_dir=tmp_path / "t", workers=1, timeout=0.05)
    assert rows[0]["status"] == "timeout" and "0.05 s" in rows[0]["error"]
    rows = ensemble(case, 1, out_dir=tmp_path / "t", workers=1)  # kept as recorded
    assert rows[0]["status"] == "timeout"
    rows = ensemble(case, 1, out_dir=tmp_path / "t", workers=1, retry_failed=True)
    assert rows[0]["status"] == "ok" and (tmp_path / "t" / rows[0]["file"]).is_file()


@pytest.mark.parametrize("how", ["SIGINT", pytest.param("SIGTERM", marks=pytest.mark.slow)])
def test_an_interrupted_run_resumes(case, tmp_path, how):
    """Ctrl-C (or a batch system's SIGTERM) in the middle of `pebigrid ensemble`: the
    rows done are kept, no half grid file is left, and the same command again runs only
    the rest."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "int"
    cmd = [sys.executable, "-m", "pebigrid", "ensemble", str(case), "-n", "4",
           "--workers", "1", "-o", str(out)]
    # (SIGINT as at a terminal: a shell's background job would have it ignored)
    run = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    t0 = time.perf_counter()
    while not (out / "results.csv").is_file() and time.perf_counter() - t0 < 300:
        time.sleep(0.05)
    run.send_signal(getattr(signal, how))
    _, err = run.communicate(timeout=120)
    assert run.returncode == 130, err
    assert "the same command again resumes" in err
    with (out / "results.csv").open() as f:
        done = {int(r["realisation"]) for r in csv.DictReader(f)}
    assert 1 <= len(done) < 4
    assert not list(out.glob(".realisation_*"))  # no half-written grid
    ran = []
    rows = ensemble(case, 4, out_dir=out, workers=1,
                    progress=lambda d, t, row: ran.append(int(row["realisation"])))
    assert sorted(ran) == sorted(set(range(4)) - done)
    assert [r["status"] for r in rows] == ["ok"] * 4


def test_a_folder_holds_one_ensemble(case, tmp_path):
    """Resuming into a folder of another seed, other overrides or an edited case would
    mix two ensembles (the old rows were kept as done): refused, naming what differs."""
    out = tmp_path / "one"
    ensemble(case, 1, seed=3, out_dir=out, workers=1)
    with pytest.raises(pebigrid.OptionError, match="another ensemble \\(its seed differ"):
        ensemble(case, 2, seed=4, out_dir=out, workers=1)
    with pytest.raises(pebigrid.OptionError, match="its overrides differ"):
        ensemble(case, 2, seed=3, out_dir=out, workers=1, overrides={"grid.cell_size": 9.0})
    case.write_text(CASE.replace("density = 0.02", "density = 0.03"))
    with pytest.raises(pebigrid.OptionError, match="case file's content"):
        ensemble(case, 2, seed=3, out_dir=out, workers=1)
    case.write_text(CASE)
    assert len(ensemble(case, 2, seed=3, out_dir=out, workers=1)) == 2  # the same: resumes


def test_bad_ensembles_are_refused_before_any_task(tmp_path, capsys):
    plain = tmp_path / "plain.toml"
    plain.write_text('[domain]\nsize = [1.0, 1.0]\n[grid]\ncell_size = 0.1\n')
    with pytest.raises(pebigrid.CaseFileError, match="needs \\[\\[fracture_sets\\]\\]"):
        ensemble(plain, 2, out_dir=tmp_path / "x", workers=1)
    assert main(["ensemble", str(plain), "-n", "2", "--workers", "1", "-o",
                 str(tmp_path / "x")]) == 2
    assert "fracture_sets" in capsys.readouterr().err
    with pytest.raises(pebigrid.CaseFileError, match="positive integer"):
        ensemble(plain, 0, out_dir=tmp_path / "x", workers=1)


@pytest.mark.slow
def test_local_cluster_gives_the_serial_grids(case, tmp_path):
    """Two Dask worker processes, the same grids bit for bit as one after the other."""
    pytest.importorskip("distributed")
    serial = ensemble(case, 4, seed=2, out_dir=tmp_path / "s", workers=1)
    boards = []
    dask = ensemble(case, 4, seed=2, out_dir=tmp_path / "d", workers=2,
                    dashboard=boards.append)
    if importlib.util.find_spec("bokeh") is not None:  # the ensemble extra has it
        assert len(boards) == 1 and boards[0].startswith("http"), boards
    def same(rows):
        return [{k: v for k, v in r.items() if k != "seconds"} for r in rows]

    assert same(serial) == same(dask)
    for a, b in zip(_grids(tmp_path / "s", 4), _grids(tmp_path / "d", 4)):
        assert np.array_equal(a.nodes, b.nodes)
        assert np.array_equal(a.face_nodes.indices, b.face_nodes.indices)
        assert np.array_equal(a.face_constraint, b.face_constraint)


@pytest.mark.slow
def test_a_dense_realisation_builds_without_numpy_warnings():
    """Realisation 5 of the bundled ensemble (examples/fracture_ensemble.toml, the
    benchmark's network (53 fractures) flattened a triangle in the
    DistMesh flips: numpy's divide warnings reached the user."""
    from pebigrid.cases.casefile import build_case, load_case, realise

    case = Path(__file__).resolve().parents[1] / "examples" / "fracture_ensemble.toml"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # (not the user's: the import system's, where the test session imported a module
        # by another route first; Python ignores it by default)
        warnings.simplefilter("ignore", ImportWarning)
        grid = build_case(realise(load_case(case), 5))
    assert grid.num_cells > 3000


CASE_3D = """
[domain]
size = [6.0, 6.0, 6.0]

[[fracture_sets]]
name = "sub-vertical"
density = 0.12
orientation = [90.0, 80.0, 20.0]
size = ["constant", 2.5]

[grid]
builder = "fracture3d"
cell_size = 0.5
"""


@pytest.mark.slow
def test_a_3d_ensemble_records_every_realisation(tmp_path):
    """Discs drawn in a box (P32), gridded by the 3D hierarchy: every realisation gets a
    row, with its grid or a refusal the builder names (a pebigrid error class, not a
    crash).  (Truncated at the box, most such networks are refused today: fractures
    reaching the box are the open 3D part of issue 15.)"""
    import pebigrid.errors as errors

    refusals = {name for name, c in vars(errors).items()
                if isinstance(c, type) and issubclass(c, errors.PebigridError)}
    case = tmp_path / "case3d.toml"
    case.write_text(CASE_3D)
    rows = ensemble(case, 3, seed=1, out_dir=tmp_path / "e3", workers=1, timeout=600)
    assert [r["realisation"] for r in rows] == [0, 1, 2]
    for r in rows:
        if r["status"] == "ok":
            g = pebigrid.read(tmp_path / "e3" / r["file"])
            assert g.dim == 3 and g.num_cells == r["cells"] and r["fractures"] >= 1
        else:
            assert r["status"] == "error", r
            assert r["error"].split(":")[0] in refusals, r["error"]
