"""Benchmark: ensembles of fracture realisations on 1 and 2 Dask workers (issue 17).

Run on demand (needs the ``ensemble`` extra, dask.distributed)::

    python benchmarks/bench_ensemble.py                   # 20 realisations
    python benchmarks/bench_ensemble.py --realisations 100 --workers 1 2

Each run grids the same realisations of a 2D statistical network: the bundled
statistical-fractures outline (35 m x 120 m), two fracture sets drawn per realisation
(``[[fracture_sets]]``), the composite builder. First with ``workers=1`` (no Dask: one
after the other, the baseline of this run), then on a ``LocalCluster`` of each count
given. Printed: realisations per minute, the speed-up against the baseline, whether every
grid equals the baseline's, bit for bit, and the failure classes. Last comes an estimate
of what 10^4 realisations need on N machines. It is worked out from the measured cost of
one task (build, process start, write) and from Dask's own published per-task scheduler
overhead, about 1 ms (distributed docs, "Scheduling overhead"); that overhead is
negligible against tasks of seconds.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

#: the bundled ensemble example (two fracture sets, composite builder, h = 2.4 m)
ROOT = Path(__file__).resolve().parents[1]
CASE = ROOT / "examples" / "fracture_ensemble.toml"


def main() -> None:
    from pebigrid.cases.ensemble import ensemble

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--realisations", type=int, default=20)
    ap.add_argument("--workers", type=int, nargs="+", default=[2])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        case = CASE
        runs = {}
        for w in [1, *args.workers]:
            out = tmp / f"w{w}"
            t0 = time.perf_counter()
            rows = ensemble(case, args.realisations, seed=args.seed, out_dir=out, workers=w)
            runs[w] = (time.perf_counter() - t0, rows, out)
        base_t, base_rows, base_out = runs[1]
        print(f"{args.realisations} realisations of a 2D statistical network "
              f"(composite builder, h = 2.4 m)")
        print(f"{'workers':>7} {'time [s]':>9} {'real./min':>10} {'speed-up':>9} "
              f"{'same grids':>10}  status")
        for w, (t, rows, out) in runs.items():
            same = all(_same(base_out, out, r["realisation"]) for r in rows
                       if r["status"] == "ok")
            status = {}
            for r in rows:
                status[r["status"]] = status.get(r["status"], 0) + 1
            print(f"{w:7d} {t:9.1f} {60 * len(rows) / t:10.1f} {base_t / t:9.2f} "
                  f"{'yes' if same else 'NO':>10}  {status}")
        ok = [r for r in base_rows if r["status"] == "ok"]
        cells = float(np.mean([r["cells"] for r in ok])) if ok else float("nan")
        # a task's cost on one core beside others: the widest run's time per task and core
        w_max = max(runs)
        task = runs[w_max][0] * w_max / args.realisations
        print(f"\nper task: {task:.2f} s on one core beside {w_max - 1} other(s), for "
              f"{cells:.0f} cells on average (process start, imports, build, write)")
        for machines, cores in ((1, 2), (10, 16), (100, 32)):
            workers = machines * cores
            minutes = 1e4 * (task + 1e-3) / workers / 60
            print(f"10^4 realisations on {machines:3d} machine(s) x {cores:2d} cores: "
                  f"~{minutes:7.1f} min (+ about a minute of cluster start; the "
                  f"scheduler's ~1 ms per task is {1e4 * 1e-3 / 60:.1f} min in all)")


def _same(a: Path, b: Path, k: int) -> bool:
    import pebigrid

    ga = pebigrid.read(a / f"realisation_{k}.npz")
    gb = pebigrid.read(b / f"realisation_{k}.npz")
    return bool(np.array_equal(ga.nodes, gb.nodes) and
                np.array_equal(ga.face_nodes.indices, gb.face_nodes.indices) and
                np.array_equal(ga.cell_faces.indices, gb.cell_faces.indices))


if __name__ == "__main__":
    main()
