"""make_layered_grid: prisms over an areal grid, labels carried through."""

from __future__ import annotations

import functools
import warnings

import numpy as np
import pytest

import pebigrid
from pebigrid.grid.layered import make_layered_grid
from pebigrid.testing import assert_valid_grid

FAULTS = [[[0.2, 0.2], [0.8, 0.7]], [[0.1, 0.8], [0.6, 0.4]]]
WELLS = [[[0.3, 0.5], [0.5, 0.55]]]


@functools.cache
def areal(shift=0.0, scale=1.0):
    """The areal grid, in map coordinates ``x -> scale * x + shift`` if asked."""
    def m(p):
        return scale * np.asarray(p, float) + shift

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        bd = m([[0, 0], [1, 0], [1, 1], [0, 1]])
        # (max_iter=0: the plain quadtree background, no centroidal steps, whose
        # round-off would make map and unit coordinates differ by a site or two; the
        # extrusion is what is tested here)
        return pebigrid.composite_pebi_grid_2d(
            0.1 * scale, boundary=bd, face_constraints=[m(f) for f in FAULTS],
            cell_constraints=[m(w) for w in WELLS], max_iter=0)


def test_equal_layers_are_a_pebi_grid():
    g2 = areal()
    G = make_layered_grid(g2, 0.05, num_layers=4, z_top=1000.0)
    assert G.dim == 3 and G.num_cells == 4 * g2.num_cells
    assert_valid_grid(G, domain_measure=0.2)          # closure, volumes, PEBI, TPFA
    assert np.allclose(G.nodes[:, 2].min(), 1000.0) and np.allclose(G.nodes[:, 2].max(), 1000.2)


def test_unequal_layers_are_orthogonal_and_tpfa_exact():
    G = make_layered_grid(areal(), [0.02, 0.1, 0.05])
    assert_valid_grid(G, domain_measure=0.17, pebi=False)
    q = pebigrid.quality(G)
    assert q.max_orthogonality_angle < 1e-9
    assert q.tpfa_site_error < 1e-12


def test_labels_are_carried():
    g2 = areal()
    nl = 3
    G = make_layered_grid(g2, [0.1, 0.2, 0.3])
    nc, nf = g2.num_cells, g2.num_faces
    # cells: layer-major, constraint labels and sites above the 2D ones
    assert np.array_equal(G.cell_layer, np.repeat(np.arange(nl), nc))
    assert np.array_equal(G.info["cell_2d"], np.tile(np.arange(nc), nl))
    assert np.array_equal(G.cell_constraint, np.tile(g2.cell_constraint, nl))
    assert np.allclose(G.sites[:, :2], np.tile(g2.sites, (nl, 1)))
    assert np.allclose(G.sites[:nc, 2], 0.05) and np.allclose(G.sites[-nc:, 2], 0.45)
    # vertical faces above every fault face carry its label; horizontal faces none
    vert = G.info["face_interface"] < 0
    assert vert.sum() == nl * nf
    for c in range(len(FAULTS)):
        assert (G.face_constraint == c).sum() == nl * (g2.face_constraint == c).sum()
        assert np.all(vert[G.face_constraint == c])
    # fault faces are vertical (normal z = 0) and lie above the 2D fault faces
    n = G.geometry.face_normals
    assert np.allclose(n[G.face_constraint >= 0, 2], 0.0)
    # boundary: sides keep the 2D segment, top and bottom get the next two numbers
    ns = G.info["num_side_segments"]
    assert ns == 4
    top = G.info["face_interface"] == 0
    bottom = G.info["face_interface"] == nl
    assert np.all(G.boundary_segment[top] == ns) and np.all(G.boundary_segment[bottom] == ns + 1)
    assert np.array_equal(G.boundary_segment[:nf], g2.boundary_segment)
    inner = ~vert & ~top & ~bottom
    assert np.all(G.boundary_segment[inner] == -1)
    assert np.all((G.neighbors[inner] >= 0).all(axis=1))
    # horizontal normals point down, from the cell above to the cell below
    assert np.allclose(n[~vert], [0.0, 0.0, 1.0])
    above, below = G.neighbors[inner].T
    assert np.all(G.cell_layer[below] == G.cell_layer[above] + 1)


