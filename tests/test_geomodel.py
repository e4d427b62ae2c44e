"""2.5D geomodels: remove_cells, compartments, folding, erosion, properties, example 1.6.6."""

from __future__ import annotations

import functools
import importlib.util
import warnings
from pathlib import Path

import numpy as np
import pytest

import pebigrid
from pebigrid.grid.cells import compartments, remove_cells
from pebigrid.geomodel import (
    erode_layers,
    layered_lognormal_permeability,
    lognormal_layers,
    peaks,
    sample_from_box,
    shift_depth,
)
from pebigrid.grid.layered import make_layered_grid
from pebigrid.testing import assert_valid_grid

ROOT = Path(__file__).resolve().parents[1]
BOX = [[0, 0], [1, 0], [1, 1], [0, 1]]


@functools.cache
def areal(faults=(((0.0, 0.3), (1.0, 0.6)),), wells=(((0.3, 0.8), (0.5, 0.8)),)):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return pebigrid.composite_pebi_grid_2d(
            0.1, boundary=BOX, face_constraints=[np.array(f) for f in faults],
            cell_constraints=[np.array(w) for w in wells])


def _check_removal(G, mask, H, maps):
    keep = np.flatnonzero(~mask)
    assert np.array_equal(maps.cell, keep)
    assert np.array_equal(maps.new_cell[keep], np.arange(keep.size))
    assert np.all(maps.new_cell[mask] == -1)
    for new, old, n in ((maps.face, maps.new_face, G.num_faces),
                        (maps.node, maps.new_node, G.num_nodes)):
        assert np.array_equal(old[new], np.arange(new.size))
        assert (old >= 0).sum() == new.size and old.size == n
    # cells keep geometry, labels and sites
    assert np.allclose(H.geometry.cell_volumes, G.geometry.cell_volumes[keep])
    assert np.allclose(H.geometry.cell_centroids, G.geometry.cell_centroids[keep])
    for name in ("sites", "cell_constraint", "site_index", "cell_layer"):
        assert np.array_equal(getattr(H, name), getattr(G, name)[keep]), name
    assert np.array_equal(H.face_constraint, G.face_constraint[maps.face])
    assert np.allclose(H.nodes, G.nodes[maps.node])
    # faces: same nodes (up to orientation), neighbours mapped, -1 in column 1
    old_nb = maps.new_cell[np.maximum(G.neighbors[maps.face], 0)]
    old_nb[G.neighbors[maps.face] < 0] = -1
    flip = maps.face_flipped
    assert np.array_equal(H.neighbors[~flip], old_nb[~flip])
    assert np.array_equal(H.neighbors[flip], old_nb[flip, ::-1])
    assert np.all(H.neighbors[:, 0] >= 0)
    assert np.allclose(H.geometry.face_areas, G.geometry.face_areas[maps.face])
    sign = np.where(flip, -1.0, 1.0)[:, None]
    assert np.allclose(H.geometry.face_normals, sign * G.geometry.face_normals[maps.face])
    # boundary labels: old ones kept, the cut faces get cut_segment
    cut = np.zeros(H.num_faces, bool)
    cut[maps.cut_faces] = True
    assert np.array_equal(cut, (G.neighbors[maps.face] >= 0).all(axis=1) & (H.neighbors[:, 1] < 0))
    assert np.all(H.boundary_segment[cut] == H.info["cut_segment"])
    assert np.array_equal(H.boundary_segment[~cut], G.boundary_segment[maps.face][~cut])
    assert H.info["num_removed_cells"] == mask.sum()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_remove_cells_2d_random(seed):
    G = areal()
    rng = np.random.default_rng(seed)
    mask = rng.random(G.num_cells) < 0.3
    H, maps = remove_cells(G, mask)
    _check_removal(G, mask, H, maps)
    assert_valid_grid(H, domain_measure=G.geometry.cell_volumes[~mask].sum())
    wells = H.info["well_cells"][0]
    assert np.array_equal(maps.cell[wells], np.setdiff1d(G.info["well_cells"][0],
                                                         np.flatnonzero(mask)))
    # the index form gives the same grid
    H2, _ = remove_cells(G, np.flatnonzero(mask))
    assert np.array_equal(H2.neighbors, H.neighbors)
    assert np.array_equal(H2.face_nodes.indices, H.face_nodes.indices)


