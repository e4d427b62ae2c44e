"""Benchmark: how the simulator and viewer files of pebigrid grids read back, measured
against the well-kept libraries that write the same formats (issue 14).

Run on demand (not part of the test suite; needs the ``test`` extras: vtk, toughio)::

    python benchmarks/bench_exports.py            # 3D PEBI, layered, folded grids
    python benchmarks/bench_exports.py --cells 0.06

Printed, per grid:

* **VTK volumes**: ``vtkPolyhedron.ComputeVolume`` (divergence theorem) and
  ``vtkCellSizeFilter`` (ParaView's "Cell Size": a Delaunay tetrahedralisation of the
  cell's points) on our ``.vtu``, read by ``vtkXMLUnstructuredGridReader``: how many cells
  are off by more than 1e-9 relative and the largest error, written in map coordinates
  and near the origin.  Time to write our ``.vtu`` against VTK's own
  ``vtkXMLUnstructuredGridWriter`` re-saving the grid it read, and the two file sizes.
* **TOUGH precision**: the largest relative error of the volumes, areas and distances of
  our ``MESH`` as toughio reads it, against toughio's own writer given the same numbers
  (``toughio.write_input`` of an ``elements``/``connections`` dict): both are limited by
  TOUGH's 10-character fields, ours rounds where toughio truncates.  A 1e-9 agreement is
  impossible in that format; TOUGH3 users who need it write the geometry in MESH-free
  ways (e.g. ``.uge``-like tables of their own).
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

import pebigrid


def _grids(h: float):
    fault = np.array([[0.5, 0.0, 0.0], [0.6, 1.0, 0.0], [0.6, 1.0, 1.0], [0.5, 0.0, 1.0]])
    well = np.array([[0.2, 0.3, 0.15], [0.25, 0.5, 0.5], [0.3, 0.7, 0.85]])
    shift = np.array([4.5e5, 6.2e6, -2000.0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        comp = pebigrid.composite_pebi_grid_3d(
            h * 1000.0, (1000.0, 1000.0, 1000.0), origin=tuple(shift),
            face_constraints=[fault * 1000 + shift], cell_constraints=[well * 1000 + shift])
        g2 = pebigrid.pebi_grid_2d(h * 1000.0, (1000.0, 1000.0), origin=(4.5e5, 6.2e6),
                                   face_constraints=[[[4.502e5, 6.2001e6],
                                                      [4.503e5, 6.2009e6]]])
    layered = pebigrid.make_layered_grid(g2, [10.0, 20.0, 5.0, 15.0], z_top=1000.0)
    from pebigrid.geomodel import peaks

    folded = pebigrid.shift_depth(layered, lambda x, y: 5.0 * peaks(
        6 * (x - 4.5e5) / 1000 - 3, 6 * (y - 6.2e6) / 1000 - 3))
    return {"composite 3D": comp, "layered": layered, "folded layered": folded}


def _vtk_numbers(grid, folder: Path) -> dict:
    import vtk
    from vtk.util.numpy_support import vtk_to_numpy

    path = folder / "g.vtu"
    t0 = time.perf_counter()
    pebigrid.write(grid, path)
    t_ours = time.perf_counter() - t0
    reader = vtk.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    out = reader.GetOutput()
    writer = vtk.vtkXMLUnstructuredGridWriter()
    writer.SetFileName(str(folder / "vtk.vtu"))
    writer.SetInputData(out)
    t0 = time.perf_counter()
    writer.Write()
    t_vtk = time.perf_counter() - t0
    vol = grid.geometry.cell_volumes
    cv = np.array([out.GetCell(c).ComputeVolume() for c in range(grid.num_cells)])
    size = vtk.vtkCellSizeFilter()
    size.SetInputData(out)
    size.Update()
    cs = vtk_to_numpy(size.GetOutput().GetCellData().GetArray("Volume"))
    e_cv, e_cs = np.abs(cv - vol) / vol, np.abs(cs - vol) / vol
    return {"write s": t_ours, "vtk write s": t_vtk, "MB": path.stat().st_size / 1e6,
            "vtk MB": (folder / "vtk.vtu").stat().st_size / 1e6,
            "ComputeVolume off": int((e_cv > 1e-9).sum()), "ComputeVolume max": e_cv.max(),
            "CellSize off": int((e_cs > 1e-9).sum()), "CellSize max": e_cs.max()}


def _tough_numbers(grid, folder: Path) -> dict:
    import toughio

    from pebigrid.io.tough import read_tough_mesh

    conn = pebigrid.connections(grid, centers="centroids")
    pebigrid.write_tough_mesh(grid, folder / "MESH", centers="centroids")
    ours = read_tough_mesh(folder / "MESH")
    names = [str(n) for n in ours["names"]]
    centres = np.zeros((grid.num_cells, 3))
    centres[:, :grid.dim] = conn.centers
    parameters = {
        "elements": {n: {"material": "ROCK1", "volume": float(v), "center": list(c)}
                     for n, v, c in zip(names, conn.volumes, centres)},
        "connections": {names[a] + names[b]: {
            "permeability_direction": 1, "nodal_distances": [float(d1), float(d2)],
            "interface_area": float(s), "gravity_cosine_angle": 0.0}
            for (a, b), (d1, d2), s in zip(conn.cells, conn.distances, conn.areas)},
    }
    toughio.write_input(folder / "INFILE", parameters, file_format="tough",
                        block="mesh")
    theirs = toughio.read_input(folder / "INFILE", file_format="tough")
    tv = np.array([theirs["elements"][n]["volume"] for n in names])
    key = [names[a] + names[b] for a, b in conn.cells]
    ta = np.array([theirs["connections"][k]["interface_area"] for k in key])
    td = np.array([theirs["connections"][k]["nodal_distances"] for k in key])

    def worst(a, b):
        return float(np.max(np.abs(a - b) / np.abs(b)))

    return {"ours vol": worst(ours["volumes"], conn.volumes),
            "toughio vol": worst(tv, conn.volumes),
            "ours area": worst(ours["areas"], conn.areas),
            "toughio area": worst(ta, conn.areas),
            "ours dist": worst(ours["distances"], conn.distances),
            "toughio dist": worst(td, conn.distances)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=float, default=0.08,
                    help="cell size as a fraction of the 1000 m box (default 0.08)")
    args = ap.parse_args()
    for name, grid in _grids(args.cells).items():
        with tempfile.TemporaryDirectory() as d:
            folder = Path(d)
            v = _vtk_numbers(grid, folder)
            t = _tough_numbers(grid, folder)
        print(f"{name}: {grid.num_cells} cells")
        print(f"  VTK ComputeVolume: {v['ComputeVolume off']} cells off > 1e-9 (max "
              f"{v['ComputeVolume max']:.1e}, map coordinates); vtkCellSizeFilter: "
              f"{v['CellSize off']} off (max {v['CellSize max']:.1e})")
        print(f"  .vtu write {v['write s']:.3f} s, {v['MB']:.2f} MB; VTK's writer "
              f"{v['vtk write s']:.3f} s ({v['vtk write s'] / v['write s']:.2f}x), "
              f"{v['vtk MB']:.2f} MB ({v['vtk MB'] / v['MB']:.2f}x)")
        print(f"  TOUGH worst relative error  ours / toughio: volumes {t['ours vol']:.1e} / "
              f"{t['toughio vol']:.1e}, areas {t['ours area']:.1e} / "
              f"{t['toughio area']:.1e}, distances {t['ours dist']:.1e} / "
              f"{t['toughio dist']:.1e}")


if __name__ == "__main__":
    main()
