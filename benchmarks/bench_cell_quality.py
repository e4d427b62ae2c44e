"""Benchmark: the cells a simulator gets -- shape, grading and time on the chapter's cases,
next to the previous behaviour and to MRST upr; then the cost as the grid grows.

    python benchmarks/bench_cell_quality.py            # the cases (about a minute)
    python benchmarks/bench_cell_quality.py --scaling  # also 1e4, 1e5, 1e6 cells
    python benchmarks/bench_cell_quality.py --random   # also 10 random 25-fracture networks

Measures (as ../shared/tools/cell_shape.py and pebigrid.checks.metrics): elongation =
diameter^2 / area (a regular hexagon is 1), neighbour ratio = larger / smaller area of two
cells sharing a face, smallest cell / h^2, non-convex cells, and pebigrid's TPFA
linear-pressure error with centroids (what MRST's computeTrans uses).

"before" is what the issue on cell quality measured on the previous builders (defaults);
"upr" is MRST upr measured here (../shared/NOTES.md).  The scaling part times
``pebi_grid_2d`` and ``composite_pebi_grid_2d`` on Example 1.3's faults and prints the
ratio to scipy's Delaunay triangulation of the grid's own sites, measured in the same run.
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np
from scipy.spatial import Delaunay

import pebigrid

from _timing import best_of  # noqa: E402 (benchmarks/, run as scripts)

EX13 = [np.array([[0.2, 0.2], [0.7, 0.05]]), np.array([[0.2, 0.05], [0.7, 0.2]]),
        np.array([[0.1, 0.4], [0.6, 0.6]]), np.array([[0.1, 0.7], [0.45, 0.7], [0.55, 0.3]])]
WELLS = [np.array([[0.1, 0.6], [0.2, 0.6], [0.3, 0.5], [0.4, 0.3]]), np.array([[0.8, 0.8]])]

# (cells, max elongation, max neighbour ratio, smallest / h^2) -- issue on cell quality
BEFORE = {
    "Example 1.3 pebi": (526, 4.6, 5.3, 0.09),
    "Example 1.3 composite": (441, 4.6, 4.0, 0.09),
    "Branets exact": (9905, 172, 29185, 2e-5),
    "Branets interpolate_fc": (5039, 54, 1032, 2e-5),
    "statistical fractures": (3352, 31, 465, 0.0),
    "geothermal 1.6.6": (4648, 226, 4067, 2e-5),
    # (3D: the figures of the day, elongation and neighbour ratio only)
    "two curved faults 3D": (None, 2.3, 5.2, None),
    "multilateral well 3D": (None, 2.0, 3.5, None),
}
UPR = {
    "Example 1.3 pebi": (590, 2.8, 2.6, 0.16),
    "Example 1.3 composite": (482, 2.9, 2.5, 0.25),
    "Branets interpolate_fc": (3263, 3.2, 4.1, 0.15),
}


def cases():
    br = pebigrid.load_example("branets")
    fr = pebigrid.load_example("fractures")
    geo = pebigrid.load_example("geothermal")
    hb = float(br["boundary"].max() / 50)   # the chapter's 14.4
    return [
        ("Example 1.3 pebi", 0.05, lambda: pebigrid.pebi_grid_2d(
            0.05, (1, 1), face_constraints=EX13)),
        ("Example 1.3 composite", 0.05, lambda: pebigrid.composite_pebi_grid_2d(
            0.05, (1, 1), face_constraints=EX13)),
        ("Figure 1.12 wells", 0.06, lambda: pebigrid.pebi_grid_2d(
            0.06, (1, 1), face_constraints=EX13, cell_constraints=WELLS,
            cc_refinement=True, cc_factor=0.2)),
        ("Branets exact", hb, lambda: pebigrid.pebi_grid_2d(
            hb, boundary=br["boundary"], face_constraints=br["faults"])),
        ("Branets interpolate_fc", hb, lambda: pebigrid.pebi_grid_2d(
            hb, boundary=br["boundary"], face_constraints=br["faults"],
            interpolate_fc=True)),
        ("statistical fractures", 3.75, lambda: pebigrid.composite_pebi_grid_2d(
            3.75, fr["domain"], face_constraints=fr["fractures"])),
        ("geothermal 1.6.6", 25.0, lambda: pebigrid.pebi_grid_2d(
            25.0, boundary=geo["boundary"], face_constraints=geo["faults"],
            cell_constraints=geo["wells"], interpolate_fc=True, cc_factor=0.2,
            cc_refinement=True, cc_eps=100.0)),
    ] + cases_3d()


def cases_3d():
    """The chapter's 3D worked examples at its cell sizes: two curved faults (1.6.4,
    h = 1/20) and the multilateral well (1.6.5, h = 1/25), as in ``examples/``."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
    from multilateral_well_3d import WELL
    from two_curved_faults_3d import curved_sheet

    h = 1 / 20
    sheets = [curved_sheet(lambda y, z: 0.3 + 0.08 * np.sin(np.pi * z) + 0.05 * (y - 0.5), h),
              curved_sheet(lambda y, z: 0.72 - 0.12 * (y - 0.5) ** 2
                           - 0.06 * np.cos(np.pi * z), h)]
    return [
        ("two curved faults 3D", h, lambda: pebigrid.composite_pebi_grid_3d(
            h, (1, 1, 1), face_constraints=sheets)),
        ("multilateral well 3D", 1 / 25, lambda: pebigrid.composite_pebi_grid_3d(
            1 / 25, (1, 1, 1), cell_constraints=WELL, cc_factor=0.5)),
    ]


