"""Benchmark: make_layered_grid of a ~1e5-cell areal PEBI grid into 50 layers (5e6 cells).

Run on demand (not part of the test suite)::

    python benchmarks/bench_layered.py                 # 1e5 sites, 50 layers
    python benchmarks/bench_layered.py --sites 20000 --layers 10

Each case runs in a fresh subprocess so its peak memory (max RSS) is its own.  Printed in
the same run, next to each other: scipy's Delaunay of the areal sites (the reference cost
of one 2D triangulation), ``clipped_pebi_2d`` of them, the extrusion
(:func:`pebigrid.make_layered_grid`), and the 3D grid's geometry (``G.geometry``: face
areas, normals, centroids, cell volumes and centroids), which is
:func:`pebigrid.grid.geometry_3d.geometry_3d` (two compiled passes, no
per-triangle arrays).  Times are the best of ``--repeat`` runs after a warm-up on a small
grid, printed in seconds and as ratios to the Delaunay time.  The peak RSS covers the
whole case: areal grid, extrusion and geometry of all ``--layers`` layers, checked by
``sum(volumes) == area x thickness``.  For comparison the numpy reference geometry
(:func:`pebigrid.grid.geometry.fan_geometry_3d`: about 9 kB per cell, more memory than
this 23 GB machine has at 5e6 cells) runs on the top ``--generic-layers`` layers (default
2; 0 skips it), after the peak RSS of the lean path was taken.  Target (issue 7):
extrusion under 10 s, extrusion and geometry within 8 GB.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys

import numpy as np

from _timing import best_of  # noqa: E402 (benchmarks/, run as scripts)

BOX = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def run_case(n: int, layers: int, repeat: int, generic_layers: int) -> dict:
    from dataclasses import replace

    from scipy.spatial import Delaunay

    import pebigrid
    from pebigrid.grid.geometry import compute_geometry, fan_geometry_3d

    rng = np.random.default_rng(0)
    sites = rng.random((n, 2))
    small = pebigrid.clipped_pebi_2d(rng.random((500, 2)), BOX)      # warm-up
    compute_geometry(pebigrid.make_layered_grid(small, 1.0, num_layers=2))
    t_del, _ = best_of(lambda: Delaunay(sites), repeat)
    t_2d, g2 = best_of(lambda: pebigrid.clipped_pebi_2d(sites, BOX), repeat)
    rss0 = _rss_mb()
    thickness = np.linspace(1.0, 2.0, layers)
    t_ext, g3 = best_of(lambda: pebigrid.make_layered_grid(g2, thickness), repeat)
    rss1 = _rss_mb()
    # G.geometry is cached on the grid: time fresh copies (same arrays, no cache)
    t_geo, geo = best_of(lambda: replace(g3).geometry, repeat)
    rss2 = _rss_mb()
    vol = float(geo.cell_volumes.sum())
    expect = float(thickness.sum())               # unit square x total thickness
    out = dict(sites=n, layers=layers, cells_2d=g2.num_cells, cells=g3.num_cells,
               faces=g3.num_faces, nodes=g3.num_nodes, t_delaunay=t_del, t_clipped_2d=t_2d,
               t_extrude=t_ext, t_geometry=t_geo, volume_rel_error=abs(vol - expect) / expect,
               min_volume=float(geo.cell_volumes.min()), rss_before_mb=rss0,
               rss_after_extrude_mb=rss1, peak_rss_mb=rss2, generic_cells=0,
               t_generic=float("nan"), t_lean_same_cells=float("nan"))
    g3 = geo = None                               # free them before the comparison
    nl = min(layers, generic_layers)
    if nl > 0:
        sub = pebigrid.make_layered_grid(g2, thickness[:nl])
        t_gen, _ = best_of(lambda: fan_geometry_3d(sub), 1)
        t_lean, _ = best_of(lambda: compute_geometry(sub), repeat)
        out.update(generic_cells=sub.num_cells, t_generic=t_gen, t_lean_same_cells=t_lean)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sites", type=int, nargs="+", default=[100_000])
    ap.add_argument("--layers", type=int, default=50)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--generic-layers", type=int, default=2)
    ap.add_argument("--case", nargs=2, type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.case:
        print(json.dumps(run_case(args.case[0], args.case[1], args.repeat,
                                  args.generic_layers)))
        return
    print(f"{'sites':>8} {'layers':>6} {'cells':>9} {'faces':>9} {'Delaunay 2D [s]':>15} "
          f"{'clipped 2D':>10} {'extrude':>8} {'geometry':>8} {'extr. RSS [MB]':>14} "
          f"{'peak RSS [MB]':>13} {'vol. err':>8} {'generic of':>10} {'generic':>8} "
          f"{'lean':>8}")
    for n in args.sites:
        out = subprocess.run([sys.executable, __file__, "--case", str(n), str(args.layers),
                              "--repeat", str(args.repeat), "--generic-layers",
                              str(args.generic_layers)], check=True, capture_output=True,
                             text=True).stdout
        r = json.loads(out.strip().splitlines()[-1])
        d = r["t_delaunay"]
        print(f"{n:8d} {r['layers']:6d} {r['cells']:9d} {r['faces']:9d} {d:15.3f} "
              f"{r['t_clipped_2d'] / d:10.2f} {r['t_extrude'] / d:8.2f} "
              f"{r['t_geometry'] / d:8.2f} {r['rss_after_extrude_mb']:14.0f} "
              f"{r['peak_rss_mb']:13.0f} {r['volume_rel_error']:8.1e} "
              f"{r['generic_cells']:10d} {r['t_generic'] / d:8.2f} "
              f"{r['t_lean_same_cells'] / d:8.2f}", flush=True)
    print("times after the Delaunay column are ratios to it; 'generic' / 'lean': geometry "
          "of the top --generic-layers layers by the generic 3D code / the layered path")


if __name__ == "__main__":
    main()
