"""Every 3D builder's grid, written as .vtu, read by VTK itself (the vtk package, as
ParaView does):

* VTK's own polyhedron volumes (``vtkPolyhedron.ComputeVolume``: the divergence theorem
  over VTK's triangulation of the faces) equal pebigrid's to 1e-9 relative; non-planar
  faces (folded layers) are written split into the triangles pebigrid measures.  In map
  coordinates (10^6 m) VTK's sum of tetrahedra from the origin carries its own round-off,
  eps (|x| / h)^2 (~1e-5): the same grid written near the origin agrees to 1e-9.
* ``vtkCellValidator`` finds no invalid cell but "Nonconvex" ones: the cells that hold
  the reflex edge of an L-shaped prism from ``clipped_pebi_3d`` (the 2.5D route,
  ``clipped_pebi_2d(convex_corners=True)`` then layers, has none), every cell of a folded grid (a bent face is
  concave on one side), and cells convex to round-off (no node 1e-9 h outside a face
  plane) that VTK's tight test flags.  In map coordinates its tests lose the digits they
  need (false "IntersectingEdges", "FacesOrientedIncorrectly"): it is run near the origin.

Not asserted, measured in benchmarks/bench_vtk_volumes.py: ``vtkCellSizeFilter``
(ParaView's "Cell Size") measures a polyhedron by a Delaunay tetrahedralisation of its
points, the convex hull: wrong for non-convex cells and, where that triangulation fails,
for a few convex ones.
"""

from __future__ import annotations

import functools
import warnings

import numpy as np
import pytest
import shapely

import pebigrid

vtk = pytest.importorskip("vtk")
from vtk.util.numpy_support import vtk_to_numpy  # noqa: E402

VALID, NONCONVEX, MISORIENTED = 0, 16, 32
L_SHAPE = [[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]]


def _quiet(fn, *a, **k):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*a, **k)


def _prism_sites(poly, n, seed):
    rng = np.random.default_rng(seed)
    P = shapely.Polygon(poly)
    x0, y0, x1, y1 = P.bounds
    out = np.zeros((0, 3))
    while len(out) < n:
        p = rng.random((4 * n, 3)) * [x1 - x0, y1 - y0, 1.0] + [x0, y0, 0.0]
        out = np.vstack([out, p[shapely.contains_xy(P, p[:, 0], p[:, 1])]])
    return out[:n] * 1000.0 + [4.5e5, 6.2e6, -2000.0]


@functools.lru_cache(maxsize=None)
def _layered():
    g2 = _quiet(pebigrid.pebi_grid_2d, 60.0, (1000.0, 1000.0), origin=(4.5e5, 6.2e6),
                face_constraints=[[[4.502e5, 6.2001e6], [4.503e5, 6.2009e6]]])
    return pebigrid.make_layered_grid(g2, [10.0, 20.0, 5.0], z_top=1000.0)


def _grid(name):
    if name == "cartesian":
        return pebigrid.cartesian_grid_3d((4, 3, 2), (4.0, 3.0, 2.0))
    if name == "clipped_box":
        rng = np.random.default_rng(3)
        box = [[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)]
        return pebigrid.clipped_pebi_3d(rng.random((300, 3)), box)
    if name == "mirrored_box":
        rng = np.random.default_rng(4)
        box = [[x, y, z] for x in (0, 2) for y in (0, 1) for z in (0, 1)]
        return pebigrid.mirrored_pebi_3d(rng.random((300, 3)) * [2, 1, 1], box)
    if name == "L_prism":
        L = np.array(L_SHAPE) * 1000.0 + [4.5e5, 6.2e6]
        return pebigrid.clipped_pebi_3d(_prism_sites(L_SHAPE, 300, 1),
                                        (L, -2000.0, -1000.0))
    if name == "L_layered_convex":   # the 2.5D route to an L-shaped prism, corners kept
        rng = np.random.default_rng(2)   # convex (clipped_pebi_2d(convex_corners=True))
        L = np.array(L_SHAPE, float) * 1000.0 + [4.5e5, 6.2e6]
        g2 = pebigrid.clipped_pebi_2d(rng.random((400, 2)) * 2000.0 + [4.5e5, 6.2e6], L,
                                      convex_corners=True)
        return pebigrid.make_layered_grid(g2, [100.0, 200.0], z_top=1000.0)
    if name == "composite":
        fault = np.array([[0.5, 0.0, 0.0], [0.6, 1.0, 0.0], [0.6, 1.0, 1.0], [0.5, 0.0, 1.0]])
        well = np.array([[0.2, 0.3, 0.15], [0.25, 0.5, 0.5], [0.3, 0.7, 0.85]])
        return _quiet(pebigrid.composite_pebi_grid_3d, 0.1, (1, 1, 1),
                      face_constraints=[fault], cell_constraints=[well])
    if name == "hierarchy":
        surf = [pebigrid.elliptic_surface_3d([3, 3, 3], 1.5, 1.5, 0, 0, np.pi / 2),
                [[2, 2, 3.3], [5, 2, 3.3], [5, 4, 3.3], [2, 4, 3.3]],
                [[3, 1, 1], [3, 5, 1], [3, 5, 5], [3, 1, 5]]]
        ds = 0.5
        inter = pebigrid.surface_intersections_3d(surf)
        g1 = pebigrid.line_grid_3d(inter, ds)
        g2 = pebigrid.surface_grid_3d(surf, g1, inter, ds, ds / 4)
        return _quiet(pebigrid.volume_grid_3d, [6, 6, 6], surf, g2, ds, ds / 8)
    if name == "layered":
        return _layered()
    if name == "folded":
        from pebigrid.geomodel import peaks

        return pebigrid.shift_depth(_layered(), lambda x, y: 5.0 * peaks(
            6 * (x - 4.5e5) / 1000 - 3, 6 * (y - 6.2e6) / 1000 - 3))
    if name == "eroded":
        comp = np.arange(_layered().num_cells // 3) % 2
        return pebigrid.erode_layers(_layered(), comp, [0, 1], [1, 0])[0]
    raise KeyError(name)


def _read_with_vtk(grid, tmp_path):
    pebigrid.write(grid, tmp_path / "g.vtu")
    reader = vtk.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(tmp_path / "g.vtu"))
    reader.Update()
    return reader.GetOutput()