def _row(name, h, G, t):
    q = pebigrid.quality(G, cell_size=h)
    ref = BEFORE.get(name)
    upr = UPR.get(name)

    def fmt(v):
        return "" if v is None else f"{v:g}"
    print(f"{name:24} {G.num_cells:6d} {t:7.2f} {q.max_elongation:7.2f} "
          f"{q.max_neighbour_volume_ratio:7.2f} {q.min_cell_volume_relative:8.3g} "
          f"{q.num_nonconvex_cells:4d} {q.tpfa_centroid_error:9.2e}   "
          f"{'/'.join(fmt(v) for v in ref) if ref else '':26} "
          f"{'/'.join(fmt(v) for v in upr) if upr else ''}", flush=True)


def scaling():
    print("\npebi_grid_2d / composite_pebi_grid_2d on Example 1.3's faults as the grid "
          "grows (ratio: time over scipy Delaunay of the grid's sites, same run)")
    print(f"{'builder':24} {'h':>8} {'cells':>8} {'time [s]':>9} {'us/cell':>8} "
          f"{'Delaunay [s]':>12} {'ratio':>6}")
    for name, fn in (("pebi_grid_2d", pebigrid.pebi_grid_2d),
                     ("composite_pebi_grid_2d", pebigrid.composite_pebi_grid_2d)):
        for h in (0.01, 0.00316, 0.001):
            t, G = best_of(lambda: fn(h, (1, 1), face_constraints=EX13),
                           1 if h < 0.002 else 2)
            td, _ = best_of(lambda: Delaunay(G.sites), 1 if h < 0.002 else 3)
            print(f"{name:24} {h:8.5f} {G.num_cells:8d} {t:9.2f} "
                  f"{1e6 * t / G.num_cells:8.1f} {td:12.2f} {t / td:6.1f}", flush=True)


def random_network(seed, n=25):
    """``n`` straight fractures of length 0.1-0.4 at uniform random centres and
    orientations in the unit square (clipped to it)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        c = rng.random(2)
        length = rng.uniform(0.1, 0.4)
        a = rng.random() * np.pi
        half = 0.5 * length * np.array([np.cos(a), np.sin(a)])
        out.append(np.clip(np.array([c - half, c + half]), 0.0, 1.0))
    return out


def sharpest_junction(lines):
    """The smallest angle [deg] at which two of ``lines`` (segments) cross or touch: the
    apex cell there cannot have an elongation below 1.3 / sin(angle)."""
    import shapely

    best = 90.0
    geoms = [shapely.LineString(ln) for ln in lines]
    for i in range(len(lines)):
        for j in range(i):
            if geoms[i].distance(geoms[j]) < 1e-9:
                u, v = np.diff(lines[i], axis=0)[0], np.diff(lines[j], axis=0)[0]
                c = abs(u @ v) / np.linalg.norm(u) / np.linalg.norm(v)
                best = min(best, float(np.degrees(np.arccos(min(c, 1.0)))))
    return best


def random_networks(h=0.05, count=10):
    print(f"\nrandom networks of 25 fractures in the unit square, h = {h} (bound: the apex "
          "elongation 1.3 / sin of the sharpest junction)")
    print(f"{'seed':>4} {'builder':24} {'cells':>6} {'t [s]':>6} {'elong':>6} {'ratio':>6} "
          f"{'min/h^2':>8} {'sharpest':>8} {'bound':>6}")
    for seed in range(count):
        lines = random_network(seed)
        theta = sharpest_junction(lines)
        for name, fn in (("pebi_grid_2d", pebigrid.pebi_grid_2d),
                         ("composite_pebi_grid_2d", pebigrid.composite_pebi_grid_2d)):
            try:
                t, G = best_of(lambda: fn(h, (1, 1), face_constraints=lines), 1)
            except pebigrid.PebigridError as err:
                print(f"{seed:4d} {name:24} refused: {err}")
                continue
            q = pebigrid.quality(G, cell_size=h)
            print(f"{seed:4d} {name:24} {G.num_cells:6d} {t:6.2f} {q.max_elongation:6.2f} "
                  f"{q.max_neighbour_volume_ratio:6.2f} {q.min_cell_volume_relative:8.2g} "
                  f"{theta:8.1f} {1.3 / np.sin(np.radians(theta)):6.2f}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scaling", action="store_true", help="also time 1e4..1e6 cells")
    ap.add_argument("--random", action="store_true",
                    help="also 10 random networks of 25 fractures")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    pebigrid.pebi_grid_2d(0.1, (1, 1), face_constraints=EX13)   # warm-up (numba)
    pebigrid.composite_pebi_grid_2d(0.1, (1, 1), face_constraints=EX13)
    print(f"{'case':24} {'cells':>6} {'t [s]':>7} {'elong':>7} {'ratio':>7} "
          f"{'min/h^2':>8} {'ncvx':>4} {'TPFA(c)':>9}   "
          f"{'before: cells/elong/ratio/min':26} upr")
    for name, h, fn in cases():
        t, G = best_of(fn, 1)
        _row(name, h, G, t)
    if args.random:
        random_networks()
    if args.scaling:
        scaling()


if __name__ == "__main__":
    main()