@pytest.mark.parametrize("seed", [0, 1])
def test_remove_cells_3d_random(seed):
    G = make_layered_grid(areal(), 0.1, num_layers=3)
    rng = np.random.default_rng(seed)
    mask = rng.random(G.num_cells) < 0.4
    H, maps = remove_cells(G, mask)
    _check_removal(G, mask, H, maps)
    assert np.array_equal(H.info["cell_2d"], G.info["cell_2d"][maps.cell])
    assert np.array_equal(H.info["face_interface"], G.info["face_interface"][maps.face])
    assert H.info["cut_segment"] == G.info["num_side_segments"] + 2
    assert_valid_grid(H, domain_measure=G.geometry.cell_volumes[~mask].sum())


def test_remove_cells_then_again_round_trip():
    G = make_layered_grid(areal(), [0.1, 0.2])
    a = np.zeros(G.num_cells, bool)
    a[::3] = True
    H, m1 = remove_cells(G, a)
    b = np.zeros(H.num_cells, bool)
    b[::2] = True
    K, m2 = remove_cells(H, b)
    both = a.copy()
    both[m1.cell[b]] = True
    K2, m = remove_cells(G, both)
    assert np.array_equal(m1.cell[m2.cell], m.cell)
    assert np.array_equal(m1.face[m2.face], m.face)
    assert np.allclose(K.geometry.cell_volumes, K2.geometry.cell_volumes)
    assert_valid_grid(K, pebi=False)


def test_remove_nothing_is_identity():
    G = areal()
    H, maps = remove_cells(G, np.zeros(G.num_cells, bool))
    assert np.array_equal(H.neighbors, G.neighbors) and not maps.face_flipped.any()
    assert maps.cut_faces.size == 0


@pytest.mark.parametrize("mask, match", [
    ("all", "every cell"), ("short", "one entry per cell"), ([10**6], "out of range"),
    ([-1], "out of range"), (np.array([0.5]), "dtype")])
def test_remove_cells_bad_input(mask, match):
    G = areal()
    if mask == "all":
        mask = np.ones(G.num_cells, bool)
    elif mask == "short":
        mask = np.ones(3, bool)
    with pytest.raises((pebigrid.InvalidGeometryError, pebigrid.OptionError), match=match):
        remove_cells(G, mask)


def test_compartments_fault_through_and_fault_ending_inside():
    through = areal()
    p = compartments(through)
    assert p.max() + 1 == 2
    below = through.geometry.cell_centroids[:, 1] < 0.3 + 0.3 * through.geometry.cell_centroids[:, 0]
    assert np.all(p[below] == p[below][0]) and np.all(p[~below] != p[below][0])
    inside = areal(faults=(((0.2, 0.3), (0.8, 0.6)),))
    assert (inside.face_constraint >= 0).sum() > 5
    assert np.all(compartments(inside) == 0)
    # two faults crossing through the box: four compartments; one of them selected: two
    cross = areal(faults=(((0.0, 0.3), (1.0, 0.6)), ((0.6, 0.0), (0.4, 1.0))))
    assert compartments(cross).max() + 1 == 4
    assert compartments(cross, constraints=[1]).max() + 1 == 2
    # 3D: extruded compartments
    G = make_layered_grid(through, 0.1, num_layers=2)
    assert np.array_equal(compartments(G), np.tile(p, 2))


def test_peaks_matches_matlab():
    assert peaks(0.0, 0.0) == pytest.approx(0.98101184)
    assert peaks(1.0, -1.0) == pytest.approx(-2.0 * np.exp(-2) - np.exp(-5) / 3)
    assert peaks(np.zeros((2, 3)), 0.0).shape == (2, 3)


def test_folding_keeps_volumes_and_reports_tpfa(capsys):
    G = make_layered_grid(areal(), 0.05, num_layers=4, z_top=1.0)
    H = shift_depth(G, lambda x, y: 0.05 * peaks(6 * x - 3, 6 * y - 3))
    assert np.allclose(H.geometry.cell_volumes, G.geometry.cell_volumes, rtol=1e-9)
    assert_valid_grid(H, domain_measure=0.2, pebi=False)
    q0, q = pebigrid.quality(G), pebigrid.quality(H)
    with capsys.disabled():
        print(f"\nsite-TPFA error: flat layers {q0.tpfa_site_error:.2e}, "
              f"folded {q.tpfa_site_error:.2e}; max orthogonality angle after folding "
              f"{q.max_orthogonality_angle:.3g}")
    assert q0.tpfa_site_error < 1e-10 and q.tpfa_site_error < 0.1
    assert np.array_equal(H.neighbors, G.neighbors) and H.info == G.info


