"""Benchmark: does a model in map coordinates get the grid it gets in local coordinates?

    python benchmarks/bench_map_coordinates.py                 # 300 networks, both builders
    python benchmarks/bench_map_coordinates.py --cases 50 --builder pebi
    python benchmarks/bench_map_coordinates.py --cases 100 --builder composite3d

Every network of ``pebigrid.testing.random_fault_network_2d(seed, max_lines=5)`` (1-5
faults with crossings, T junctions, near-parallel copies, ends near the outline, 0-3
wells) is built in the unit square (cell size at least 0.05) and again scaled by 1e3
and shifted by (5e5, 6.2e6) (odd seeds) or scaled by 1e4 and shifted by (1e6, 1e6)
(even seeds), as a model in UTM would be.  The two grids are matched by site after
undoing the transform: "same" when the cell counts agree and every site has a partner
within 1e-6 of the domain width; "count" when the cell counts differ; "moved" when a
site has no partner.  Printed: one line per network that differs, then the counts per
builder, and the time per pair.  ``--builder composite3d`` does the same for
``composite_pebi_grid_3d`` on ``random_fault_network_3d`` (faults and wells in a box).
"""

from __future__ import annotations

import argparse
import time
import warnings
from collections import Counter

import numpy as np
from scipy.spatial import cKDTree

import pebigrid
from pebigrid.testing import random_fault_network_2d

BUILDERS = {"pebi": pebigrid.pebi_grid_2d, "composite": pebigrid.composite_pebi_grid_2d}


def match(G0, G1, scale, shift) -> tuple[str, str]:
    """``(outcome, detail)``: the local grid ``G0`` against the map grid ``G1``."""
    if G0.num_cells != G1.num_cells:
        return "count", f"{G0.num_cells} vs {G1.num_cells} cells"
    s0, s1 = G0.sites, (G1.sites - shift) / scale
    d = max(cKDTree(s1).query(s0)[0].max(), cKDTree(s0).query(s1)[0].max())
    return ("same" if d < 1e-6 else "moved"), f"largest site offset {d:.1e}"


def compare(seed: int, build) -> tuple[str, str]:
    """``(outcome, detail)`` for one network and builder."""
    h, box, lines, wells = random_fault_network_2d(seed, max_lines=5).scaled("unit")
    h = max(h, 0.05)
    scale, shift = (1e3, np.array([5e5, 6.2e6])) if seed % 2 else (1e4, np.array([1e6, 1e6]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            G0 = build(h, boundary=box, face_constraints=lines, cell_constraints=wells)
        except pebigrid.PebigridError as err:
            return "refused", type(err).__name__
        try:
            G1 = build(h * scale, boundary=box * scale + shift,
                       face_constraints=[p * scale + shift for p in lines],
                       cell_constraints=[w * scale + shift for w in wells])
        except pebigrid.PebigridError as err:
            return "refused in map coordinates only", str(err)[:120]
    return match(G0, G1, scale, shift)


def compare_3d(seed: int) -> tuple[str, str]:
    """The same for ``composite_pebi_grid_3d`` on ``random_fault_network_3d(seed)``
    (a box of side 1, and of side 1e3 or 1e4 at (5e5, 6.2e6, -3e3) or (1e6, 1e6, 0))."""
    from pebigrid.testing import random_fault_network_3d

    faults, wells, h = random_fault_network_3d(seed)
    scale, shift = ((1e3, np.array([5e5, 6.2e6, -3e3])) if seed % 2
                    else (1e4, np.array([1e6, 1e6, 0.0])))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            G0 = pebigrid.composite_pebi_grid_3d(h, (1, 1, 1), face_constraints=faults,
                                                 cell_constraints=wells)
        except pebigrid.PebigridError as err:
            return "refused", type(err).__name__
        try:
            G1 = pebigrid.composite_pebi_grid_3d(
                h * scale, (scale,) * 3, origin=shift,
                face_constraints=[p * scale + shift for p in faults],
                cell_constraints=[w * scale + shift for w in wells])
        except pebigrid.PebigridError as err:
            return "refused in map coordinates only", str(err)[:120]
    return match(G0, G1, scale, shift)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0, help="first seed")
    ap.add_argument("--builder", choices=["pebi", "composite", "both", "composite3d"],
                    default="both")
    args = ap.parse_args()
    names = list(BUILDERS) if args.builder == "both" else [args.builder]
    for name in names:
        counts, t0 = Counter(), time.perf_counter()
        for seed in range(args.seed, args.seed + args.cases):
            outcome, detail = (compare_3d(seed) if name == "composite3d"
                               else compare(seed, BUILDERS[name]))
            counts[outcome] += 1
            if outcome != "same":
                print(f"{name} seed {seed}: {outcome} ({detail})", flush=True)
        n = sum(counts.values())
        per = (time.perf_counter() - t0) / max(n, 1)
        print(f"{name}: {n} networks: " + ", ".join(f"{k} {v}" for k, v in counts.items())
              + f"  ({100.0 * counts['same'] / max(n, 1):.1f}% the same grid; "
              f"{per:.1f} s per pair)", flush=True)


if __name__ == "__main__":
    main()
