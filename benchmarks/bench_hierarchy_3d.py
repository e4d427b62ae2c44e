"""Benchmark: the 0D-3D PEBI-conformity hierarchy on the chapter's three surfaces (1.4.3).

Run on demand (not part of the test suite)::

    python benchmarks/bench_hierarchy_3d.py                # ds = 0.25 (chapter) and 0.125
    python benchmarks/bench_hierarchy_3d.py --ds 0.25 --repeat 3

For each ``ds`` (``gamma = ds / [1, 4, 8]``, box [0, 6]^3): the time of each level
(intersections, 1D, 2D, 3D) and, in the same process, of ``scipy.spatial.Delaunay`` of
the final 3D sites (``G.sites``); ``x/Del`` is each level's time over Delaunay's.  Best of
``--repeat``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.spatial import Delaunay

from pebigrid.hierarchy import (
    elliptic_surface_3d,
    line_grid_3d,
    surface_grid_3d,
    surface_intersections_3d,
    volume_grid_3d,
)

SURF = [elliptic_surface_3d([3, 3, 3], 1.5, 1.5, 0, 0, np.pi / 2),
        [[2, 2, 3.3], [5, 2, 3.3], [5, 4, 3.3], [2, 4, 3.3]],
        [[3, 1, 1], [3, 5, 1], [3, 5, 5], [3, 1, 5]]]


def _best(fn, repeat):
    best, out = np.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def run(ds: float, repeat: int) -> dict:
    g = ds / np.array([1.0, 4.0, 8.0])
    t0, I = _best(lambda: surface_intersections_3d(SURF), repeat)
    t1, g1 = _best(lambda: line_grid_3d(I, g[0], ds), repeat)
    t2, g2 = _best(lambda: surface_grid_3d(SURF, g1, I, ds, g[1]), repeat)
    t3, G = _best(lambda: volume_grid_3d([6, 6, 6], SURF, g2, ds, g[2]), repeat)
    td, _ = _best(lambda: Delaunay(G.sites), repeat)
    return dict(ds=ds, cells=G.num_cells, cells_2d=sum(x.grid.num_cells for x in g2),
                t0=t0, t1=t1, t2=t2, t3=t3, tdel=td)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ds", type=float, nargs="*", default=[0.25, 0.125])
    p.add_argument("--repeat", type=int, default=1)
    args = p.parse_args(argv)
    print(f"{'ds':>6} {'cells':>7} {'2D':>6} {'0D s':>8} {'1D s':>8} {'2D s':>7} {'3D s':>7} "
          f"{'Del s':>7} {'2D/Del':>7} {'3D/Del':>7} {'all/Del':>7}")
    for ds in args.ds:
        r = run(ds, args.repeat)
        tot = r["t0"] + r["t1"] + r["t2"] + r["t3"]
        print(f"{ds:6.3g} {r['cells']:7d} {r['cells_2d']:6d} {r['t0']:8.4f} {r['t1']:8.4f} "
              f"{r['t2']:7.3f} {r['t3']:7.3f} {r['tdel']:7.3f} {r['t2'] / r['tdel']:7.2f} "
              f"{r['t3'] / r['tdel']:7.2f} {tot / r['tdel']:7.2f}")


if __name__ == "__main__":
    main()
