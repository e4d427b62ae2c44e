"""Grids into notebooks, meshio and pyvista, and back (issue 16)."""

from __future__ import annotations

import numpy as np
import pytest

import pebigrid
from pebigrid.testing import assert_valid_grid

meshio = pytest.importorskip("meshio")


@pytest.fixture(scope="module")
def grid_2d():
    return pebigrid.pebi_grid_2d(0.1, (1, 1), face_constraints=[[[0.1, 0.2], [0.9, 0.7]]],
                                 cell_constraints=[[0.5, 0.9]])


@pytest.fixture(scope="module")
def grid_3d():
    well = [[0.1, 0.45, 0.55], [0.9, 0.45, 0.55]]
    fault = [[0.5, -1, -1], [0.5, 2, -1], [0.5, 2, 2], [0.5, -1, 2]]
    return pebigrid.composite_pebi_grid_3d(0.25, (1, 1, 1), face_constraints=[fault],
                                           cell_constraints=[well])


def test_meshio_round_trip_2d(grid_2d, tmp_path):
    mesh = pebigrid.to_meshio(grid_2d)
    order = np.concatenate(mesh.cell_data["pebigrid_cell"])
    assert np.array_equal(np.sort(order), np.arange(grid_2d.num_cells))
    vol = np.concatenate(mesh.cell_data["cell_volumes"])
    np.testing.assert_array_equal(vol, grid_2d.geometry.cell_volumes[order])
    back = pebigrid.from_meshio(mesh)
    assert_valid_grid(back, domain_measure=1.0, pebi=False)
    # the same cells (in block order), the same faces
    np.testing.assert_allclose(back.geometry.cell_volumes, vol, rtol=1e-12)
    assert back.num_faces == grid_2d.num_faces and back.num_nodes == grid_2d.num_nodes
    # meshio writes it, and reads it back, in a format of its own
    meshio.write(tmp_path / "g.vtk", mesh)
    again = pebigrid.from_meshio(meshio.read(tmp_path / "g.vtk"))
    np.testing.assert_allclose(again.geometry.cell_volumes, vol, rtol=1e-12)


def test_meshio_polyhedra_3d(grid_3d, tmp_path):
    mesh = pebigrid.to_meshio(grid_3d)
    assert all(b.type.startswith("polyhedron") for b in mesh.cells)
    order = np.concatenate(mesh.cell_data["pebigrid_cell"])
    assert np.array_equal(np.sort(order), np.arange(grid_3d.num_cells))
    meshio.write(tmp_path / "g.vtu", mesh)  # meshio's own VTU writer takes it
    vtk = pytest.importorskip("vtk")
    reader = vtk.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(tmp_path / "g.vtu"))
    reader.Update()
    ug = reader.GetOutput()
    assert ug.GetNumberOfCells() == grid_3d.num_cells
    # VTK's own volume of each polyhedron (divergence theorem) is ours
    vols = np.array([ug.GetCell(i).ComputeVolume() for i in range(ug.GetNumberOfCells())])
    np.testing.assert_allclose(vols, grid_3d.geometry.cell_volumes[order], rtol=1e-9)


def test_from_meshio_refuses_what_is_not_a_2d_mesh():
    line = meshio.Mesh(np.zeros((2, 3)), [("line", np.array([[0, 1]]))])
    with pytest.raises(pebigrid.ReadError, match="triangles, quads and polygons"):
        pebigrid.from_meshio(line)
    fan = meshio.Mesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0.]]),
                      [("triangle", np.array([[0, 1, 2], [0, 2, 3], [0, 1, 4], [0, 1, 2]]))])
    with pytest.raises(pebigrid.ReadError, match="more than two cells"):
        pebigrid.from_meshio(fan)


def test_notebook_view_and_plot(grid_2d, grid_3d):
    pytest.importorskip("matplotlib")
    html = grid_2d._repr_html_()
    assert f"<td style='text-align:left'>{grid_2d.num_cells:,}</td>" in html
    assert "data:image/png;base64," in html and "(1 faults)" in html
    assert "<img" not in grid_3d._repr_html_()  # 3D: the table only
    ax = grid_2d.plot()
    assert ax.figure is not None
    ax3 = grid_3d.plot()
    assert ax3.name == "3d"


def test_to_pyvista_is_what_vtk_reads(grid_3d):
    pytest.importorskip("pyvista")
    pv_grid = pebigrid.to_pyvista(grid_3d)
    assert pv_grid.n_cells == grid_3d.num_cells
    np.testing.assert_allclose(pv_grid.cell_data["cell_volumes"],
                               grid_3d.geometry.cell_volumes)
