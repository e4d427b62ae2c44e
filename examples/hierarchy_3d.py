"""Section 1.4.3 of the upr chapter: a 3D PEBI grid conforming to three intersecting
fractures, built as a hierarchy of 0D, 1D, 2D and 3D grids (MRST ``uprBookSection43.m``).

A circular (16-gon) fracture in the plane y = 3, a horizontal rectangle at z = 3.3 and a
vertical rectangle at x = 3 meet in six intersection lines and one 0D point (3, 3, 3.3).
The lines are gridded first, then each surface (conforming to its lines), then the box
(conforming to the surfaces); ``G.face_constraint`` labels the faces on every surface.

    python examples/hierarchy_3d.py --out out/
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import pebigrid
from pebigrid.hierarchy import (
    elliptic_surface_3d,
    line_grid_3d,
    surface_grid_3d,
    surface_intersections_3d,
    volume_grid_3d,
)


def chapter_surfaces():
    return [elliptic_surface_3d([3, 3, 3], 1.5, 1.5, 0, 0, np.pi / 2),
            [[2, 2, 3.3], [5, 2, 3.3], [5, 4, 3.3], [2, 4, 3.3]],
            [[3, 1, 1], [3, 5, 1], [3, 5, 5], [3, 1, 5]]]


def main(argv: list[str] | None = None) -> list[Path]:
    parser = argparse.ArgumentParser(description="1.4.3: the PEBI-conformity hierarchy")
    parser.add_argument("--out", type=Path, default=Path("."), help="output folder")
    parser.add_argument("--small", action="store_true", help="coarse grid (for the tests)")
    parser.add_argument("--backend", default="auto", help="picture: auto, pyvista, matplotlib")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    ds = 0.3 if args.small else 0.25                 # the chapter's mesh size
    gamma = ds / np.array([1.0, 4.0, 8.0])           # offsets of the lower-dimensional sites

    surf = chapter_surfaces()
    intersections = surface_intersections_3d(surf)
    grids_1d = line_grid_3d(intersections, gamma[0], ds)
    grids_2d = surface_grid_3d(surf, grids_1d, intersections, ds, gamma[1])
    G = volume_grid_3d([6, 6, 6], surf, grids_2d, ds, gamma[2])

    print(f"{intersections.num_lines} intersection lines, "
          f"{intersections.num_points} 0D point(s)")
    for k, g in enumerate(grids_2d):
        on = G.face_constraint == k
        print(f"surface {k}: {g.grid.num_cells} 2D cells, {int(on.sum())} labelled 3D faces, "
              f"area ratio {G.info['surface_area_ratio'][k]:.4f}")
    print(f"{G.num_cells} cells, {G.num_faces} faces")

    png, vtu = args.out / "hierarchy_3d.png", args.out / "hierarchy_3d.vtu"
    # open the grid along the circular fracture (hide y < 3)
    pebigrid.save_grid_3d_png(G, png, cutaway=([3, 3, 3], [0, -1, 0]), backend=args.backend,
                              title="PEBI-conformity hierarchy (1.4.3)")
    pebigrid.write(G, vtu)
    return [png, vtu]


if __name__ == "__main__":
    main()