def test_map_coordinates_same_topology():
    a = make_layered_grid(areal(), [0.1, 0.2])
    b = make_layered_grid(areal(5e5, 1e3), [100.0, 200.0], z_top=2000.0)
    # (the areal builder may number faces differently at map offsets: compare the sets)
    def pairs(G):
        p = np.sort(G.neighbors, axis=1)
        return p[np.lexsort(p.T[::-1])]

    assert a.num_cells == b.num_cells and a.num_faces == b.num_faces
    assert np.array_equal(pairs(a), pairs(b))
    assert np.allclose(np.sort(b.geometry.cell_volumes), 1e9 * np.sort(a.geometry.cell_volumes),
                       rtol=1e-8)
    assert_valid_grid(b, domain_measure=3e8, pebi=False)


def test_files(tmp_path):
    G = make_layered_grid(areal(), [0.1, 0.2])
    for name in ("g.vtu", "g.npz", "g.mat"):
        pebigrid.write(G, tmp_path / name)
    H = pebigrid.read(tmp_path / "g.vtu")
    assert H.num_cells == G.num_cells and np.array_equal(H.neighbors, G.neighbors)
    assert np.array_equal(pebigrid.read(tmp_path / "g.npz").cell_layer, G.cell_layer)
    pebigrid.write(G, tmp_path / "MESH")
    assert (tmp_path / "MESH").stat().st_size > 0


@pytest.mark.parametrize("thickness, kw, match", [
    (0.0, {}, "positive"), ([0.1, -1.0], {}, "positive"), ([np.nan], {}, "positive"),
    ([], {}, "positive"), (0.1, {"num_layers": 0}, "num_layers"),
    ([0.1, 0.2], {"num_layers": 3}, "num_layers"), (0.1, {"z_top": np.inf}, "z_top")])
def test_bad_input(thickness, kw, match):
    with pytest.raises(pebigrid.OptionError, match=match):
        make_layered_grid(areal(), thickness, **kw)


def test_needs_a_2d_grid():
    G = make_layered_grid(areal(), 0.1)
    with pytest.raises(pebigrid.InvalidGridError, match="2D"):
        make_layered_grid(G, 0.1)


def test_areal_grid_and_surfaces_of_a_folded_layered_grid(tmp_path):
    from pebigrid.grid.layered import areal_grid, layer_surfaces

    g2 = areal()
    G = make_layered_grid(g2, [0.1, 0.2, 0.1], z_top=5.0)
    F = pebigrid.shift_depth(G, lambda x, y: 0.05 * np.sin(3 * x) * np.cos(2 * y))
    a = areal_grid(F)
    assert np.array_equal(a.nodes, g2.nodes) and np.array_equal(a.neighbors, g2.neighbors)
    assert np.array_equal(a.face_nodes.indices, g2.face_nodes.indices)
    assert np.allclose(a.geometry.cell_volumes, g2.geometry.cell_volumes)
    assert np.array_equal(a.face_constraint, g2.face_constraint)
    d = layer_surfaces(G)
    assert d.shape == (4, g2.num_cells) and np.allclose(d[:, 0], [5.0, 5.1, 5.3, 5.4])
    flopy = pytest.importorskip("flopy")
    pebigrid.write(F, tmp_path / "run" / "layers.disv")
    sim = flopy.mf6.MFSimulation.load(sim_ws=str(tmp_path / "run"), verbosity_level=0)
    dis = sim.get_model("layers").dis
    assert dis.nlay.get_data() == 3 and dis.ncpl.get_data() == g2.num_cells
    df = layer_surfaces(F)
    assert np.allclose(dis.top.array, -df[0])
    assert np.allclose(dis.botm.array, -df[1:])
    # an eroded (incomplete) layered grid is refused with a clear message
    E, _ = pebigrid.remove_cells(G, G.cell_layer == 0)
    with pytest.raises(pebigrid.InvalidGridError, match="not complete|layered"):
        pebigrid.write(E, tmp_path / "run2" / "e.disv")


