"""Benchmark: conforming 2D builders on the chapter's cases, against scipy's Delaunay of the
final sites (measured in the same run), with face-length ratios next to the reference's.

    python benchmarks/bench_conforming_2d.py

"face ratio" is the longest over the shortest face; "face/cell" the shortest face over the
square root of its smaller cell's area (the measure that matters on graded grids).

Reference (MRST upr in GNU Octave on this kind of machine, ../shared/NOTES.md): Example
1.3 pebiGrid2D 1.72 s (590 cells, 1716 faces, ratio 1860), compositePebiGrid2D 1.20 s
(482 cells, 1105 faces, ratio 969); Branets pebiGrid2D 13.2 s (3263 cells).
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial import Delaunay

import pebigrid

from _timing import best_of  # noqa: E402 (benchmarks/, run as scripts)

LINES = [np.array([[0.2, 0.2], [0.7, 0.05]]), np.array([[0.2, 0.05], [0.7, 0.2]]),
         np.array([[0.1, 0.4], [0.6, 0.6]]), np.array([[0.1, 0.7], [0.45, 0.7], [0.55, 0.3]])]


def main() -> None:
    warnings.simplefilter("ignore")
    br = pebigrid.load_example("branets")
    fr = pebigrid.load_example("fractures")
    h = float(br["boundary"].max() / 50)  # the chapter's max(bdr(:)) / 50 = 14.4
    cases = [
        ("Example 1.3 composite", lambda: pebigrid.composite_pebi_grid_2d(
            0.05, (1, 1), face_constraints=LINES), 1.20, 969),
        ("Example 1.3 pebi", lambda: pebigrid.pebi_grid_2d(
            0.05, (1, 1), face_constraints=LINES), 1.72, 1860),
        ("Branets pebi", lambda: pebigrid.pebi_grid_2d(
            h, boundary=br["boundary"], face_constraints=br["faults"], interpolate_fc=True),
         13.2, None),
        ("Branets composite", lambda: pebigrid.composite_pebi_grid_2d(
            h, boundary=br["boundary"], face_constraints=br["faults"], interpolate_fc=True),
         None, None),
        ("Fractures composite", lambda: pebigrid.composite_pebi_grid_2d(
            2.0, boundary=fr["boundary"], face_constraints=fr["fractures"]), None, None),
        ("Branets composite 1e5", lambda: pebigrid.composite_pebi_grid_2d(
            h / 6.6, boundary=br["boundary"], face_constraints=br["faults"],
            interpolate_fc=True), None, None),
    ]
    for _, fn, _, _ in cases[:2]:
        fn()  # warm-up (numba kernels are compiled once and cached on disk)
    print(f"{'case':24} {'cells':>7} {'faces':>7} {'time [s]':>9} {'Delaunay [s]':>12} "
          f"{'ratio':>6} {'MRST [s]':>9} {'face ratio':>11} {'MRST ratio':>10} "
          f"{'face/cell':>9}")
    for name, fn, ref_t, ref_ratio in cases:
        t, g = best_of(fn, 1 if "1e5" in name else 3)
        td, _ = best_of(lambda: Delaunay(g.sites), 3)
        q = pebigrid.quality(g)
        print(f"{name:24} {g.num_cells:7d} {g.num_faces:7d} {t:9.3f} {td:12.4f} "
              f"{t / td:6.1f} {ref_t if ref_t else '':>9} {q.face_area_ratio:11.3g} "
              f"{ref_ratio if ref_ratio else '':>10} {q.min_relative_face_area:9.2e}",
              flush=True)


if __name__ == "__main__":
    main()
