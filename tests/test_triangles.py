"""Tests of :func:`pebigrid.triangle_grid` and :func:`pebigrid.pebi` (MRST ``triangleGrid``
and ``pebi``)."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

import pebigrid
from pebigrid.errors import InvalidGeometryError, OptionError
from pebigrid.grid import Grid
from pebigrid.builders.cartesian import cartesian_grid_2d
from pebigrid.voronoi.triangles import pebi, triangle_grid

try:
    from pebigrid.testing import assert_valid_grid
except ImportError:  # pragma: no cover - the module is written in parallel
    assert_valid_grid = None

CHAPTER_SITES = [[0, 0], [1, 0], [1, 1], [0, 1], [1 / 3, 1 / 3]]


def lattice(n: int, amplitude: float = 0.0, seed: int = 0, keep: int = 1) -> np.ndarray:
    """``n`` by ``n`` lattice on the unit square; points at least ``keep`` rows from the
    boundary perturbed by ``amplitude * N(0, 1)`` (the chapter's example for ``keep=1``)."""
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    sites = np.column_stack([x.ravel(), y.ravel()])
    h = 1.0 / (n - 1)
    inner = ((sites > (keep - 0.5) * h) & (sites < 1 - (keep - 0.5) * h)).all(axis=1)
    rng = np.random.default_rng(seed)
    sites[inner] += amplitude * rng.standard_normal((int(inner.sum()), 2))
    return sites


def hull_area(points) -> float:
    return float(shapely.MultiPoint(np.asarray(points)).convex_hull.area)


def check_grid(g: Grid, area: float, *, pebi_grid: bool) -> None:
    """Invariants: pebigrid.testing if available, plus our own small checks."""
    if assert_valid_grid is not None:
        assert_valid_grid(g, domain_measure=area, pebi=pebi_grid)
    geo = g.geometry
    assert np.all(geo.cell_volumes > 0)
    assert np.isclose(geo.cell_volumes.sum(), area, rtol=1e-12)
    # Closure: sum of outward area-weighted normals vanishes in every cell.
    cf = g.cell_faces
    cell = cf.row_of_entry
    f = cf.indices
    sign = np.where(g.neighbors[f, 0] == cell, 1.0, -1.0)
    vec = (geo.face_areas[f] * sign)[:, None] * geo.face_normals[f]
    closure = np.column_stack([np.bincount(cell, vec[:, k], g.num_cells) for k in range(2)])
    perimeter = np.bincount(cell, geo.face_areas[f], g.num_cells)
    assert np.abs(closure).max(axis=1).max() <= 1e-12 * perimeter.max()
    # Boundary faces: cell in column 0, normal outward (away from the cell centroid).
    bnd = g.neighbors[:, 1] < 0
    assert np.all(g.neighbors[:, 0] >= 0)
    out = np.einsum("ij,ij->i", geo.face_centroids[bnd] - geo.cell_centroids[g.neighbors[bnd, 0]],
                    geo.face_normals[bnd])
    assert np.all(out > 0)


def orthogonality_and_bisector(g: Grid) -> tuple[float, float, float]:
    """Over interior faces: max |sin| of the angle between face normal and site-to-site
    vector; the same times the face length over the bounding-box diagonal ``L`` (how far a
    face end leaves the perpendicular: round-off makes ``|sin|`` of a face much shorter
    than ``L`` larger, never this); and the max distance of the face centroid from the
    bisector over the site distance."""
    inner = (g.neighbors >= 0).all(axis=1)
    s0 = g.sites[g.neighbors[inner, 0]]
    s1 = g.sites[g.neighbors[inner, 1]]
    d = s1 - s0
    dist = np.hypot(d[:, 0], d[:, 1])
    n = g.geometry.face_normals[inner]
    sin = np.abs(n[:, 0] * d[:, 1] - n[:, 1] * d[:, 0]) / dist
    assert np.all(np.einsum("ij,ij->i", n, d) > 0), "normals must point from column 0 to 1"
    L = float(np.hypot(*(g.nodes.max(axis=0) - g.nodes.min(axis=0))))
    offset = np.abs(np.einsum("ij,ij->i", g.geometry.face_centroids[inner] - 0.5 * (s0 + s1),
                              d)) / dist**2
    return float(sin.max()), float((sin * g.geometry.face_areas[inner]).max() / L), \
        float(offset.max())


def topology_signature(g: Grid):
    """Numbering-independent description: per-cell face counts, the set of adjacent cell
    pairs and the boundary faces per cell."""
    inner = (g.neighbors >= 0).all(axis=1)
    pairs = np.sort(g.neighbors[inner], axis=1)
    pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    nbnd = np.bincount(g.neighbors[~inner, 0], minlength=g.num_cells)
    return g.cell_faces.counts.tolist(), pairs.tolist(), nbnd.tolist()


# --------------------------------------------------------------------------- triangle_grid
def test_public_names():
    assert pebigrid.triangle_grid is triangle_grid
    assert pebigrid.pebi is pebi


def test_triangle_grid_chapter_five_sites():
    g = triangle_grid(CHAPTER_SITES)
    assert (g.num_cells, g.num_faces, g.num_nodes) == (4, 8, 5)
    assert g.kind == "triangleGrid"
    np.testing.assert_array_equal(g.nodes, np.asarray(CHAPTER_SITES, float))
    check_grid(g, 1.0, pebi_grid=False)
    # Sites are the triangle centroids.
    np.testing.assert_allclose(g.sites, g.geometry.cell_centroids, atol=1e-15)
    # Boundary faces are their own boundary segments; interior ones have none.
    bnd = g.neighbors[:, 1] < 0
    assert bnd.sum() == 4
    np.testing.assert_array_equal(g.boundary_segment[bnd], np.flatnonzero(bnd))
    assert np.all(g.boundary_segment[~bnd] == -1)
    # The site (1/3, 1/3) is in all four triangles; every cell has three faces.
    assert np.all(g.cell_faces.counts == 3)
    cn = g.cell_nodes.indices.reshape(-1, 3)
    assert np.all((cn == 4).any(axis=1))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_triangle_grid_random_points(seed):
    pts = np.random.default_rng(seed).random((300, 2)) * [3.0, 1.0]
    g = triangle_grid(pts)
    check_grid(g, hull_area(pts), pebi_grid=False)
    nb = int((g.neighbors[:, 1] < 0).sum())
    # Euler: 3 m = 2 F - nb, and every triangle lists its three edges.
    assert 3 * g.num_cells == 2 * g.num_faces - nb
    assert np.all(g.cell_faces.counts == 3)
    # Counter-clockwise cell nodes: positive shoelace areas equal to the cell volumes.
    p = g.nodes[g.cell_nodes.indices.reshape(-1, 3)]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    np.testing.assert_allclose(0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]),
                               g.geometry.cell_volumes, rtol=1e-12)
    # Interior normals point from neighbors[:, 0] to neighbors[:, 1].
    inner = g.neighbors[:, 1] >= 0
    c = g.geometry.cell_centroids
    d = c[g.neighbors[inner, 1]] - c[g.neighbors[inner, 0]]
    assert np.all(np.einsum("ij,ij->i", d, g.geometry.face_normals[inner]) > 0)


