"""Conformity measurements of pebigrid.testing: face coverage of face constraints, well-cell
centroid offsets and the cells a path passes through, on hand-built grids."""

from __future__ import annotations

import dataclasses
import doctest
import itertools

import numpy as np
import pytest
import shapely

import pebigrid
import pebigrid.testing as T
from pebigrid import cartesian_grid_2d, cartesian_grid_3d, clipped_pebi_2d
from pebigrid.errors import InvalidGeometryError, InvalidGridError
from pebigrid.testing import (
    assert_face_conformity,
    face_conformity_2d,
    path_cells_2d,
    well_cell_offsets,
)

UNIT = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])


# --------------------------------------------------------------------------- helpers
def labelled(G, *, faces=None, cells=None):
    """The same grid with face/cell constraint labels (a new Grid from the same arrays)."""
    return dataclasses.replace(
        G, face_constraint=G.face_constraint if faces is None else faces,
        cell_constraint=G.cell_constraint if cells is None else cells)


def faces_on(G, line, tol=1e-12):
    """Faces with both nodes on a polyline (within tol)."""
    fn = G.face_nodes.indices.reshape(-1, 2)
    geom = shapely.LineString(line)
    d = np.maximum(shapely.distance(geom, shapely.points(G.nodes[fn[:, 0]])),
                   shapely.distance(geom, shapely.points(G.nodes[fn[:, 1]])))
    return np.flatnonzero(d <= tol)


def label_faces(G, lines):
    labels = np.full(G.num_faces, -1)
    for c, line in enumerate(lines):
        labels[faces_on(G, line)] = c
    return labels


def mirrored_sites(polyline, h, dn, spacing, box):
    """Sites mirrored across a polyline (each segment a whole number of 1D cells of
    length ~h), plus a lattice of background sites kept out of every conformity circle.

    Returns the sites and, for each 1D cell, the indices of its two mirror sites."""
    polyline = np.asarray(polyline, float)
    sites, verts, radius = [], [], []
    for p, q in itertools.pairwise(polyline):
        length = np.hypot(*(q - p))
        m = max(1, round(length / h))
        t = (q - p) / length
        normal = np.array([-t[1], t[0]])
        k = np.arange(m)
        mid = p + (q - p) * ((k + 0.5) / m)[:, None]
        for c in mid:
            sites += [c + dn * normal, c - dn * normal]
        verts.append(p + (q - p) * (np.arange(m + 1) / m)[:, None])
        radius.append(np.hypot(0.5 * length / m, dn))
    sites = np.array(sites)
    pairs = np.arange(sites.shape[0]).reshape(-1, 2)
    x0, y0, x1, y1 = box
    xs = np.arange(x0 + 0.5 * spacing, x1, spacing)
    ys = np.arange(y0 + 0.5 * spacing, y1, spacing)
    bg = np.column_stack([g.ravel() for g in np.meshgrid(xs, ys)])
    far = shapely.distance(shapely.LineString(polyline), shapely.points(bg)) > 1.5 * max(radius)
    return np.vstack([sites, bg[far]]), pairs


def mirror_faces(G, pairs):
    """Interior faces between the two mirror sites of a 1D cell."""
    nb = G.neighbors
    interior = (nb >= 0).all(axis=1)
    s = np.where(interior[:, None], G.site_index[np.maximum(nb, 0)], -1)
    lo, hi = s.min(axis=1), s.max(axis=1)
    return np.flatnonzero(interior & (hi == lo + 1) & (lo % 2 == 0) & (hi < pairs.size))


# --------------------------------------------------------------------------- doctests
@pytest.mark.parametrize("name", ["face_conformity_2d", "assert_face_conformity",
                                  "well_cell_offsets", "path_cells_2d",
                                  "face_conformity_3d", "assert_face_conformity_3d"])
def test_examples_in_docstrings(name):
    finder = doctest.DocTestFinder()
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    for test in finder.find(getattr(T, name), name, globs=vars(T).copy()):
        runner.run(test)
    assert runner.failures == 0


def test_polylines_module_examples():
    import pebigrid.geometry.polylines as P

    failures, _ = doctest.testmod(P, optionflags=doctest.ELLIPSIS)
    assert failures == 0


