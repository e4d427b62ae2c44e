"""Every export of every builder's output, read back by its real reader, with its wells and
boundaries: scipy's loadmat (MRST's .mat), flopy (MODFLOW 6 DISV / DISU), toughio (TOUGH
MESH and GENER), our PFLOTRAN reader, VTK (.vtu, 2D polygons; 3D polyhedra are in
tests/test_vtk_readers.py).  Volumes agree to 1e-9 relative in every format but TOUGH's,
whose 10-character fields hold 7 significant digits (benchmarks/bench_exports.py compares
toughio's own writer, which keeps fewer).
"""

from __future__ import annotations

import functools
import warnings

import numpy as np
import pytest

import pebigrid

MAP = np.array([4.5e5, 6.2e6])


def _quiet(fn, *a, **k):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*a, **k)


@functools.lru_cache(maxsize=None)
def _grid(name):
    if name == "pebi_2d":
        return _quiet(pebigrid.pebi_grid_2d, 60.0, (1000.0, 1000.0), origin=tuple(MAP),
                      face_constraints=[[MAP + [200, 100], MAP + [300, 900]]],
                      cell_constraints=[[MAP + [600, 500]], [MAP + [100, 800]]])
    if name == "layered":
        return pebigrid.make_layered_grid(_grid("pebi_2d"), [10.0, 20.0, 5.0],
                                          z_top=1000.0)
    if name == "clipped_3d":
        rng = np.random.default_rng(5)
        box = [[x, y, z] for x in (0, 800) for y in (0, 600) for z in (-1200, -1000)]
        return pebigrid.clipped_pebi_3d(rng.random((400, 3)) * [800, 600, 200]
                                        + [0, 0, -1200], box)
    if name == "composite_3d":
        fault = np.array([[0.5, 0.0, 0.0], [0.6, 1.0, 0.0], [0.6, 1.0, 1.0], [0.5, 0.0, 1.0]])
        well = np.array([[0.2, 0.3, 0.15], [0.25, 0.5, 0.5], [0.3, 0.7, 0.85]])
        return _quiet(pebigrid.composite_pebi_grid_3d, 125.0, (1000, 1000, 1000),
                      face_constraints=[fault * 1000], cell_constraints=[well * 1000])
    if name == "hierarchy":
        surf = [pebigrid.elliptic_surface_3d([300, 300, 300], 150, 150, 0, 0, np.pi / 2),
                [[200, 200, 330], [500, 200, 330], [500, 400, 330], [200, 400, 330]]]
        ds = 60.0
        inter = pebigrid.surface_intersections_3d(surf)
        g1 = pebigrid.line_grid_3d(inter, ds)
        g2 = pebigrid.surface_grid_3d(surf, g1, inter, ds, ds / 4)
        return _quiet(pebigrid.volume_grid_3d, [600, 600, 600], surf, g2, ds, ds / 8)
    raise KeyError(name)


NAMES = ["pebi_2d", "layered", "clipped_3d", "composite_3d", "hierarchy"]


def _wells(grid):
    return pebigrid.well_completions(grid, radius=0.05) if grid.info.get("well_paths") \
        else []


@pytest.mark.parametrize("name", NAMES)
def test_mat_file(name, tmp_path):
    from scipy.io import loadmat

    grid = _grid(name)
    ws = _wells(grid)
    pebigrid.write(grid, tmp_path / "g.mat", wells=ws or None, permeability=1e-13,
                   bc={0: 1e7})
    m = loadmat(tmp_path / "g.mat")
    G = m["G"][0, 0]
    vol = G["cells"][0, 0]["volumes"].ravel()
    ours = grid.geometry.cell_volumes
    assert np.all(np.abs(vol - ours) <= 1e-9 * ours)
    b = pebigrid.connections(grid).boundary
    assert m["bc"][0, 0]["face"].size == int((b.segment == 0).sum()) > 0
    assert (m["W"].size if "W" in m else 0) == len(ws)
    back = pebigrid.read(tmp_path / "g.mat")
    assert np.array_equal(back.nodes, grid.nodes)