@pytest.mark.parametrize("name", ["cartesian", "clipped_box", "mirrored_box", "L_prism",
                                  "L_layered_convex", "composite", "hierarchy", "layered",
                                  "folded", "eroded"])
def test_vtk_measures_our_cells(name, tmp_path):
    from dataclasses import replace

    grid = _grid(name)
    out = _read_with_vtk(grid, tmp_path)
    assert out.GetNumberOfCells() == grid.num_cells
    vol = grid.geometry.cell_volumes
    theirs = np.array([out.GetCell(c).ComputeVolume() for c in range(grid.num_cells)])
    # VTK sums tetrahedra from the origin: in map coordinates (10^6 m) its own round-off
    # is eps (|x| / h)^2 relative, ~1e-5 here; near the origin the same file agrees to
    # round-off
    x = float(np.abs(grid.nodes).max())
    h = float(np.cbrt(vol.min()))
    assert np.all(np.abs(theirs - vol) / vol < 1e-9 + 1e-14 * (x / h) ** 2), name
    shift = grid.nodes.min(axis=0)
    local = replace(grid, nodes=grid.nodes - shift, sites=grid.sites - shift)
    near = _read_with_vtk(local, tmp_path)
    theirs = np.array([near.GetCell(c).ComputeVolume() for c in range(grid.num_cells)])
    assert np.all(np.abs(theirs - local.geometry.cell_volumes) / vol < 1e-9), name
    # vtkCellValidator, on the file near the origin (in map coordinates its tests lose
    # the digits they need: false "IntersectingEdges" and "FacesOrientedIncorrectly")
    validator = vtk.vtkCellValidator()
    validator.SetInputData(near)
    validator.Update()
    state = vtk_to_numpy(validator.GetOutput().GetCellData().GetArray("ValidityState"))
    bad = np.flatnonzero(state != VALID)
    if name == "folded":      # bent faces: every cell is concave on one side
        assert set(state[bad].tolist()) <= {NONCONVEX}
        return
    if name == "L_prism":     # the cells that hold the reflex edge
        assert set(state[bad].tolist()) <= {NONCONVEX, NONCONVEX | MISORIENTED}
        corner = np.array([1000.0, 1000.0])
        cn = local.cell_nodes
        lo = np.minimum.reduceat(local.nodes[cn.indices, :2], cn.indptr[:-1])
        hi = np.maximum.reduceat(local.nodes[cn.indices, :2], cn.indptr[:-1])
        holds = np.all((lo <= corner + 1e-6) & (hi >= corner - 1e-6), axis=1)
        assert holds.any() and holds[bad].sum() >= 1
        bad = bad[~holds[bad]]
    # anything else VTK flags is "Nonconvex" for a cell convex to round-off: no node
    # lies more than 1e-9 h outside any face plane of its cell
    assert set(state[bad].tolist()) <= {NONCONVEX}, (name, bad[:10], state[bad[:10]])
    for c in bad:
        assert _outside(local, c) < 1e-9 * np.cbrt(vol[c]), (name, c)


def _outside(grid, c):
    """How far the cell's nodes reach outside the planes of its faces (0 if convex)."""
    geo = grid.geometry
    faces = grid.cell_faces.indices[grid.cell_faces.indptr[c]:grid.cell_faces.indptr[c + 1]]
    nodes = grid.nodes[np.unique(np.concatenate(
        [grid.face_nodes.indices[grid.face_nodes.indptr[f]:grid.face_nodes.indptr[f + 1]]
         for f in faces]))]
    sign = np.where(grid.neighbors[faces, 0] == c, 1.0, -1.0)[:, None]
    d = np.einsum("fnk,fk->fn", nodes[None, :, :] - geo.face_centroids[faces][:, None, :],
                  geo.face_normals[faces] * sign)
    return max(float(d.max()), 0.0)