def test_triangle_grid_given_triangles_either_orientation():
    pts = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [5, 5]], float)  # point 4 unused
    tris = np.array([[0, 1, 2], [0, 3, 2]])  # second one clockwise
    g = triangle_grid(pts, tris)
    assert g.num_nodes == 5 and g.num_cells == 2 and g.num_faces == 5
    check_grid(g, 1.0, pebi_grid=False)
    # Cell t is triangle t, with the same nodes.
    for t in range(2):
        assert set(g.cell_nodes.row(t).tolist()) == set(tris[t].tolist())
    # Float arrays of whole numbers (MATLAB style) are accepted.
    g2 = triangle_grid(pts, tris.astype(float))
    np.testing.assert_array_equal(g2.face_nodes.indices, g.face_nodes.indices)


def test_triangle_grid_map_coordinates_same_topology():
    pts = np.random.default_rng(3).random((200, 2))
    g = triangle_grid(pts)
    gm = triangle_grid(pts * 1e4 + 1e6)
    np.testing.assert_array_equal(g.face_nodes.indices, gm.face_nodes.indices)
    np.testing.assert_array_equal(g.cell_faces.indices, gm.cell_faces.indices)
    np.testing.assert_array_equal(g.neighbors, gm.neighbors)
    np.testing.assert_allclose(gm.geometry.cell_volumes, 1e8 * g.geometry.cell_volumes,
                               rtol=1e-9)
    check_grid(gm, hull_area(pts * 1e4 + 1e6), pebi_grid=False)