# --------------------------------------------------------------------------- Cartesian
@pytest.fixture
def cart():
    return cartesian_grid_2d((5, 4), (1.0, 1.0))


FAULT = [[0.0, 0.5], [1.0, 0.5]]


def test_full_coverage_on_a_row_of_faces(cart):
    G = labelled(cart, faces=label_faces(cart, [FAULT]))
    r = face_conformity_2d(G, [FAULT])
    assert r.fraction.tolist() == [1.0]
    assert r.length.tolist() == [1.0] and r.covered.tolist() == [1.0]
    assert r.num_faces.tolist() == [5] and r.num_off.tolist() == [0]
    assert r.max_offset.tolist() == [0.0]
    assert r.uncovered[0].shape == (0, 2) and r.bad_labels.size == 0
    assert_face_conformity(G, [FAULT])


def test_a_missing_label_is_an_uncovered_stretch(cart):
    labels = label_faces(cart, [FAULT])
    gone = faces_on(cart, [[0.4, 0.5], [0.6, 0.5]])
    labels[gone] = -1
    G = labelled(cart, faces=labels)
    r = face_conformity_2d(G, [FAULT])
    assert r.fraction[0] == pytest.approx(0.8, abs=1e-15)
    np.testing.assert_allclose(r.uncovered[0], [[0.4, 0.6]], atol=1e-15)
    np.testing.assert_allclose(r.uncovered_points[0], [[0.5, 0.5]], atol=1e-15)
    with pytest.raises(InvalidGridError, match=r"face conformity: face constraint 0 is covered "
                                               r"to a fraction 0\.8 .*around \(0\.5, 0\.5\)"):
        assert_face_conformity(G, [FAULT])
    assert_face_conformity(G, [FAULT], min_fraction=0.8 - 1e-12)


def test_a_label_on_a_wrong_face_is_detected(cart):
    labels = label_faces(cart, [FAULT])
    wrong = faces_on(cart, [[0.2, 0.0], [0.2, 0.25]])  # a vertical face off the fault
    labels[wrong] = 0
    G = labelled(cart, faces=labels)
    r = face_conformity_2d(G, [FAULT])
    assert r.fraction.tolist() == [1.0] and r.num_off.tolist() == [1]
    assert r.off_faces[0].tolist() == wrong.tolist()
    assert r.max_offset[0] == pytest.approx(0.5 / np.sqrt(2))
    with pytest.raises(InvalidGridError, match=rf"face {wrong[0]} is labelled with face "
                                               r"constraint 0 but does not lie on it"):
        assert_face_conformity(G, [FAULT])


def test_a_face_labelled_with_the_other_fault_counts_for_neither(cart):
    other = [[0.6, 0.0], [0.6, 1.0]]
    labels = label_faces(cart, [FAULT, other])
    f = faces_on(cart, [[0.6, 0.0], [0.6, 0.25]])
    labels[f] = 0  # a face of fault 1 labelled as fault 0
    r = face_conformity_2d(labelled(cart, faces=labels), [FAULT, other])
    assert r.num_off.tolist() == [1, 0]
    assert r.fraction[1] == pytest.approx(0.75)


def test_labels_that_name_no_constraint(cart):
    labels = label_faces(cart, [FAULT])
    labels[3] = 7
    G = labelled(cart, faces=labels)
    assert face_conformity_2d(G, [FAULT]).bad_labels.tolist() == [3]
    with pytest.raises(InvalidGridError, match=r"face 3 \(7\)"):
        assert_face_conformity(G, [FAULT])


def test_constraints_are_clipped_to_the_boundary(cart):
    long_fault = [[-0.5, 0.5], [1.5, 0.5]]
    G = labelled(cart, faces=label_faces(cart, [FAULT]))
    r = face_conformity_2d(G, [long_fault])
    assert r.fraction[0] == pytest.approx(0.5)
    np.testing.assert_allclose(r.uncovered[0], [[0.0, 0.5], [1.5, 2.0]])
    r = face_conformity_2d(G, [long_fault], boundary=UNIT)
    assert r.length[0] == pytest.approx(1.0) and r.fraction[0] == pytest.approx(1.0)
    assert_face_conformity(G, [long_fault], boundary=UNIT)
    # a constraint with nothing inside needs no faces
    r = face_conformity_2d(G, [long_fault, [[2, 2], [3, 3]]], boundary=UNIT)
    assert r.length[1] == 0 and r.fraction[1] == 1


