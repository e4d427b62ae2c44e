"""3D cell constraints (wells): line_sites_3d, line_conflict_removal_3d and the wells of
composite_pebi_grid_3d (chapter 1.6.5)."""

from __future__ import annotations

import numpy as np
import pytest

import pebigrid
from pebigrid.errors import InvalidGeometryError, OptionError
from pebigrid.sites.cell_sites_3d import line_conflict_removal_3d, line_sites_3d
from pebigrid.testing import assert_valid_grid, well_cell_offsets

# The multilateral well of the chapter's mlWellPebi3D.m (1.6.5): a vertical main bore from
# the top (z = 1) down to z = 1/2 and four branches in the vertical plane y = 1/2, two
# leaving at z = 3/4 and two at z = 1/2 (reaching the bottom), given as six polylines.
ML_WELL = [
    [[0.5, 0.5, 1.0], [0.5, 0.5, 0.75]],
    [[0.5, 0.5, 0.75], [1 / 5, 0.5, 0.5], [1 / 6, 0.5, 1 / 6]],
    [[0.5, 0.5, 0.75], [4 / 5, 0.5, 0.5], [5 / 6, 0.5, 1 / 6]],
    [[0.5, 0.5, 0.75], [0.5, 0.5, 0.5]],
    [[0.5, 0.5, 0.5], [3 / 5, 0.5, 1 / 3], [2 / 3, 0.5, 0.0]],
    [[0.5, 0.5, 0.5], [2 / 5, 0.5, 1 / 3], [1 / 3, 0.5, 0.0]],
]
CASES = {
    "multilateral": ML_WELL,
    "horizontal": [[[0.05, 0.43, 0.52], [0.95, 0.43, 0.52]]],
    "deviated": [[[0.3, 0.3, 0.0], [0.3, 0.3, 0.4], [0.6, 0.5, 0.7], [0.9, 0.7, 0.8]]],
    "crossing": [[[0.1, 0.1, 0.3], [0.9, 0.9, 0.7]], [[0.9, 0.1, 0.3], [0.1, 0.9, 0.7]]],
}
H = 0.1  # background cell size; well sites at H / 2 (the chapter's CCFactor 1/2)


def _build(paths, shift=0.0, **kw):
    paths = [np.asarray(p, float) + [shift, shift, 0.0] for p in paths]
    return pebigrid.composite_pebi_grid_3d(H, (1, 1, 1), cell_constraints=paths,
                                           cc_factor=0.5, origin=(shift, shift, 0.0), **kw)


def _face_pairs(G):
    nb = G.neighbors
    inner = (nb >= 0).all(axis=1)
    a, b = nb[inner].min(axis=1), nb[inner].max(axis=1)
    return set((a * G.num_cells + b).tolist())


def _check_well_cells(G, paths):
    pairs = _face_pairs(G)
    wc = G.info["well_cells"]
    assert len(wc) == len(paths)
    for k, cells in enumerate(wc):
        assert cells.size >= 2
        assert np.all(G.cell_constraint[cells] >= 0)
        # ordered and contiguous: consecutive well cells share a face
        for a, b in zip(cells[:-1], cells[1:]):
            assert min(a, b) * G.num_cells + max(a, b) in pairs, (k, a, b)
        # ordered along the path: sites advance monotonically in arc length
        p = np.asarray(paths[k], float)
        seg = np.diff(p, axis=0)
        cum = np.r_[0, np.cumsum(np.linalg.norm(seg, axis=1))]
        t = np.linspace(0, 1, 401)
        samples = (p[:-1, None] + t[None, :, None] * seg[:, None]).reshape(-1, 3)
        arc = (cum[:-1, None] + t[None] * np.diff(cum)[:, None]).ravel()
        d = np.linalg.norm(G.sites[cells][:, None] - samples[None], axis=2)
        pos = arc[d.argmin(axis=1)]
        assert np.all(np.diff(pos) > 0), k
    labelled = np.flatnonzero(G.cell_constraint >= 0)
    assert set(labelled.tolist()) == set(np.concatenate(wc).tolist())


