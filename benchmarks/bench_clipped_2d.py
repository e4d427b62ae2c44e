"""Benchmark: clipped_pebi_2d against scipy's Delaunay of the same sites, and grid geometry.

Run on demand (not part of the test suite)::

    python benchmarks/bench_clipped_2d.py            # 1e5 and 1e6 sites
    python benchmarks/bench_clipped_2d.py --sizes 100000

Each case runs in a fresh subprocess so its peak memory (max RSS) is its own.  Times are
the best of ``--repeat`` runs after one warm-up (numba compilation is cached on disk).
Printed ratios compare times measured in the same process; a ratio <= 1.0 means
``clipped_pebi_2d`` (the whole grid, topology and labels) is no slower than
``scipy.spatial.Delaunay`` (triangulation only).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
from pathlib import Path

import numpy as np

from _timing import best_of  # noqa: E402 (benchmarks/, run as scripts)

HERE = Path(__file__).resolve().parent


def _sites(domain: str, n: int, seed: int = 0):
    import shapely

    import pebigrid

    rng = np.random.default_rng(seed)
    if domain == "unit":
        return rng.random((n, 2)), np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    boundary = pebigrid.load_example("branets")["boundary"]
    poly = shapely.Polygon(boundary)
    x0, y0, x1, y1 = poly.bounds
    out = np.zeros((0, 2))
    while len(out) < n:
        cand = np.column_stack([rng.uniform(x0, x1, 2 * n), rng.uniform(y0, y1, 2 * n)])
        out = np.vstack([out, cand[shapely.contains_xy(poly, cand[:, 0], cand[:, 1])]])
    return out[:n], boundary


def run_case(domain: str, n: int, repeat: int) -> dict:
    from scipy.spatial import Delaunay

    import pebigrid
    from pebigrid.grid.geometry import compute_geometry

    sites, boundary = _sites(domain, n)
    small, sb = _sites(domain, 1000, seed=1)
    compute_geometry(pebigrid.clipped_pebi_2d(small, sb))  # warm-up: compile / load cache
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t_pebi, g = best_of(lambda: pebigrid.clipped_pebi_2d(sites, boundary), repeat)
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t_geom, _ = best_of(lambda: compute_geometry(g), repeat)
    t_del, _ = best_of(lambda: Delaunay(sites), repeat)
    return dict(domain=domain, n=n, cells=g.num_cells, faces=g.num_faces, t_pebi=t_pebi,
                t_delaunay=t_del, ratio=t_pebi / t_del, t_geometry=t_geom,
                us_per_cell=1e6 * t_pebi / g.num_cells, rss_before_mb=rss0,
                peak_rss_mb=rss1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100_000, 1_000_000])
    ap.add_argument("--domains", nargs="+", default=["unit", "branets"])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--case", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.case:
        print(json.dumps(run_case(args.case[0], int(args.case[1]), args.repeat)))
        return
    print(f"{'domain':8} {'sites':>9} {'cells':>9} {'pebi [s]':>9} {'Delaunay [s]':>12} "
          f"{'ratio':>6} {'us/cell':>8} {'geometry [s]':>12} {'peak RSS [MB]':>13}")
    for domain in args.domains:
        for n in args.sizes:
            out = subprocess.run([sys.executable, __file__, "--case", domain, str(n),
                                  "--repeat", str(args.repeat)], check=True,
                                 capture_output=True, text=True).stdout
            r = json.loads(out.strip().splitlines()[-1])
            print(f"{domain:8} {n:9d} {r['cells']:9d} {r['t_pebi']:9.3f} "
                  f"{r['t_delaunay']:12.3f} {r['ratio']:6.2f} {r['us_per_cell']:8.2f} "
                  f"{r['t_geometry']:12.3f} {r['peak_rss_mb']:13.0f}", flush=True)


if __name__ == "__main__":
    main()