def test_bent_and_crossing_constraints(cart):
    bent = [[0.0, 0.5], [0.6, 0.5], [0.6, 1.0]]
    cross = [[0.4, 0.0], [0.4, 1.0]]
    G = labelled(cart, faces=label_faces(cart, [bent, cross]))
    r = face_conformity_2d(G, [bent, cross])
    np.testing.assert_allclose(r.fraction, [1.0, 1.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(r.length, [1.1, 1.0])
    assert_face_conformity(G, [bent, cross])


def test_closed_constraint_including_the_face_at_its_closing_vertex():
    G = cartesian_grid_2d((5, 5), (1.0, 1.0))
    ring = [[0.2, 0.2], [0.8, 0.2], [0.8, 0.8], [0.2, 0.8], [0.2, 0.2]]
    labels = label_faces(G, [ring])
    r = face_conformity_2d(labelled(G, faces=labels), [ring])
    assert r.fraction[0] == pytest.approx(1.0, abs=1e-15)
    # the face ending at the closing vertex, on the last segment
    f = faces_on(G, [[0.2, 0.4], [0.2, 0.2]])
    labels[f] = -1
    r = face_conformity_2d(labelled(G, faces=labels), [ring])
    assert r.fraction[0] == pytest.approx(11 / 12)
    np.testing.assert_allclose(r.uncovered[0], [[2.2, 2.4]])
    np.testing.assert_allclose(r.uncovered_points[0], [[0.2, 0.3]])


def test_tolerance_and_map_coordinates():
    G = cartesian_grid_2d((5, 4), (1e4, 1e4), origin=(1e6, 2e6))
    fault = np.array(FAULT) * 1e4 + [1e6, 2e6]
    fn = G.face_nodes.indices.reshape(-1, 2)
    labels = np.where(np.all(G.nodes[fn, 1] == 2e6 + 5e3, axis=1), 0, -1)
    H = labelled(G, faces=labels)
    assert_face_conformity(H, [fault])
    # nudge the nodes of the fault's row off it: by 1e-11 of the diagonal it still lies
    # on it, by 1e-6 it does not
    row = np.unique(fn[labels == 0])
    for shift, ok in ((1e-11, True), (1e-6, False)):
        nodes = G.nodes.copy()
        nodes[row, 1] += shift * np.hypot(1e4, 1e4)
        K = dataclasses.replace(H, nodes=nodes)
        if ok:
            assert_face_conformity(K, [fault])
        else:
            with pytest.raises(InvalidGridError, match="does not lie on it"):
                assert_face_conformity(K, [fault])
            assert face_conformity_2d(K, [fault]).max_offset[0] == pytest.approx(1e-6)


def test_bad_input(cart):
    with pytest.raises(InvalidGeometryError, match=r"face_constraints\[0\]"):
        face_conformity_2d(cart, [[[0, 0], [np.nan, 1]]])
    with pytest.raises(InvalidGridError, match="needs a 2D grid"):
        face_conformity_2d(cartesian_grid_3d((2, 2, 2), (1, 1, 1)), [FAULT])


# --------------------------------------------------------------------------- PEBI grids
@pytest.mark.parametrize("polyline", [
    [[0.0, 0.3], [1.0, 0.55]],                        # a straight fault across the domain
    [[0.1, 0.2], [0.5, 0.5], [0.9, 0.5]],             # a bent fault ending inside
], ids=["straight", "bent"])
@pytest.mark.parametrize("shift, scale", [(0.0, 1.0), (1e6, 1e4)])
def test_mirrored_sites_give_full_coverage(polyline, shift, scale):
    """Sites mirrored across the fault in pairs (and a tip site on the circle around each
    end inside the domain): the faces between the pairs trace the fault exactly."""
    polyline = np.asarray(polyline)
    sites, pairs = mirrored_sites(polyline, 0.1, 0.02, 0.07, (0, 0, 1, 1))
    tips = []
    if polyline[0, 0] > 0:  # ends inside: a tip site beyond each end, on its circle
        radius = np.hypot(0.05, 0.02)
        for end, nxt in ((polyline[0], polyline[1]), (polyline[-1], polyline[-2])):
            t = (end - nxt) / np.hypot(*(end - nxt))
            tips.append(end + radius * t)
        sites = np.vstack([sites[:pairs.size], tips, sites[pairs.size:]])
    G = clipped_pebi_2d(sites * scale + shift, UNIT * scale + shift)
    f = mirror_faces(G, pairs)
    assert f.size == pairs.shape[0]
    labels = np.full(G.num_faces, -1)
    labels[f] = 0
    H = labelled(G, faces=labels)
    fault = polyline * scale + shift
    r = face_conformity_2d(H, [fault], boundary=UNIT * scale + shift)
    assert r.fraction[0] == pytest.approx(1.0, abs=1e-12)
    assert r.max_offset[0] < 1e-13 and r.num_off[0] == 0
    assert_face_conformity(H, [fault], boundary=UNIT * scale + shift)
    # drop one label: the stretch is found; label a background face: found
    labels[f[len(f) // 2]] = -1
    with pytest.raises(InvalidGridError, match=r"face constraint 0 is covered to a fraction"):
        assert_face_conformity(labelled(G, faces=labels), [fault])
    labels[f[len(f) // 2]] = 0
    other = np.setdiff1d(np.flatnonzero((G.neighbors >= 0).all(axis=1)), f)[0]
    labels[other] = 0
    with pytest.raises(InvalidGridError, match=rf"face {other} is labelled with face constr"):
        assert_face_conformity(labelled(G, faces=labels), [fault])


# --------------------------------------------------------------------------- wells
def test_well_cell_offsets_on_a_cartesian_row(cart):
    cells = np.full(cart.num_cells, -1)
    cells[5:10] = 0              # the second row, centroids at y = 0.375
    cells[17] = 1                # centroid (0.5, 0.875)
    G = labelled(cart, cells=cells)
    r = well_cell_offsets(G, [[[0.0, 0.375], [1.0, 0.375]], [0.5, 0.9], [[0.1, 0.1]]])
    assert r.cells.tolist() == [5, 6, 7, 8, 9, 17] and r.well.tolist() == [0] * 5 + [1]
    np.testing.assert_allclose(r.offset, [0, 0, 0, 0, 0, 0.025], atol=1e-15)
    size = np.sqrt(0.2 * 0.25)
    np.testing.assert_allclose(r.ratio[-1], 0.025 / size)
    assert r.num_cells.tolist() == [5, 1, 0]
    np.testing.assert_allclose(r.max_ratio[:2], [0, 0.025 / size], atol=1e-15)
    assert np.isnan(r.median_offset[2]) and np.isnan(r.max_ratio[2])


def test_well_cell_offsets_of_a_slanted_well(cart):
    cells = np.full(cart.num_cells, -1)
    cells[5:10] = 0
    well = [[0.0, 0.3], [1.0, 0.45]]
    r = well_cell_offsets(labelled(cart, cells=cells), [well])
    cen = cart.geometry.cell_centroids[5:10]
    expected = shapely.distance(shapely.LineString(well), shapely.points(cen))
    np.testing.assert_allclose(r.offset, expected, rtol=1e-12)
    assert r.median_offset[0] == pytest.approx(np.median(expected))
    assert r.max_offset[0] == pytest.approx(expected.max())


def test_well_cell_offsets_in_3d():
    G = cartesian_grid_3d((3, 3, 4), (3.0, 3.0, 8.0))
    cen = G.geometry.cell_centroids
    cells = np.where(np.isclose(cen[:, 0], 1.5) & np.isclose(cen[:, 1], 1.5), 0, -1)
    r = well_cell_offsets(labelled(G, cells=cells), [[[1.5, 1.5, 0.0], [1.5, 1.7, 8.0]]])
    assert r.num_cells.tolist() == [4]
    assert np.all(r.offset > 0) and r.max_offset[0] < 0.2
    cen = G.geometry.cell_centroids[r.cells]
    u = np.array([0.0, 0.2, 8.0]) / np.hypot(0.2, 8.0)
    w = cen - [1.5, 1.5, 0.0]
    np.testing.assert_allclose(r.offset, np.linalg.norm(np.cross(w, u), axis=1), rtol=1e-12)
    np.testing.assert_allclose(r.ratio, r.offset / 2.0 ** (1 / 3))  # cells of 1 x 1 x 2


def test_well_cell_offsets_on_pebi_cells_along_a_well():
    path = np.array([[0.15, 0.2], [0.5, 0.45], [0.85, 0.5]])
    line = shapely.LineString(path)
    s = shapely.line_interpolate_point(line, np.linspace(0, line.length, 12))
    well_sites = shapely.get_coordinates(s)
    bg = mirrored_sites([[0, 0], [1, 0]], 1, 0.01, 0.08, (0, 0, 1, 1))[0][2:]
    bg = bg[shapely.distance(line, shapely.points(bg)) > 0.06]
    G = clipped_pebi_2d(np.vstack([well_sites, bg]), UNIT)
    cells = np.where(G.site_index < well_sites.shape[0], 0, -1)
    r = well_cell_offsets(labelled(G, cells=cells), [path])
    assert r.num_cells[0] == 12
    cen = G.geometry.cell_centroids[r.cells]
    np.testing.assert_allclose(r.offset, shapely.distance(line, shapely.points(cen)),
                               rtol=1e-12, atol=1e-15)
    size = np.sqrt(G.geometry.cell_volumes[r.cells])
    np.testing.assert_allclose(r.ratio, r.offset / size)
    assert r.median_ratio[0] == pytest.approx(np.median(r.offset / size))
    assert r.max_offset[0] == pytest.approx(r.offset.max())


def test_well_labels_that_name_no_well(cart):
    cells = np.full(cart.num_cells, -1)
    cells[2] = 4
    with pytest.raises(InvalidGridError, match=r"cell 2 \(4\)"):
        well_cell_offsets(labelled(cart, cells=cells), [[0.5, 0.5]])


# --------------------------------------------------------------------------- paths
@pytest.fixture
def grid55():
    return cartesian_grid_2d((5, 5), (1.0, 1.0))


def test_path_cells_in_order_along_the_path(grid55):
    row = path_cells_2d(grid55, [[0.05, 0.5], [0.95, 0.5]])
    assert row.tolist() == [10, 11, 12, 13, 14]
    assert path_cells_2d(grid55, [[0.95, 0.5], [0.05, 0.5]]).tolist() == [14, 13, 12, 11, 10]
    bent = path_cells_2d(grid55, [[0.1, 0.1], [0.5, 0.1], [0.5, 0.9]])
    assert bent.tolist() == [0, 1, 2, 7, 12, 17, 22]


def test_path_through_grid_nodes_touches_no_extra_cells(grid55):
    assert path_cells_2d(grid55, [[0.05, 0.05], [0.95, 0.95]]).tolist() == [0, 6, 12, 18, 24]


def test_path_re_entering_a_cell_lists_it_again(grid55):
    zig = [[0.1, 0.1], [0.3, 0.1], [0.3, 0.3], [0.1, 0.3], [0.1, 0.12]]
    assert path_cells_2d(grid55, zig).tolist() == [0, 1, 6, 5, 0]


def test_path_along_a_face_and_outside_the_grid(grid55):
    assert path_cells_2d(grid55, [[0.1, 0.4], [0.5, 0.4]]).size == 0  # exactly on faces
    assert path_cells_2d(grid55, [[0.1, 0.4 + 1e-9], [0.5, 0.4 + 1e-9]]).tolist() == [10, 11,
                                                                                      12]
    assert path_cells_2d(grid55, [[-1.0, 0.5], [0.3, 0.5]]).tolist() == [10, 11]
    assert path_cells_2d(grid55, [[2.0, 2.0], [3.0, 3.0]]).size == 0


def test_point_paths(grid55):
    assert path_cells_2d(grid55, [0.5, 0.5]).tolist() == [12]
    assert path_cells_2d(grid55, [[0.5, 0.5]]).tolist() == [12]
    assert path_cells_2d(grid55, [[0.4, 0.5]]).tolist() == [11]  # on a face: lower cell
    assert path_cells_2d(grid55, [[0.4, 0.4]]).tolist() == [6]   # on a node
    assert path_cells_2d(grid55, [[3.0, 0.4]]).size == 0
    with pytest.raises(InvalidGeometryError, match="path"):
        path_cells_2d(grid55, [[0.1, np.nan]])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_path_cells_on_a_pebi_grid_match_the_cells_the_path_crosses(seed):
    rng = np.random.default_rng(seed)
    L = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float)
    sites = rng.random((300, 2)) * 2
    G = clipped_pebi_2d(sites, L)
    path = np.array([[0.1, 1.7], [1.6, 1.5], [1.8, 0.2], [0.2, 0.6]])  # leaves the L, back
    cells = path_cells_2d(G, path)
    # the same set as brute force: cells the path crosses with positive length
    from pebigrid.grid.paths import _cell_polygons

    polys = _cell_polygons(G)
    inter = shapely.length(shapely.intersection(shapely.LineString(path), polys))
    assert set(cells.tolist()) == set(np.flatnonzero(inter > 1e-12).tolist())
    assert np.all(cells[1:] != cells[:-1])
    # in order along the path: the arc position of each cell's entry increases
    line = shapely.LineString(path)
    pos = []
    last = -1.0
    for c in cells:
        parts = shapely.get_parts(shapely.intersection(line, polys[c]))
        starts = sorted(min(shapely.line_locate_point(line, shapely.get_point(p, k))
                            for k in (0, -1)) for p in parts if shapely.length(p) > 0)
        nxt = min(s for s in starts if s >= last - 1e-12)
        pos.append(nxt)
        last = nxt
    assert np.all(np.diff(pos) > 0)


def test_public_access_through_pebigrid_testing():
    assert pebigrid.testing.face_conformity_2d is face_conformity_2d
    assert "assert_face_conformity" in T.__all__


# --------------------------------------------------------------------------- 3D faults
_TILTED = np.array([[0.2, 0.2, 0.2], [0.8, 0.3, 0.25], [0.7, 0.8, 0.35]])
_BOX3 = ((0, 0, 0), (1, 1, 1))


@pytest.fixture(scope="module")
def fault_3d():
    """A composite 3D grid of a tilted quadrilateral fault inside the box (planar: the
    fourth vertex is put on the plane of the first three) and a box-cutting horizontal one."""
    a, b, c = _TILTED
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n)
    d = np.array([0.25, 0.7, 0.3])
    quad = np.vstack([_TILTED, d - ((d - a) @ n) * n])
    wall = np.array([[-1, -1, 0.8], [2, -1, 0.8], [2, 2, 0.8], [-1, 2, 0.8]])
    faults = [quad, wall]
    return pebigrid.composite_pebi_grid_3d(0.125, (1, 1, 1), face_constraints=faults), faults


def test_3d_faults_are_covered_by_their_faces(fault_3d):
    G, faults = fault_3d
    r = T.face_conformity_3d(G, faults, box=_BOX3)
    assert r.num_off.tolist() == [0, 0] and np.all(r.num_faces > 0)
    # the wall is clipped to the box: a unit square; the quadrilateral lies inside it
    assert r.area[1] == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(r.fraction, 1.0, rtol=0, atol=1e-9)
    T.assert_face_conformity_3d(G, faults, box=_BOX3)


def test_3d_a_missing_or_wrong_label_is_detected(fault_3d):
    G, faults = fault_3d
    lab = np.asarray(G.face_constraint).copy()
    on_quad = np.flatnonzero(lab == 0)
    missing = lab.copy()
    missing[on_quad[0]] = -1
    H = dataclasses.replace(G, face_constraint=missing)
    r = T.face_conformity_3d(H, faults, box=_BOX3)
    assert r.fraction[0] < 1 - 1e-6 and r.fraction[1] == pytest.approx(1.0)
    with pytest.raises(InvalidGridError, match="face constraint 0 is covered to a fraction"):
        T.assert_face_conformity_3d(H, faults, box=_BOX3)
    wrong = lab.copy()
    off = int(np.flatnonzero(lab == -1)[0])
    wrong[off] = 1
    H = dataclasses.replace(G, face_constraint=wrong)
    with pytest.raises(InvalidGridError, match=f"face {off} is labelled with face constraint 1"):
        T.assert_face_conformity_3d(H, faults, box=_BOX3)
    wrong[off] = 7
    H = dataclasses.replace(G, face_constraint=wrong)
    with pytest.raises(InvalidGridError, match="does not exist"):
        T.assert_face_conformity_3d(H, faults, box=_BOX3)