@pytest.mark.parametrize("triangles, match", [
    ([[0, 1, 2], [0, 2, 4]], "triangle 1 has point indices"),
    ([[0, 1, 2], [0, 2, -1]], "triangle 1 has point indices"),
    ([[0, 1, 1]], "triangle 0 repeats a point"),
    ([[0, 1, 2.5]], "integer point indices"),
    ([[0, 1, 2, 3]], "shape"),
    ([[True, False, True]], "integer point indices"),
    ([[0, 1, 2], [0, 1, 3]], "overlap"),
])
def test_triangle_grid_bad_triangles(triangles, match):
    with pytest.raises(InvalidGeometryError, match=match):
        triangle_grid([[0, 0], [1, 0], [1, 1], [0, 1]], triangles)


def test_triangle_grid_degenerate_and_nonmanifold_triangles():
    pts = [[0, 0], [1, 0], [2, 0], [0, 1], [0, -1], [1, 1]]
    with pytest.raises(InvalidGeometryError, match="triangle 1 .* is degenerate"):
        triangle_grid(pts, [[0, 1, 3], [0, 1, 2]])
    with pytest.raises(InvalidGeometryError, match="shared by 3 triangles"):
        triangle_grid(pts, [[0, 1, 3], [0, 1, 4], [0, 1, 5]])


@pytest.mark.parametrize("points, match", [
    ([[0, 0], [1, 0], [1, 1], [0, 0]], "points 0 and 3 are duplicates"),
    ([[0, 0], [1, 1], [2, 2], [3, 3]], "collinear"),
    ([[0, 0], [1, 1]], "at least 3 points"),
    ([[0, 0], [1, np.nan], [2, 0]], "non-finite"),
    ([[0, 0], [1, 0], [1, 1], [0, 1], [1e-15, 0]], "degenerate|nearly coincides"),
])
def test_triangle_grid_bad_points(points, match):
    with pytest.raises(InvalidGeometryError, match=match):
        triangle_grid(points)


def test_triangle_grid_duplicates_with_given_triangles():
    with pytest.raises(InvalidGeometryError, match="points 1 and 4 are duplicates"):
        triangle_grid([[0, 0], [1, 0], [1, 1], [0, 1], [1, 0]], [[0, 1, 2], [0, 2, 3],
                                                                  [2, 4, 3]])


# --------------------------------------------------------------------------- pebi
def test_pebi_chapter_example_5x5():
    sites = lattice(5, 0.1, seed=1)
    g = pebi(triangle_grid(sites))
    assert g.kind == "pebi"
    assert g.num_cells == 25
    np.testing.assert_array_equal(g.sites, sites)
    check_grid(g, hull_area(sites), pebi_grid=True)
    sin, drift, offset = orthogonality_and_bisector(g)
    assert sin < 1e-9 and drift < 1e-14 and offset < 1e-12


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_pebi_perturbed_lattice_10x10(seed):
    # The 5 x 5 example's perturbation of 0.4 spacings (0.1 at spacing 0.25).
    sites = lattice(10, 0.4 / 9, seed=seed)
    tri = triangle_grid(sites)
    g = pebi(tri)
    area = hull_area(sites)
    check_grid(g, area, pebi_grid=True)
    sin, drift, offset = orthogonality_and_bisector(g)
    assert sin < 1e-9 and drift < 1e-14 and offset < 1e-12
    # One PEBI face per triangle edge (none is degenerate here) plus two per boundary edge.
    nbe = int((tri.neighbors[:, 1] < 0).sum())
    assert g.num_faces == tri.num_faces + 2 * nbe
    assert np.isclose(g.geometry.cell_volumes.sum(), tri.geometry.cell_volumes.sum(),
                      rtol=1e-13)


def test_pebi_boundary_segment_is_the_triangle_face():
    sites = lattice(10, 0.4 / 9, seed=5)
    tri = triangle_grid(sites)
    g = pebi(tri)
    bnd = g.neighbors[:, 1] < 0
    seg = g.boundary_segment[bnd]
    assert np.all(g.boundary_segment[~bnd] == -1)
    assert np.all(tri.neighbors[seg, 1] < 0)
    # Each boundary face is half of its triangle face: it shares a node with it and its
    # other end is the midpoint; the face's cell is one of the edge's nodes.
    fn = g.face_nodes.indices.reshape(-1, 2)[bnd]
    tfn = tri.face_nodes.indices.reshape(-1, 2)[seg]
    ends = tri.nodes[tfn]
    mid = ends.mean(axis=1)
    both = g.nodes[fn]
    hits_mid = np.isclose(both, mid[:, None, :], atol=1e-14).all(axis=2).any(axis=1)
    assert np.all(hits_mid)
    assert np.all((g.neighbors[bnd, 0][:, None] == tfn).any(axis=1))
    # Both halves of every boundary edge are there.
    assert np.all(np.bincount(seg, minlength=tri.num_faces)[tri.neighbors[:, 1] < 0] == 2)