def test_disv_of_an_eroded_layered_grid(tmp_path):
    flopy = pytest.importorskip("flopy")
    from pebigrid.grid.layered import layer_surfaces

    g2 = areal()
    G = make_layered_grid(g2, [0.1, 0.2, 0.1, 0.1])
    # erode: the top layer of the western half, the bottom layer of the northern half
    c = G.geometry.cell_centroids
    gone = ((G.cell_layer == 0) & (c[:, 0] < 0.5)) | ((G.cell_layer == 3) & (c[:, 1] > 0.5))
    E, _ = pebigrid.remove_cells(G, gone)
    sim = pebigrid.write_modflow_disv(E, tmp_path / "w", name="ero", areal=g2)
    sim = flopy.mf6.MFSimulation.load(sim_ws=str(tmp_path / "w"), verbosity_level=0)
    dis = sim.get_model("ero").dis
    idom = dis.idomain.array
    assert idom.shape == (4, g2.num_cells)
    assert idom.sum() == E.num_cells
    d = layer_surfaces(G)
    act = idom > 0
    botm = dis.botm.array
    assert np.allclose(botm[act], -d[1:][act])
    with pytest.raises(pebigrid.InvalidGridError, match="areal"):
        pebigrid.write_modflow_disv(E, tmp_path / "w2")


def _generic(G):
    """The numpy reference 3D geometry."""
    from pebigrid.grid.geometry import fan_geometry_3d

    return fan_geometry_3d(G)


def test_lean_geometry_of_folded_eroded_grids_matches_the_generic_one():
    from pebigrid.grid.geometry_3d import geometry_3d

    g2 = areal()
    G = make_layered_grid(g2, [0.05, 0.1, 0.08, 0.06], z_top=2.0)
    # folding (non-planar horizontal faces) and a per-node jitter that also bends the
    # vertical faces out of plane (nodes of a column move by different amounts)
    G = pebigrid.shift_depth(G, lambda x, y: 0.1 * pebigrid.peaks(6 * x - 3, 6 * y - 3))
    jitter = 0.01 * np.random.default_rng(4).standard_normal(G.num_nodes)
    G = pebigrid.shift_depth(G, jitter)
    comp = pebigrid.compartments(g2)
    ncomp = int(comp.max()) + 1
    H, _ = pebigrid.erode_layers(G, comp, remove_top=np.arange(ncomp) % 2,
                                 remove_bottom=(np.arange(ncomp) + 1) % 2)
    assert H.num_cells < G.num_cells
    for X in (G, H):
        lean, ref = X.geometry, _generic(X)
        for name in ("face_areas", "face_normals", "face_centroids", "cell_volumes",
                     "cell_centroids"):
            a, b = getattr(lean, name), getattr(ref, name)
            scale = np.abs(b).max()
            assert np.abs(a - b).max() <= 1e-13 * scale, name
        assert np.array_equal(geometry_3d(X).cell_volumes, lean.cell_volumes)
        assert lean.cell_volumes.min() > 0


def test_lean_geometry_of_a_degenerate_face_matches_the_generic_one():
    G = make_layered_grid(pebigrid.testing.example_grid_2d(3, 2), [1.0, 2.0])
    # collapse one vertical face to a segment: zero area, NaN normal, node-mean centroid
    nodes = G.nodes.copy()
    a, b = G.face_nodes.row(0)[:2]
    nodes[b, :2] = nodes[a, :2]
    from dataclasses import replace

    D = replace(G, nodes=nodes)
    lean, ref = D.geometry, _generic(D)
    for name in ("face_areas", "face_normals", "face_centroids", "cell_volumes",
                 "cell_centroids"):
        np.testing.assert_allclose(getattr(lean, name), getattr(ref, name), rtol=0,
                                   atol=1e-13, equal_nan=True, err_msg=name)