@pytest.mark.parametrize("prot", [False, True], ids=["plain", "protected"])
@pytest.mark.parametrize("name", list(CASES))
def test_wells_valid_contiguous_and_offsets(name, prot):
    paths = CASES[name]
    G = _build(paths, prot_layer=prot)
    assert G.kind == "compositePebiGrid3D"
    assert_valid_grid(G, domain_measure=1.0)
    _check_well_cells(G, paths)
    r = well_cell_offsets(G, paths)
    med, mx = float(np.median(r.ratio)), float(r.max_ratio.max())
    print(f"\n{name:12s} prot={prot!s:5s} cells={G.num_cells} well cells={r.cells.size} "
          f"median offset/size={med:.4f} max={mx:.4f}")
    if prot:
        assert med < 0.05 and mx < 0.3
    else:
        # measured: multilateral ~0.03, horizontal (off the lattice lines) ~0.17,
        # deviated ~0.05, crossing ~0.06; centroids follow the background's asymmetry
        assert med < 0.2 and mx < 0.35


def test_multilateral_junctions_are_shared_cells():
    ws = line_sites_3d(ML_WELL, H / 2)
    assert ws.junctions.size == 2
    np.testing.assert_allclose(ws.sites[ws.junctions], [[0.5, 0.5, 0.75], [0.5, 0.5, 0.5]])
    G = _build(ML_WELL)
    wc = G.info["well_cells"]
    top, bottom = wc[0][-1], wc[3][-1]
    for k in (1, 2, 3):
        assert wc[k][0] == top
    for k in (4, 5):
        assert wc[k][0] == bottom
    assert G.info["num_junctions"] == 2
    # the main bore enters through the top and branches 4, 5 leave through the bottom
    assert G.info["num_well_sites_on_boundary"] == 3


def test_crossing_wells_share_one_cell():
    paths = CASES["crossing"]
    ws = line_sites_3d(paths, H / 2)
    assert ws.junctions.size == 1
    np.testing.assert_allclose(ws.sites[ws.junctions[0]], [0.5, 0.5, 0.5], atol=1e-12)
    G = _build(paths)
    common = set(G.info["well_cells"][0].tolist()) & set(G.info["well_cells"][1].tolist())
    assert len(common) == 1
    c = common.pop()
    assert G.cell_constraint[c] == 0  # the shared cell belongs to the first path


def test_horizontal_well_on_lattice_line_is_centred():
    # a path along a line of lattice centres: the background is symmetric around it
    path = [[[0.05, 0.45, 0.55], [0.95, 0.45, 0.55]]]
    G = _build(path)
    assert_valid_grid(G, domain_measure=1.0)
    r = well_cell_offsets(G, path)
    assert float(np.median(r.ratio)) < 1e-9


def _face_order(G, shift=(0, 0, 0)):
    """Faces sorted by their two cells, then by centroid (a numbering-free order)."""
    nb = np.sort(G.neighbors, axis=1)
    c = np.round((G.geometry.face_centroids - shift) * 1e6)
    return np.lexsort((c[:, 2], c[:, 1], c[:, 0], nb[:, 1], nb[:, 0]))


def test_map_coordinates_same_topology():
    for prot in (False, True):
        G0 = _build(ML_WELL, prot_layer=prot)
        G1 = _build(ML_WELL, shift=5e5, prot_layer=prot)
        assert_valid_grid(G1, domain_measure=1.0)
        assert (G0.num_cells, G0.num_faces, G0.num_nodes) == \
            (G1.num_cells, G1.num_faces, G1.num_nodes)
        # the same topology (face and node numbering may differ); the geometry too
        o0, o1 = _face_order(G0), _face_order(G1, [5e5, 5e5, 0])
        np.testing.assert_array_equal(np.sort(G0.neighbors[o0], axis=1),
                                      np.sort(G1.neighbors[o1], axis=1))
        np.testing.assert_array_equal(G0.cell_constraint, G1.cell_constraint)
        for a, b in zip(G0.info["well_cells"], G1.info["well_cells"]):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_allclose(G1.geometry.face_centroids[o1] - [5e5, 5e5, 0],
                                   G0.geometry.face_centroids[o0], atol=1e-8)
        np.testing.assert_allclose(G1.geometry.cell_volumes, G0.geometry.cell_volumes,
                                   rtol=1e-6, atol=1e-12)


def test_deterministic():
    G0 = _build(CASES["crossing"], prot_layer=True)
    G1 = _build(CASES["crossing"], prot_layer=True)
    np.testing.assert_array_equal(G0.nodes, G1.nodes)
    np.testing.assert_array_equal(G0.face_nodes.indices, G1.face_nodes.indices)
    np.testing.assert_array_equal(G0.neighbors, G1.neighbors)


