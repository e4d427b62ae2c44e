"""Compiling the numba kernels ahead (pebigrid.warmup, ``pebigrid warm-up``) and the
first-run note of the command line."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from pebigrid import warmup
from pebigrid.cli import main


def test_stages_and_scopes():
    assert {scope for _, scope, _ in warmup.STAGES} == {"2d", "3d"}
    with pytest.raises(ValueError, match="unknown scope"):
        warmup.warm_up(["4d"])
    with pytest.raises(ValueError, match="scope must be one of"):
        warmup.kernels_cached("4d")


def test_kernels_are_cached_after_warm_up():
    warmup.warm_up(["2d"])  # compiled by now in this session; loads or compiles them
    assert warmup.kernels_cached("2d") is True


def test_warm_up_command_names_each_stage(capsys):
    assert main(["warm-up", "--scope", "2d"]) == 0
    out, err = capsys.readouterr()
    names = [name for name, scope, _ in warmup.STAGES if scope == "2d"]
    for k, name in enumerate(names, 1):
        assert f"compiling [{k}/{len(names)}] {name}" in err
    assert "kernels compiled and cached" in out


@pytest.mark.parametrize("cold", [True, False])
def test_demo_says_so_when_it_compiles(tmp_path, capsys, monkeypatch, cold):
    calls = []
    monkeypatch.setattr(warmup, "kernels_cached", lambda scope="2d": not cold)
    monkeypatch.setattr(warmup, "warm_up",
                        lambda scopes, progress=None: calls.append(tuple(scopes)) or [])
    assert main(["demo", "fractures", "--cells", "50", "-o", str(tmp_path / "g.vtu"),
                 "--no-plot"]) == 0
    err = capsys.readouterr().err
    assert ("first run: compiling" in err) == cold
    assert calls == ([("2d",)] if cold else [])


@pytest.mark.slow
def test_warm_up_compiles_what_the_demo_needs(tmp_path):
    """From an empty cache: after the 2D warm-up, the README's demo compiles no kernel of
    ours (the stages run the same kernels with the same argument types); after the 3D one
    too, no kernel has been compiled for two signatures."""
    code = f"""
from numba.core import event
from pebigrid.warmup import warm_up, kernels_cached
assert kernels_cached("2d") is False
warm_up(["2d"])
assert kernels_cached("2d") is True
compiled = []
class Listener(event.Listener):
    def on_start(self, ev):
        pass
    def on_end(self, ev):
        compiled.append(ev.data["dispatcher"].py_func.__module__)
event.register("numba:compile", Listener())
from pebigrid.cli import main
assert main(["demo", "branets", "-o", {str(tmp_path / "b.vtu")!r}, "--no-plot"]) == 0
print("COMPILED", sorted(m for m in compiled if m.startswith("pebigrid")))
warm_up(["3d"])
import sys
from numba.core.registry import CPUDispatcher
for name, module in list(sys.modules.items()):
    for attr, f in list(vars(module).items()) if name.startswith("pebigrid") else []:
        if isinstance(f, CPUDispatcher) and f.__module__ == name:
            sigs = [str(s) for s in f.signatures]
            if len(sigs) > 1 or any("Literal" in s for s in sigs):
                print("RECOMPILED", name, attr, sigs)
"""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=900)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "COMPILED []" in run.stdout, run.stdout[-2000:]
    assert "first run" not in run.stderr
    # each kernel compiles one signature: a literal constant or a second integer width at
    # one call site would compile it again (seconds each, on every first run)
    assert "RECOMPILED" not in run.stdout, run.stdout[-3000:]


@pytest.mark.slow
def test_parallel_variants_give_the_serial_grids(monkeypatch):
    """The parallel kernels (chosen from 32 768 cells) give the serial kernels' cells, bit
    for bit: forced on small grids here, 2D clipping, the CVT's moments and 3D clipping."""
    import numpy as np

    from pebigrid.optimize import _cvt_kernels
    from pebigrid.optimize.cvt import cpg_2d
    from pebigrid.voronoi import _kernels, _kernels_clip3d
    from pebigrid.voronoi.clipped_2d import clipped_pebi_2d
    from pebigrid.voronoi.clipped_3d import clipped_pebi_3d

    rng = np.random.default_rng(3)
    ell = [[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]]
    s2 = rng.random((4000, 2)) * 2
    s2 = s2[(s2[:, 0] < 1) | (s2[:, 1] < 1)]
    s3 = rng.random((800, 3)) * [2, 2, 1]
    s3 = s3[(s3[:, 0] < 1) | (s3[:, 1] < 1)]

    def build():
        return (clipped_pebi_2d(s2, ell), cpg_2d(s2[:400], ell, max_iter=5, seed=0),
                clipped_pebi_3d(s3, (ell, 0.0, 1.0)))

    serial = build()
    import contextlib

    from pebigrid import _threads

    monkeypatch.setattr(_threads, "serial_below", lambda *a, **k: contextlib.nullcontext())
    for module in (_kernels, _cvt_kernels, _kernels_clip3d):
        monkeypatch.setattr(module, "parallel_pays", lambda work, threshold=0: work > 0)
    parallel = build()
    assert _kernels._clip_cells_grid_parallel.signatures  # the parallel variants ran
    assert _cvt_kernels._cell_moments_parallel.signatures
    assert _kernels_clip3d._clip_parts_parallel.signatures
    for a, b in zip(serial, parallel):
        assert np.array_equal(a.nodes, b.nodes)
        assert np.array_equal(a.face_nodes.indices, b.face_nodes.indices)
        assert np.array_equal(a.cell_faces.indices, b.cell_faces.indices)