def test_shift_by_array_thins_and_crossing_surfaces_raise():
    G = make_layered_grid(areal(), 0.1, num_layers=2)
    z = G.nodes[:, 2]
    H = shift_depth(G, -0.5 * (z - 0.2))            # compress to half thickness
    assert H.geometry.cell_volumes.sum() == pytest.approx(0.1)
    with pytest.raises(pebigrid.InvalidGeometryError, match="cross in cell"):
        shift_depth(G, -1.5 * (z - 0.2))            # inverts every layer
    with pytest.raises(pebigrid.InvalidGeometryError, match="cross in cell"):
        shift_depth(G, np.where(z == 0.0, 0.1, 0.0))  # top meets the first interface
    with pytest.raises(pebigrid.InvalidGeometryError, match="not finite"):
        shift_depth(G, lambda x, y: np.where(x > 0.5, np.nan, 0.0))
    with pytest.raises(pebigrid.InvalidGeometryError, match="one value per node"):
        shift_depth(G, np.zeros(3))
    with pytest.raises(pebigrid.InvalidGridError, match="3D"):
        shift_depth(areal(), lambda x, y: 0 * x)


def test_erosion():
    g2 = areal()
    p = compartments(g2)
    G = make_layered_grid(g2, 0.1, num_layers=5)
    H, maps = erode_layers(G, p, remove_top=[0, 2], remove_bottom=[1, 0])
    comp = H.info["compartment"]
    assert np.array_equal(comp, p[H.info["cell_2d"]])
    for c, layers in ((0, [0, 1, 2, 3]), (1, [2, 3, 4])):
        assert np.array_equal(np.unique(H.cell_layer[comp == c]), layers)
        assert (comp == c).sum() == len(layers) * (p == c).sum()
    ns = G.info["num_side_segments"]
    # the exposed top of compartment 1 is labelled top, the exposed bottom of 0 bottom
    top = H.boundary_segment == ns
    bottom = H.boundary_segment == ns + 1
    assert np.allclose(H.geometry.face_centroids[top & (comp[H.neighbors[:, 0]] == 1), 2], 0.2)
    assert np.allclose(H.geometry.face_centroids[bottom & (comp[H.neighbors[:, 0]] == 0), 2], 0.4)
    steps = H.boundary_segment == H.info["cut_segment"]
    assert steps.any() and np.all(H.face_constraint[steps] >= 0)   # steps on the fault
    area = np.bincount(p, g2.geometry.cell_volumes)
    assert_valid_grid(H, domain_measure=0.4 * area[0] + 0.3 * area[1])
    with pytest.raises(pebigrid.InvalidGeometryError, match="compartment 1 would lose"):
        erode_layers(G, p, [0, 3], [0, 2])
    with pytest.raises(pebigrid.InvalidGeometryError, match="one value per compartment"):
        erode_layers(G, p, [0, 1, 2])
    with pytest.raises(pebigrid.InvalidGeometryError, match=">= 0"):
        erode_layers(G, p, [0, -1])
    with pytest.raises(pebigrid.InvalidGeometryError, match="layered"):
        erode_layers(areal(), p, 0)
    with pytest.raises(pebigrid.InvalidGeometryError, match="per areal cell"):
        erode_layers(G, p[:5], 0)


def test_layered_lognormal_permeability_is_deterministic_and_layered():
    G = make_layered_grid(areal(), 0.1, num_layers=3)
    mu = np.log([10.0, 1000.0, 50.0])
    a = layered_lognormal_permeability(G, mu, 0.5, seed=7)
    b = layered_lognormal_permeability(G, mu, 0.5, seed=7)
    c = layered_lognormal_permeability(G, mu, 0.5, seed=8)
    assert np.array_equal(a, b) and not np.allclose(a, c)
    assert np.all(a > 0) and a.shape == (G.num_cells,)
    la = np.log(a)
    for k in range(3):
        assert abs(la[G.cell_layer == k].mean() - mu[k]) < 0.4
    # correlated laterally: neighbours within a layer are closer than random pairs
    inner = (G.neighbors >= 0).all(axis=1) & (G.info["face_interface"] < 0)
    i, j = G.neighbors[inner].T
    d_nb = np.mean(np.abs(la[i] - la[j]))
    rng = np.random.default_rng(0)
    same_layer = rng.permutation(np.flatnonzero(G.cell_layer == 1))
    d_rand = np.mean(np.abs(np.diff(la[same_layer])))
    assert d_nb < 0.6 * d_rand
    with pytest.raises(pebigrid.OptionError, match="one finite value per layer"):
        layered_lognormal_permeability(G, [1.0, 2.0], 0.5)
    with pytest.raises(pebigrid.InvalidGeometryError, match="cell_layer"):
        layered_lognormal_permeability(areal(), 1.0)