def test_pebi_cartesian_lattice_gives_squares():
    n = 7
    h = 1.0 / (n - 1)
    g = pebi(triangle_grid(lattice(n)))
    check_grid(g, 1.0, pebi_grid=True)
    vol = g.geometry.cell_volumes.reshape(n, n)
    counts = g.cell_faces.counts.reshape(n, n)
    assert np.all(counts[1:-1, 1:-1] == 4)
    np.testing.assert_allclose(vol[1:-1, 1:-1], h * h, rtol=1e-12)
    # Edge cells: half squares (the node splits the boundary side: 5 faces); corners:
    # quarter squares with 4 faces.
    np.testing.assert_allclose(vol[0, 1:-1], h * h / 2, rtol=1e-12)
    assert np.all(counts[0, 1:-1] == 5) and np.all(counts[1:-1, -1] == 5)
    np.testing.assert_allclose(vol[[0, 0, -1, -1], [0, -1, 0, -1]], h * h / 4, rtol=1e-12)
    assert np.all(counts[[0, 0, -1, -1], [0, -1, 0, -1]] == 4)
    # Every face is axis-parallel and no two nodes coincide.
    nrm = g.geometry.face_normals
    assert np.all(np.isclose(np.abs(nrm).max(axis=1), 1.0, atol=1e-12))
    assert g.info["merged_vertices"] > 0
    assert np.unique(np.round(g.nodes / (1e-9 * h)), axis=0).shape[0] == g.num_nodes


def test_pebi_map_coordinates_same_topology():
    sites = lattice(10, 0.4 / 9, seed=6)
    g = pebi(triangle_grid(sites))
    shifted = sites * 1e4 + 1e6
    gm = pebi(triangle_grid(shifted))
    np.testing.assert_array_equal(g.face_nodes.indices, gm.face_nodes.indices)
    np.testing.assert_array_equal(g.cell_faces.indices, gm.cell_faces.indices)
    np.testing.assert_array_equal(g.neighbors, gm.neighbors)
    np.testing.assert_array_equal(g.boundary_segment, gm.boundary_segment)
    np.testing.assert_allclose(gm.nodes, g.nodes * 1e4 + 1e6, rtol=0, atol=1e-6)
    check_grid(gm, hull_area(shifted), pebi_grid=True)
    # Round-off of coordinates near 1e6 is eps * 1e6 ~ 2e-10 m, on L ~ 1.4e4 m.
    sin, drift, offset = orthogonality_and_bisector(gm)
    assert sin < 1e-9 and drift < 1e-13 and offset < 1e-12


def test_pebi_map_coordinates_lattice():
    # Qhull may split the cocircular squares differently after the shift, but the merged
    # PEBI grid is unique.
    sites = lattice(8)
    g = pebi(triangle_grid(sites))
    gm = pebi(triangle_grid(sites * 1e4 + 1e6))
    assert topology_signature(g) == topology_signature(gm)
    np.testing.assert_allclose(gm.geometry.cell_volumes, 1e8 * g.geometry.cell_volumes,
                               rtol=1e-9)
    assert np.all(gm.cell_faces.counts.reshape(8, 8)[1:-1, 1:-1] == 4)


def test_pebi_of_any_triangle_grid():
    # Triangles given clockwise, shuffled, with the faces of each cell in arbitrary order.
    sites = lattice(6, 0.3 / 5, seed=5)
    ref = triangle_grid(sites)
    pref = pebi(ref)
    rng = np.random.default_rng(0)
    tris = ref.cell_nodes.indices.reshape(-1, 3)[:, ::-1]
    perm = rng.permutation(tris.shape[0])
    tri = triangle_grid(sites, tris[perm])
    cf = tri.cell_faces.indices.reshape(-1, 3)[:, [2, 0, 1]]
    shuffled = Grid(nodes=tri.nodes, face_nodes=tri.face_nodes,
                    cell_faces=type(tri.cell_faces)(tri.cell_faces.indptr, cf.ravel()),
                    neighbors=tri.neighbors)
    g = pebi(shuffled)
    check_grid(g, hull_area(sites), pebi_grid=True)
    np.testing.assert_allclose(g.geometry.cell_volumes, pref.geometry.cell_volumes,
                               rtol=1e-12)
    assert topology_signature(g) == topology_signature(pref)