@pytest.mark.parametrize("name", NAMES)
def test_pflotran_files(name, tmp_path):
    from pebigrid.io.pflotran import read_pflotran_region, read_pflotran_uge

    grid = _grid(name)
    ws = _wells(grid)
    files = pebigrid.write_pflotran_uge(grid, tmp_path / "g.uge", boundaries={"b": True},
                                        wells=ws or None)
    uge = read_pflotran_uge(tmp_path / "g.uge")
    vol = grid.geometry.cell_volumes   # 2D: a slab 1 m thick
    assert np.all(np.abs(uge["volumes"] - vol) <= 1e-12 * vol)
    conn = pebigrid.connections(grid)
    assert np.all(np.abs(uge["areas"] - conn.areas) <= 1e-12 * conn.areas)
    assert read_pflotran_region(files["b"])["cells"].size == conn.boundary.faces.size
    assert len(files) == 1 + len(ws)


@pytest.mark.parametrize("name", NAMES)
def test_tough_files(name, tmp_path):
    toughio = pytest.importorskip("toughio")
    grid = _grid(name)
    ws = _wells(grid)
    names = pebigrid.write_tough_mesh(grid, tmp_path / "MESH", boundary=True)
    mesh = toughio.read_input(str(tmp_path / "MESH"), file_format="tough")
    nb = pebigrid.connections(grid).boundary.faces.size
    assert len(mesh["elements"]) == grid.num_cells + nb
    vol = np.array([mesh["elements"][str(n)]["volume"] for n in names[:grid.num_cells]])
    ours = grid.geometry.cell_volumes
    assert np.all(np.abs(vol - ours) <= 6e-8 * ours)   # 10-character fields
    if ws:
        pebigrid.write_tough_gener(tmp_path / "GENER", ws, names, rate=1.0)
        gens = toughio.read_input(str(tmp_path / "GENER"), file_format="tough")
        assert len(gens["generators"]) == sum(w.cells.size for w in ws)


@pytest.mark.parametrize("name", NAMES)
def test_modflow_files(name, tmp_path):
    flopy = pytest.importorskip("flopy")
    grid = _grid(name)
    ws = _wells(grid)
    rates = -10.0 if ws else None
    if grid.dim == 2:
        pebigrid.write_modflow_disv(grid, tmp_path, name="m", top=0.0, botm=[-10.0],
                                    ghb={0: 1.0}, wells=ws or None, well_rates=rates)
        gwf = flopy.mf6.MFSimulation.load(sim_ws=str(tmp_path),
                                          verbosity_level=0).get_model()
        assert gwf.modelgrid.ncpl == grid.num_cells
    else:
        pebigrid.write_modflow_disu(grid, tmp_path, name="m", ghb={0: 1.0},
                                    wells=ws or None, well_rates=rates)
        gwf = flopy.mf6.MFSimulation.load(sim_ws=str(tmp_path),
                                          verbosity_level=0).get_model()
        dis = gwf.disu
        vol = np.asarray(dis.area.array) * (np.asarray(dis.top.array) -
                                            np.asarray(dis.bot.array))
        ours = grid.geometry.cell_volumes
        assert np.all(np.abs(vol - ours) <= 1e-9 * ours)
    assert len(gwf.get_package("ghb").stress_period_data.get_data(0)) > 0
    if ws:
        wel = gwf.get_package("wel").stress_period_data.get_data(0)
        assert wel["q"].sum() == pytest.approx(-10.0 * len(ws))


def test_vtu_of_a_2d_grid_in_vtk(tmp_path):
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    grid = _grid("pebi_2d")
    pebigrid.write(grid, tmp_path / "g.vtu")
    reader = vtk.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(tmp_path / "g.vtu"))
    reader.Update()
    size = vtk.vtkCellSizeFilter()
    size.SetInputData(reader.GetOutput())
    size.Update()
    area = vtk_to_numpy(size.GetOutput().GetCellData().GetArray("Area"))
    ours = grid.geometry.cell_volumes
    # VTK triangulates each polygon from map coordinates (6e6 m): eps (|x| / h)^2
    assert np.all(np.abs(area - ours) <= ours * (1e-9 + 1e-14 * (6.2e6 / 20.0) ** 2))
