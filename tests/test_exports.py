"""Simulator exports: TOUGH MESH (read back by toughio), PFLOTRAN .uge, MODFLOW 6 DISV (flopy).

Each export is checked against the Grid it came from: counts, volumes, areas, and the
two-point distances measured from the sites, which on a PEBI grid sum to the distance
between the two sites (the faces lie on their bisectors).
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import warnings

import numpy as np
import pytest

import pebigrid
from pebigrid import InvalidGeometryError, InvalidGridError, ReadError
from pebigrid.errors import OptionError
from pebigrid.io import supported_formats
from pebigrid.io import tough as tough_io
from pebigrid.builders.cartesian import cartesian_grid_2d, cartesian_grid_3d

# The TOUGH fields are 10 characters, a blank and 9 for the number: 5 significant digits
# at least (positive numbers from 1e-9 to 1e10), 6 from 0.01 up, 8 from 1 up.
RTOL = 5e-5

UNIT_SQUARE = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]


# --------------------------------------------------------------------------- grids
@pytest.fixture(scope="module")
def fault_grid():
    """Example-1.3-like composite PEBI grid with one fault."""
    return pebigrid.composite_pebi_grid_2d(0.1, (1, 1),
                                           face_constraints=[[[0.2, 0.2], [0.8, 0.7]]])


@pytest.fixture(scope="module")
def random_grid():
    """Clipped PEBI grid of random sites: many cells have 7 to 10 neighbours."""
    rng = np.random.default_rng(3)
    return pebigrid.clipped_pebi_2d(rng.random((300, 2)), UNIT_SQUARE)


def box_3d():
    """3 x 4 x 2 boxes of 10 x 5 x 2 m at map coordinates (z is elevation)."""
    return cartesian_grid_3d((3, 4, 2), (30.0, 20.0, 4.0), (512_000.0, 6_700_000.0, -1500.0))


def interior(g):
    return np.flatnonzero(np.all(g.neighbors >= 0, axis=1))


def site_gap_along_normal(g, faces):
    """(s1 - s0) . n for every face: what the two nodal distances must sum to."""
    s0, s1 = g.sites[g.neighbors[faces, 0]], g.sites[g.neighbors[faces, 1]]
    return np.einsum("ij,ij->i", s1 - s0, g.geometry.face_normals[faces])


def toughio_mesh(path):
    toughio = pytest.importorskip("toughio")
    pytest.importorskip("h5py")
    return toughio.read_input(str(path), file_format="tough")


# --------------------------------------------------------------------------- TOUGH
@pytest.mark.parametrize("which", ["fault_grid", "random_grid"])
def test_tough_mesh_2d_read_by_toughio_matches_the_grid(tmp_path, request, which):
    g = request.getfixturevalue(which)
    path = tmp_path / "MESH"
    pebigrid.write(g, path, thickness=2.5)
    mesh = toughio_mesh(path)
    elements, conns = mesh["elements"], mesh["connections"]
    faces = interior(g)
    assert len(elements) == g.num_cells
    assert len(conns) == faces.size
    names = tough_io.element_names(g.num_cells)
    assert list(elements) == names.tolist()
    cell_of = {n: i for i, n in enumerate(names.tolist())}

    vol = np.array([e["volume"] for e in elements.values()])
    np.testing.assert_allclose(vol, 2.5 * g.geometry.cell_volumes, rtol=RTOL)
    centers = np.array([e["center"] for e in elements.values()])
    np.testing.assert_allclose(centers[:, :2], g.sites, rtol=RTOL, atol=1e-7)
    np.testing.assert_array_equal(centers[:, 2], 0.0)
    assert {e["material"] for e in elements.values()} == {"ROCK1"}

    pairs = np.array([[cell_of[k[:5]], cell_of[k[5:]]] for k in conns])
    np.testing.assert_array_equal(pairs, g.neighbors[faces])
    area = np.array([c["interface_area"] for c in conns.values()])
    np.testing.assert_allclose(area, 2.5 * g.geometry.face_areas[faces], rtol=RTOL)
    dist = np.array([c["nodal_distances"] for c in conns.values()])
    assert np.all(dist > 0)
    gap = site_gap_along_normal(g, faces)
    np.testing.assert_allclose(dist.sum(axis=1), gap, rtol=3 * RTOL)
    # PEBI: every interior face bisects the segment between its two sites
    np.testing.assert_allclose(dist[:, 0], dist[:, 1], rtol=2 * RTOL, atol=1e-9)
    np.testing.assert_allclose(gap, np.linalg.norm(
        g.sites[g.neighbors[faces, 1]] - g.sites[g.neighbors[faces, 0]], axis=1), rtol=1e-9)
    isot = np.array([c["permeability_direction"] for c in conns.values()])
    dominant = np.argmax(np.abs(g.geometry.face_normals[faces]), axis=1) + 1
    np.testing.assert_array_equal(isot, dominant)
    assert set(isot) <= {1, 2}
    beta = [c.get("gravity_cosine_angle", 0.0) for c in conns.values()]
    np.testing.assert_array_equal(beta, 0.0)


def test_tough_mesh_has_cells_with_more_than_six_connections(tmp_path, random_grid):
    path = tmp_path / "grid.mesh"
    pebigrid.write(random_grid, path)
    conns = toughio_mesh(path)["connections"]
    cell_of = {n: i for i, n in enumerate(tough_io.element_names(random_grid.num_cells))}
    per_element = np.bincount([cell_of[n] for k in conns for n in (k[:5], k[5:])],
                              minlength=random_grid.num_cells)
    inner = random_grid.neighbors[interior(random_grid)]
    np.testing.assert_array_equal(per_element, np.bincount(inner.ravel(),
                                                           minlength=random_grid.num_cells))
    assert per_element.max() >= 9
    assert np.sum(per_element > 6) >= 50


def test_tough_mesh_3d_read_by_toughio_matches_the_grid(tmp_path):
    g = box_3d()
    rng = np.random.default_rng(5)
    # sites jittered inside their boxes: distances then differ, their sums must follow
    g = dataclasses.replace(g, sites=g.sites + rng.uniform(-0.3, 0.3, g.sites.shape))
    path = tmp_path / "MESH"
    names = pebigrid.write_tough_mesh(g, path, material=np.where(
        g.geometry.cell_centroids[:, 2] > -1498.0, "CAP", "SAND1"))
    mesh = toughio_mesh(path)
    elements, conns = mesh["elements"], mesh["connections"]
    faces = interior(g)
    assert len(elements) == g.num_cells == 24
    assert len(conns) == faces.size == 2 * 4 * 2 + 3 * 3 * 2 + 3 * 4 * 1
    assert list(elements) == names.tolist()
    np.testing.assert_allclose([e["volume"] for e in elements.values()],
                               g.geometry.cell_volumes, rtol=RTOL)
    np.testing.assert_allclose([e["center"] for e in elements.values()], g.sites,
                               rtol=RTOL)
    materials = [e["material"] for e in elements.values()]
    assert materials == np.where(g.geometry.cell_centroids[:, 2] > -1498.0, "CAP",
                                 "SAND1").tolist()
    normals = g.geometry.face_normals[faces]
    np.testing.assert_allclose([c["interface_area"] for c in conns.values()],
                               g.geometry.face_areas[faces], rtol=RTOL)
    dist = np.array([c["nodal_distances"] for c in conns.values()])
    xf = g.geometry.face_centroids[faces]
    np.testing.assert_allclose(
        dist[:, 0], np.einsum("ij,ij->i", xf - g.sites[g.neighbors[faces, 0]], normals),
        rtol=RTOL)
    np.testing.assert_allclose(dist.sum(axis=1), site_gap_along_normal(g, faces),
                               rtol=3 * RTOL)
    isot = np.array([c["permeability_direction"] for c in conns.values()])
    np.testing.assert_array_equal(isot, np.argmax(np.abs(normals), axis=1) + 1)
    assert set(isot) == {1, 2, 3}
    # z is elevation: an upward normal (second element above the first) gives BETAX = -1
    beta = np.array([c.get("gravity_cosine_angle", 0.0) for c in conns.values()])
    np.testing.assert_allclose(beta, -normals[:, 2], atol=0)
    assert np.sum(beta == -1.0) == 12


def test_tough_mesh_round_trip_with_our_reader(tmp_path, fault_grid):
    g = fault_grid
    path = tmp_path / "MESH"
    names = pebigrid.write_tough_mesh(g, path, thickness=3.0, gravity=(0.0, -1.0))
    mesh = pebigrid.read_tough_mesh(path)
    faces = interior(g)
    np.testing.assert_array_equal(mesh["names"], names)
    np.testing.assert_array_equal(mesh["cells"], g.neighbors[faces])
    np.testing.assert_allclose(mesh["volumes"], 3.0 * g.geometry.cell_volumes, rtol=RTOL)
    np.testing.assert_allclose(mesh["areas"], 3.0 * g.geometry.face_areas[faces], rtol=RTOL)
    np.testing.assert_allclose(mesh["distances"].sum(axis=1), site_gap_along_normal(g, faces),
                               rtol=3 * RTOL)
    # a vertical x-y section: BETAX = n . (0, -1)
    np.testing.assert_allclose(mesh["gravity_cosines"],
                               -g.geometry.face_normals[faces, 1], rtol=0, atol=5e-7)
    assert mesh["materials"].tolist() == ["ROCK1"] * g.num_cells


@pytest.mark.slow
def test_tough_names_unique_on_a_large_grid(tmp_path):
    g = cartesian_grid_2d((400, 260), (400.0, 260.0))  # 104,000 cells
    path = tmp_path / "MESH"
    names = pebigrid.write_tough_mesh(g, path)
    mesh = pebigrid.read_tough_mesh(path)
    assert mesh["names"].size == g.num_cells > 10**5
    assert np.unique(mesh["names"]).size == g.num_cells
    assert all(len(n) == 5 for n in (names[0], names[-1]))
    np.testing.assert_array_equal(mesh["cells"], g.neighbors[interior(g)])
    np.testing.assert_allclose(mesh["distances"], 0.5, rtol=1e-12)


def test_tough_name_scheme_covers_over_three_million_cells():
    n = tough_io.max_elements(5)
    assert n == 26 * 36 * 36 * 100 > 3 * 10**6
    names = tough_io.element_names(n)
    assert names.dtype == np.dtype("<U5")
    assert bool(np.all(names[1:] > names[:-1]))  # strictly increasing, hence unique
    assert names[0] == "A0000" and names[-1] == "ZZZ99"
    allowed = set("0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZ")
    sample = names[:: 9973]
    assert all(set(s) <= allowed and s[0].isalpha() and s[3:].isdigit() for s in sample)
    with pytest.raises(InvalidGeometryError, match="larger name_length"):
        tough_io.element_names(n + 1)


def test_tough_longer_names_read_by_toughio(tmp_path, monkeypatch, fault_grid):
    path = tmp_path / "MESH"
    names = pebigrid.write_tough_mesh(fault_grid, path, name_length=7)
    assert names[0] == "A000000" and len(names[-1]) == 7
    mesh = toughio_mesh(path)
    assert list(mesh["elements"]) == names.tolist()
    assert len(mesh["connections"]) == interior(fault_grid).size
    ours = pebigrid.read_tough_mesh(path)
    np.testing.assert_array_equal(ours["cells"], fault_grid.neighbors[interior(fault_grid)])
    # too many cells for 5 characters: a longer length is chosen, with a warning
    monkeypatch.setattr(tough_io, "max_elements", lambda name_length=5: 10 ** (name_length - 3))
    with pytest.warns(UserWarning, match=r"MOP2\(2\) = 6"):
        names = pebigrid.write_tough_mesh(fault_grid, path)
    assert len(names[0]) == 6
    assert list(toughio_mesh(path)["elements"]) == names.tolist()


def test_tough_number_fields_are_ten_characters_and_precise():
    rng = np.random.default_rng(0)
    x = rng.uniform(1, 10, 4000) * 10.0 ** rng.integers(-12, 12, 4000)
    x *= rng.choice([-1, 1], x.size)
    x = np.concatenate([x, [0.0, 9.99999999, -9.9999999e-5, 99999999.99, 0.1, 1e-300]])
    fields = tough_io.format_fields(x)
    assert all(len(s) == 10 and s[0] == " " for s in fields)
    assert all("." in s for s in fields)  # Fortran reads "123" in an E10.4 field as 0.0123
    assert tough_io.format_fields([12345678.4, 6_700_000.25]) == [" 12345678.", " 6700000.2"]
    back = np.array([float(s) for s in fields])
    rel = np.abs(back - x) / np.maximum(np.abs(x), 1e-300)
    assert rel.max() < 5e-3  # worst: 3 digits in "-1.23e-12"
    normal = (np.abs(x) >= 1e-9) & (np.abs(x) < 1e10)
    assert rel[normal].max() < 5e-4  # at least 4 digits: "-1.235e-5"
    assert rel[normal & (x > 0)].max() < 5e-5  # 5 digits: "1.2346e-5", "0.0012346"
    mid = (np.abs(x) >= 1e-2) & (np.abs(x) < 1e8)
    assert rel[mid].max() < 5e-5  # 5 digits: "-0.012346"
    assert rel[mid & (x > 0)].max() < 5.01e-6  # 6 digits: "0.0123457"


def test_read_of_a_mesh_file_says_it_holds_no_grid(tmp_path, fault_grid):
    for name in ("MESH", "mesh", "grid.MESH"):
        path = tmp_path / name
        pebigrid.write(fault_grid, path)
        with pytest.raises(ReadError, match="read_tough_mesh"):
            pebigrid.read(path)
    assert {"MESH", ".mesh", ".uge", ".disv"} <= set(supported_formats())


def test_tough_bad_input(tmp_path, fault_grid):
    path = tmp_path / "MESH"
    no_sites = dataclasses.replace(fault_grid, sites=None)
    with pytest.raises(InvalidGridError, match="centers='centroids'"):
        pebigrid.write(no_sites, path)
    pebigrid.write(no_sites, path, centers="centroids")  # measured from the centroids
    assert pebigrid.read_tough_mesh(path)["names"].size == fault_grid.num_cells
    with pytest.raises(InvalidGridError, match="lies on or beyond its face"):
        pebigrid.write(dataclasses.replace(fault_grid, sites=fault_grid.sites[::-1]), path)
    for thickness in (0.0, -1.0, np.nan, [1.0, 2.0], "1"):
        with pytest.raises(OptionError, match="thickness"):
            pebigrid.write(fault_grid, path, thickness=thickness)
    with pytest.raises(OptionError, match="2D grids only"):
        pebigrid.write(box_3d(), path, thickness=2.0)
    with pytest.raises(InvalidGeometryError, match="1 to 5 printable"):
        pebigrid.write(fault_grid, path, material="SANDSTONE")
    with pytest.raises(OptionError, match="one per cell"):
        pebigrid.write(fault_grid, path, material=["ROCK1", "ROCK2"])
    with pytest.raises(OptionError, match="gravity"):
        pebigrid.write(fault_grid, path, gravity=(0.0, 0.0, -1.0))
    with pytest.raises(OptionError, match="name_length"):
        pebigrid.write(fault_grid, path, name_length=4)
    with pytest.raises(TypeError, match="takes no option 'thickness'"):
        pebigrid.write(fault_grid, tmp_path / "grid.npz", thickness=1.0)
    for error in (InvalidGeometryError, InvalidGridError):
        assert issubclass(error, ValueError)


def test_tough_reader_errors(tmp_path):
    path = tmp_path / "MESH"
    path.write_text("ROCKS\n\n")
    with pytest.raises(ReadError, match="no ELEME block"):
        pebigrid.read_tough_mesh(path)
    path.write_text("ELEME\nA0000          ROCK1 1.0\nA0001          ROCK1 x.y\n\n")
    with pytest.raises(ReadError, match="line 3: the volume"):
        pebigrid.read_tough_mesh(path)
    path.write_text("ELEME\nA0000          ROCK1 1.0\n\nCONNE\nA0000B0000                   1"
                    " 0.5 0.5 1.0\n")
    with pytest.raises(ReadError, match="unknown element 'B0000'"):
        pebigrid.read_tough_mesh(path)
    path.write_text("ELEME\nA0000          ROCK1 1.0\nA0000          ROCK1 1.0\n\n")
    with pytest.raises(ReadError, match="two elements are named 'A0000'"):
        pebigrid.read_tough_mesh(path)
    # Fortran reals without the E, and D exponents, read as TOUGH reads them
    path.write_text("ELEME\nA0000          ROCK1  1.5-3\nA0001          ROCK1  2.0D2\n\n")
    np.testing.assert_allclose(pebigrid.read_tough_mesh(path)["volumes"], [1.5e-3, 200.0])


# --------------------------------------------------------------------------- PFLOTRAN
@pytest.mark.parametrize("dim", [2, 3])
def test_pflotran_uge_round_trip(tmp_path, fault_grid, dim):
    g = fault_grid if dim == 2 else box_3d()
    path = tmp_path / "grid.uge"
    pebigrid.write(g, path, **({"thickness": 4.0} if dim == 2 else {}))
    uge = pebigrid.read_pflotran_uge(path)
    h = 4.0 if dim == 2 else 1.0
    faces = interior(g)
    np.testing.assert_array_equal(uge["ids"], np.arange(1, g.num_cells + 1))
    np.testing.assert_array_equal(uge["centers"][:, :dim], g.sites)  # exact: repr floats
    np.testing.assert_array_equal(uge["volumes"], g.geometry.cell_volumes * h)
    np.testing.assert_array_equal(uge["cells"], g.neighbors[faces])
    np.testing.assert_array_equal(uge["face_centers"][:, :dim],
                                  g.geometry.face_centroids[faces])
    np.testing.assert_array_equal(uge["areas"], g.geometry.face_areas[faces] * h)
    if dim == 2:
        np.testing.assert_array_equal(uge["centers"][:, 2], 0.0)
    text = path.read_text().splitlines()
    assert text[0] == f"CELLS {g.num_cells}"
    assert text[g.num_cells + 1] == f"CONNECTIONS {faces.size}"
    assert len(text) == g.num_cells + faces.size + 2
    # PEBI: the face point projects half way between the two sites (upwind fraction 1/2)
    if dim == 2:
        s0, s1 = g.sites[uge["cells"][:, 0]], g.sites[uge["cells"][:, 1]]
        t = np.einsum("ij,ij->i", uge["face_centers"][:, :2] - s0, s1 - s0) \
            / np.einsum("ij,ij->i", s1 - s0, s1 - s0)
        np.testing.assert_allclose(t, 0.5, atol=1e-9)
    with pytest.raises(ReadError, match="read_pflotran_uge"):
        pebigrid.read(path)


def test_pflotran_reader_errors(tmp_path):
    path = tmp_path / "grid.uge"
    path.write_text("CELLS 2\n1 0 0 0 1\n2 1 0 0 1\nCONNECTIONS 2\n1 2 0.5 0 0 1\n")
    with pytest.raises(ReadError, match="announces 2 connections"):
        pebigrid.read_pflotran_uge(path)
    path.write_text("CELLS 2\n1 0 0 0 1\n2 1 0 0 1\nCONNECTIONS 1\n1 3 0.5 0 0 1\n")
    with pytest.raises(ReadError, match="unknown cell id 3"):
        pebigrid.read_pflotran_uge(path)
    path.write_text("CELLS 2\n1 0 0 0 1\n2 1 0 0\nCONNECTIONS 0\n")
    with pytest.raises(ReadError, match="line 3: a CELLS line must hold 5 numbers"):
        pebigrid.read_pflotran_uge(path)
    path.write_text("ELEMENTS 2\n")
    with pytest.raises(ReadError, match="expected 'CELLS <count>'"):
        pebigrid.read_pflotran_uge(path)


# --------------------------------------------------------------------------- MODFLOW
def load_modflow(workspace, name):
    flopy = pytest.importorskip("flopy")
    sim = flopy.mf6.MFSimulation.load(sim_ws=str(workspace), verbosity_level=0)
    return sim.get_model(name)


def signed_areas(verts, iverts):
    out = []
    for ring in iverts:
        x, y = verts[np.asarray(ring)].T
        out.append(0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    return np.array(out)


def test_modflow_disv_loads_back_with_flopy(tmp_path, fault_grid):
    pytest.importorskip("flopy")
    g = fault_grid
    top = 10.0 + g.sites[:, 0]  # one value per cell
    sim = pebigrid.write_modflow_disv(g, tmp_path / "ws", top=top, botm=[5.0, 0.0],
                                      name="pebi")
    assert sim.get_model("pebi") is not None
    model = load_modflow(tmp_path / "ws", "pebi")
    mg = model.modelgrid
    assert (mg.ncpl, mg.nvert, mg.nlay) == (g.num_cells, g.num_nodes, 2)
    assert mg.nnodes == 2 * g.num_cells
    np.testing.assert_allclose(mg.area, g.geometry.cell_volumes, rtol=1e-12)
    verts = np.array(mg.verts)
    np.testing.assert_allclose(verts, g.nodes, rtol=0, atol=1e-15)
    np.testing.assert_allclose(mg.xcellcenters, g.sites[:, 0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(mg.ycellcenters, g.sites[:, 1], rtol=0, atol=1e-15)
    # MODFLOW 6 wants the vertices of each cell clockwise
    areas = signed_areas(verts, mg.iverts)
    assert np.all(areas < 0)
    np.testing.assert_allclose(-areas, g.geometry.cell_volumes, rtol=1e-12)
    assert [len(r) for r in mg.iverts] == g.cell_faces.counts.tolist()
    np.testing.assert_allclose(mg.top, top, rtol=1e-15)
    np.testing.assert_array_equal(mg.botm, np.repeat([[5.0], [0.0]], g.num_cells, axis=1))
    assert {"DISV", "IC", "NPF"} <= set(model.get_package_list())


def test_modflow_map_coordinates_read_back_exactly(tmp_path):
    pytest.importorskip("flopy")
    g = cartesian_grid_2d((3, 2), (30.0, 20.0), (512_345.678, 6_789_012.345))
    rng = np.random.default_rng(0)
    g = dataclasses.replace(g, nodes=g.nodes + rng.uniform(-0.2, 0.2, g.nodes.shape),
                            sites=g.sites + rng.uniform(-0.1, 0.1, g.sites.shape))
    pebigrid.write_modflow_disv(g, tmp_path, top=0.0, botm=[-1.0, -2.0, -4.0], name="m")
    mg = load_modflow(tmp_path, "m").modelgrid
    np.testing.assert_array_equal(np.array(mg.verts), g.nodes)
    np.testing.assert_array_equal(mg.xcellcenters, g.sites[:, 0])
    np.testing.assert_array_equal(mg.ycellcenters, g.sites[:, 1])
    assert mg.nlay == 3


def test_modflow_through_write_and_bad_input(tmp_path, random_grid):
    pytest.importorskip("flopy")
    pebigrid.write(random_grid, tmp_path / "flow.disv")  # one layer, 0 to -1 m
    for name in ("mfsim.nam", "flow.nam", "flow.disv", "flow.ic", "flow.npf"):
        assert (tmp_path / name).is_file(), name
    mg = load_modflow(tmp_path, "flow").modelgrid
    assert (mg.ncpl, mg.nlay) == (random_grid.num_cells, 1)
    assert np.all(signed_areas(np.array(mg.verts), mg.iverts) < 0)
    # read back: the same cells, areas and neighbour pairs, a valid PEBI grid
    H = pebigrid.read(tmp_path / "flow.disv")
    assert H.num_cells == random_grid.num_cells and H.info["botm"].shape == (1, H.num_cells)
    np.testing.assert_allclose(H.geometry.cell_volumes, random_grid.geometry.cell_volumes)
    np.testing.assert_allclose(H.sites, random_grid.sites, rtol=0, atol=1e-15)

    def pairs(G):
        return np.unique(np.sort(G.neighbors, axis=1), axis=0)

    np.testing.assert_array_equal(pairs(H), pairs(random_grid))
    from pebigrid.testing import assert_valid_grid
    assert_valid_grid(H)
    (tmp_path / "lone").mkdir()
    (tmp_path / "lone" / "nothing.disv").write_text("not a simulation")
    with pytest.raises(ReadError, match="DISV"):
        pebigrid.read(tmp_path / "lone" / "nothing.disv")
    ws = tmp_path / "bad"
    with pytest.raises(InvalidGridError, match="2D grid"):
        pebigrid.write_modflow_disv(box_3d(), ws, top=0.0, botm=-1.0)
    with pytest.raises(InvalidGeometryError, match="decrease downwards"):
        pebigrid.write_modflow_disv(random_grid, ws, top=0.0, botm=[-1.0, -1.0])
    with pytest.raises(OptionError, match="one per cell"):
        pebigrid.write_modflow_disv(random_grid, ws, top=[0.0, 1.0], botm=-1.0)
    with pytest.raises(InvalidGridError, match="centers='centroids'"):
        pebigrid.write_modflow_disv(dataclasses.replace(random_grid, sites=None), ws,
                                    top=0.0, botm=-1.0)


# --------------------------------------------------------------------------- import cost
def test_exporters_import_no_simulator_package():
    probe = ("import sys, json\nimport pebigrid\n"
             "import pebigrid.io.tough, pebigrid.io.pflotran, pebigrid.io.modflow\n"
             "pebigrid.write_tough_mesh, pebigrid.write_modflow_disv\n"
             "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules} & "
             "{'toughio', 'flopy', 'h5py', 'pandas', 'meshio'})))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         timeout=120, check=True).stdout
    assert json.loads(out.strip().splitlines()[-1]) == []


def test_no_warning_for_ordinary_grids(tmp_path, fault_grid):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pebigrid.write(fault_grid, tmp_path / "MESH")
        pebigrid.write(fault_grid, tmp_path / "grid.uge")


def test_tough_gravity_of_a_layered_grid_points_down_in_depth(tmp_path):
    # z is depth in layered grids (as MRST): with no gravity given, as the CLI writes
    # them, a connection from a shallower to a deeper element has BETAX = +1 (the first
    # element lies above the second)
    from pebigrid.testing import example_grid_2d

    L = pebigrid.make_layered_grid(example_grid_2d(2, 2), [1.0, 2.0, 3.0])
    assert L.info["vertical"] == "depth"
    pebigrid.write(L, tmp_path / "MESH")
    mesh = pebigrid.read_tough_mesh(tmp_path / "MESH")
    z = L.sites[:, 2]
    a, b = mesh["cells"][:, 0], mesh["cells"][:, 1]
    vertical = np.abs(mesh["gravity_cosines"]) > 0.5
    assert vertical.sum() == 2 * 4
    assert np.all(z[b[vertical]] > z[a[vertical]])             # second element deeper
    np.testing.assert_allclose(mesh["gravity_cosines"][vertical], 1.0)
    # still true after folding and erosion (the grid keeps saying its z is depth)
    H = pebigrid.shift_depth(L, lambda x, y: 0.1 * x)
    E, _ = pebigrid.remove_cells(H, np.arange(H.num_cells) == 0)
    assert E.info["vertical"] == "depth"
