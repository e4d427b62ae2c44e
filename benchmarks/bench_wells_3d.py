"""Benchmark: composite_pebi_grid_3d with the multilateral well of the chapter (1.6.5).

Run on demand (not part of the test suite)::

    python benchmarks/bench_wells_3d.py                 # ~1e4 and ~1e5 cells
    python benchmarks/bench_wells_3d.py --cells 10000 --prot

For each size: the whole builder (lattice, well sites, conflict removal, mirrored PEBI
grid, labels) and, in the same process, ``scipy.spatial.Delaunay`` of the same sites
(the grid's ``G.sites``); the ratio ``build/Del`` compares the two.  Best of ``--repeat``.
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.spatial import Delaunay

import pebigrid

from _timing import best_of  # noqa: E402 (benchmarks/, run as scripts)

ML_WELL = [
    [[0.5, 0.5, 1.0], [0.5, 0.5, 0.75]],
    [[0.5, 0.5, 0.75], [1 / 5, 0.5, 0.5], [1 / 6, 0.5, 1 / 6]],
    [[0.5, 0.5, 0.75], [4 / 5, 0.5, 0.5], [5 / 6, 0.5, 1 / 6]],
    [[0.5, 0.5, 0.75], [0.5, 0.5, 0.5]],
    [[0.5, 0.5, 0.5], [3 / 5, 0.5, 1 / 3], [2 / 3, 0.5, 0.0]],
    [[0.5, 0.5, 0.5], [2 / 5, 0.5, 1 / 3], [1 / 3, 0.5, 0.0]],
]


def run(cells: int, repeat: int, prot: bool) -> dict:
    n = max(2, round(cells ** (1 / 3)))
    h = 1.0 / n

    def build():
        return pebigrid.composite_pebi_grid_3d(h, (1, 1, 1), cell_constraints=ML_WELL,
                                               cc_factor=0.5, prot_layer=prot)

    build()  # warm-up (numba kernels)
    t_build, G = best_of(build, repeat)
    t_del, _ = best_of(lambda: Delaunay(G.sites), repeat)
    r = pebigrid.testing.well_cell_offsets(G, ML_WELL)
    return dict(cells=G.num_cells, well_cells=int(r.cells.size), build_s=t_build,
                delaunay_s=t_del, ratio=t_build / t_del,
                us_per_cell=1e6 * t_build / G.num_cells,
                median_offset_ratio=float(np.median(r.ratio)),
                max_offset_ratio=float(r.ratio.max()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, nargs="*", default=[10_000, 100_000])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--prot", action="store_true", help="protection rings around the well")
    args = ap.parse_args()
    print(f"{'cells':>8} {'well':>5} {'build s':>8} {'Delaunay s':>10} {'build/Del':>9} "
          f"{'us/cell':>8} {'med off':>8} {'max off':>8}")
    for c in args.cells:
        r = run(c, args.repeat, args.prot)
        print(f"{r['cells']:8d} {r['well_cells']:5d} {r['build_s']:8.3f} "
              f"{r['delaunay_s']:10.3f} {r['ratio']:9.2f} {r['us_per_cell']:8.1f} "
              f"{r['median_offset_ratio']:8.4f} {r['max_offset_ratio']:8.4f}")


if __name__ == "__main__":
    main()