def test_lognormal_layers_cube():
    K = lognormal_layers((30, 20, 6), [10.0, 500.0], layer_indices=[0, 2, 6], seed=1)
    assert np.array_equal(K, lognormal_layers((30, 20, 6), [10.0, 500.0],
                                              layer_indices=[0, 2, 6], seed=1))
    assert K[:, :, :2].mean() == pytest.approx(10.0, rel=0.3)
    assert K[:, :, 2:].mean() == pytest.approx(500.0, rel=0.3)
    with pytest.raises(pebigrid.InvalidGeometryError, match="layer_indices"):
        lognormal_layers((3, 3, 6), [1.0, 2.0], layer_indices=[0, 3, 5])


def test_sample_from_box_linear_field():
    G = make_layered_grid(areal(), 0.1, num_layers=4)
    ext = np.array([[0.0, 1.0], [0.0, 1.0], [0.0, 0.4]])
    n = (20, 10, 8)
    ctr = [ext[d, 0] + (np.arange(n[d]) + 0.5) * (ext[d, 1] - ext[d, 0]) / n[d] for d in range(3)]
    X, Y, Z = np.meshgrid(*ctr, indexing="ij")
    v = 1.0 + 2.0 * X - 3.0 * Y + 5.0 * Z
    c = G.geometry.cell_centroids
    exact = 1.0 + 2.0 * c[:, 0] - 3.0 * c[:, 1] + 5.0 * c[:, 2]
    lin = sample_from_box(G, v, ext, method="linear")
    assert np.allclose(lin, exact, atol=1e-12)
    near = sample_from_box(G, v, ext)
    assert np.max(np.abs(near - exact)) <= 0.5 * (2 / 20 + 3 / 10 + 5 * 0.05) + 1e-12
    # default extent: the bounding box of the selected cells (a compartment)
    sel = np.flatnonzero(compartments(G) == 0)
    s = sample_from_box(G, np.arange(2.0).reshape(2, 1, 1), cells=sel)
    assert s.shape == sel.shape and set(np.unique(s)) == {0.0, 1.0}
    assert np.array_equal(sample_from_box(G, v, ext.ravel()), near)
    with pytest.raises(pebigrid.InvalidGeometryError, match="3D array"):
        sample_from_box(G, np.ones((2, 2)))
    with pytest.raises(pebigrid.InvalidGeometryError, match="lo < hi"):
        sample_from_box(G, v, [[0, 1], [1, 0], [0, 1]])
    with pytest.raises(pebigrid.OptionError, match="method"):
        sample_from_box(G, v, ext, method="cubic")


def _example():
    spec = importlib.util.spec_from_file_location(
        "geothermal_1_6_6", ROOT / "examples" / "geothermal_1_6_6.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_geothermal_workflow(tmp_path, capsys):
    ex = _example()
    m = ex.build(cell_size=60.0)
    g2, G0, G = m["grid_2d"], m["layered"], m["grid"]
    assert m["compartments"].max() + 1 == 6                   # as in the chapter
    assert G0.num_cells == 23 * g2.num_cells
    assert_valid_grid(G0, pebi=False)
    area = g2.geometry.cell_volumes.sum()
    assert G0.geometry.cell_volumes.sum() == pytest.approx(area * ex.LAYER_THICKNESS.sum())
    # the chapter's bounds leave 14 layers in every compartment
    assert G.num_cells == 14 * g2.num_cells
    assert np.all(G.geometry.cell_volumes > 0)
    assert_valid_grid(G, pebi=False)
    assert np.all(np.isfinite(m["perm"])) and np.all(m["perm"] > 0)
    # a well column is traced through its layers
    assert set(np.unique(G.cell_constraint)) == set(range(-1, 8))
    files = ex.write_all(m, tmp_path)
    for f in files:
        assert f.stat().st_size > 0, f
    H = pebigrid.read(tmp_path / "geothermal.vtu")
    assert H.num_cells == G.num_cells and np.allclose(H.nodes, G.nodes)
    q = pebigrid.quality(G)
    with capsys.disabled():
        print(f"\ngeothermal h=60: {g2.num_cells} areal cells, {G.num_cells} cells after "
              f"erosion; site-TPFA error after folding {q.tpfa_site_error:.2e}")