def test_point_well_and_no_wells():
    G = _build([[0.42, 0.57, 0.33]])
    assert_valid_grid(G, domain_measure=1.0)
    assert (G.cell_constraint == 0).sum() == 1 and G.info["well_cells"][0].size == 1
    G = pebigrid.composite_pebi_grid_3d((0.25, 0.2, 0.5), (1, 1, 1))
    assert G.num_cells == 4 * 5 * 2 and np.all(G.cell_constraint == -1)
    assert_valid_grid(G, domain_measure=1.0)


def test_line_sites_3d_spacing_and_size_function():
    ws = line_sites_3d([[[0, 0, 0], [1, 0, 0]]], 0.1)
    np.testing.assert_allclose(np.diff(ws.sites[:, 0]), 0.1)
    np.testing.assert_allclose(ws.spacing, 0.1)
    ws = line_sites_3d([[[0, 0, 0], [1, 0, 0]]], 0.1, cc_rho=lambda x: 0.5 + 0 * x[:, 0])
    assert ws.num_sites == 21
    assert tuple(ws.path_sites[0].tolist()) == tuple(range(21))


def test_line_conflict_removal_3d():
    pts = np.array([[0, 0, 0], [0.3, 0, 0], [1, 1, 1]], float)
    out = line_conflict_removal_3d(pts, [[0.1, 0, 0]], [0.25])
    np.testing.assert_array_equal(out, [[1, 1, 1]])


@pytest.mark.parametrize("paths, match", [
    ([[[0, 0, 0], [np.nan, 1, 1]]], r"cell_constraints\[0\].*finite"),
    ([[[0.1, 0.1, 0.1], [0.2, 0.2, 0.2]], [[0.5, 0.5, 0.5], [0.5, 0.5, 0.5]]],
     r"cell_constraints\[1\].*two distinct"),
    ([[[0, 0, 0], [1, 1]]], r"cell_constraints\[0\]"),
])
def test_line_sites_bad_input(paths, match):
    with pytest.raises(InvalidGeometryError, match=match):
        line_sites_3d(paths, 0.1)


@pytest.mark.parametrize("h", [0.0, -1.0, np.nan])
def test_bad_cell_size(h):
    with pytest.raises((OptionError, OptionError), match="cell_size"):
        line_sites_3d([[[0, 0, 0], [1, 1, 1]]], h)
    with pytest.raises((OptionError, OptionError), match="cell_size"):
        pebigrid.composite_pebi_grid_3d(h, (1, 1, 1))


def test_builder_bad_input():
    with pytest.raises(InvalidGeometryError, match=r"cell_constraints\[1\] leaves the domain"):
        _build([[[0.5, 0.5, 0.2], [0.5, 0.5, 0.8]], [[0.2, 0.2, 0.5], [1.2, 0.2, 0.5]]])
    with pytest.raises(InvalidGeometryError, match="domain_size"):
        pebigrid.composite_pebi_grid_3d(0.2, (1, 1))
    with pytest.raises(OptionError, match="larger than the domain"):
        pebigrid.composite_pebi_grid_3d(2.0, (1, 1, 1))
    with pytest.raises(InvalidGeometryError, match="lies on the boundary"):
        _build([[[0.2, 0.0, 0.5], [0.8, 0.0, 0.5]]])
    with pytest.raises(OptionError, match="cc_factor"):
        pebigrid.composite_pebi_grid_3d(0.2, (1, 1, 1), cc_factor=0)


def test_fc_rho_refines_the_fault_triangles_in_map_coordinates():
    # a vertical fault in a box at map coordinates; fc_rho = 0.5 halves its triangles
    o = np.array([4.5e5, 6.7e6, 1000.0])
    fault = [o + np.array(v) for v in ([50, 0, 0], [50, 100, 0], [50, 100, 100], [50, 0, 100])]
    kw = dict(face_constraints=[np.array(fault)], origin=o)
    G1 = pebigrid.composite_pebi_grid_3d(10.0, (100, 100, 100), **kw)
    seen = []

    def rho(x):
        seen.append(np.asarray(x).copy())
        return np.full(len(x), 0.5)

    G2 = pebigrid.composite_pebi_grid_3d(10.0, (100, 100, 100), fc_rho=rho, **kw)
    n1 = int((G1.face_constraint >= 0).sum())
    n2 = int((G2.face_constraint >= 0).sum())
    assert 3.0 < n2 / n1 < 5.0                       # triangles of half the size
    assert np.allclose(np.vstack(seen).min(axis=0), o + [50, 0, 0])   # map coordinates