def test_pebi_right_triangle_merges_circumcentre_with_midpoint():
    # The circumcentre of a right triangle is the midpoint of its hypotenuse.
    g = pebi(triangle_grid([[0, 0], [1, 0], [0, 1]]))
    check_grid(g, 0.5, pebi_grid=True)
    # 1 circumcentre + 3 edge midpoints + 3 corners, the circumcentre merged.
    assert g.info["merged_vertices"] == 1
    assert g.num_nodes == 1 + 3 + 3 - 1
    assert np.all(g.cell_faces.counts == [4, 3, 3])


def test_pebi_large_perturbed_lattice():
    sites = lattice(60, 0.2 / 59, seed=4, keep=2)
    g = pebi(triangle_grid(sites))
    check_grid(g, 1.0, pebi_grid=True)
    sin, drift, offset = orthogonality_and_bisector(g)
    assert sin < 1e-9 and drift < 1e-14 and offset < 1e-12


# --------------------------------------------------------------------------- pebi errors
def test_pebi_obtuse_boundary_triangle_raises():
    with pytest.raises(InvalidGeometryError,
                       match="circumcentre of triangle 0 lies outside the triangulated "
                             "domain.*use clipped_pebi_2d"):
        pebi(triangle_grid([[0, 0], [1, 0], [0.5, 0.1]]))
    with pytest.raises(InvalidGeometryError, match="lies outside the triangulated domain"):
        pebi(triangle_grid([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.05]]))


def test_pebi_chapter_example_can_fail_on_the_boundary():
    # The chapter warns: with a different random draw a boundary circumcentre leaves the
    # hull.
    with pytest.raises(InvalidGeometryError, match="lies outside the triangulated domain"):
        pebi(triangle_grid(lattice(5, 0.1, seed=0)))


def test_pebi_random_points_raise_not_crash():
    pts = np.random.default_rng(0).random((500, 2))
    with pytest.raises(InvalidGeometryError, match="use clipped_pebi_2d"):
        pebi(triangle_grid(pts))


def test_pebi_non_delaunay_raises():
    pts = [[0, 0], [1, 0], [0.8, 0.8], [0, 1]]
    with pytest.raises(InvalidGeometryError, match="not Delaunay"):
        pebi(triangle_grid(pts, [[0, 1, 3], [1, 2, 3]]))
    pebi(triangle_grid(pts, [[0, 1, 2], [0, 2, 3]]))  # the other diagonal is fine


@pytest.mark.parametrize("make, match", [
    (lambda: cartesian_grid_2d((2, 2), (1.0, 1.0)), "cell 0 has 4 faces"),
    (lambda: np.zeros((3, 2)), "expects a Grid"),
    (lambda: triangle_grid([[0, 0], [1, 0], [0, 1], [5, 5]], [[0, 1, 2]]),
     "node 3 .* is a vertex of no triangle"),
    (lambda: triangle_grid([[0, 0], [1, 0], [0, 1], [-1, 0], [0, -1]],
                           [[0, 1, 2], [0, 3, 4]]), "node 0 .* separate fans"),
])
def test_pebi_bad_input(make, match):
    with pytest.raises(InvalidGeometryError, match=match):
        pebi(make())


@pytest.mark.parametrize("kw", [{"merge_tol": -1.0}, {"delaunay_tol": np.nan},
                                {"merge_tol": 0.1}])
def test_pebi_bad_tolerances(kw):
    with pytest.raises(OptionError, match="must lie in"):
        pebi(triangle_grid(CHAPTER_SITES), **kw)


# --------------------------------------------------------------------------- properties
hypothesis = pytest.importorskip("hypothesis")
from hypothesis import given, settings
from hypothesis import strategies as st


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 80),
       shift=st.sampled_from([0.0, 1e6]), scale=st.sampled_from([1.0, 1e4]))
def test_property_random_points(seed, n, shift, scale):
    pts = np.random.default_rng(seed).random((n, 2)) * scale + shift
    try:
        tri = triangle_grid(pts)
    except InvalidGeometryError:
        return  # (nearly) collinear draws
    area = hull_area(pts)
    check_grid(tri, area, pebi_grid=False)
    try:
        g = pebi(tri)
    except InvalidGeometryError as exc:
        assert "use clipped_pebi_2d" in str(exc)
        return
    check_grid(g, area, pebi_grid=True)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 12),
       amplitude=st.floats(0.0, 0.2))
def test_property_perturbed_lattice(seed, n, amplitude):
    sites = lattice(n, amplitude / (n - 1), seed=seed)
    tri = triangle_grid(sites)
    area = hull_area(sites)
    try:
        g = pebi(tri)
    except InvalidGeometryError as exc:
        assert "use clipped_pebi_2d" in str(exc)
        return
    check_grid(g, area, pebi_grid=True)
    assert g.num_cells == n * n
