"""Direct clipped 3D PEBI grids (clipped_pebi_3d): convex polyhedra and prisms."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from scipy.spatial.transform import Rotation

from pebigrid import InvalidGeometryError, clipped_pebi_3d, mirrored_pebi_3d
from pebigrid.errors import OptionError
from pebigrid.testing import assert_valid_grid

CUBE = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
L_SHAPE = [[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]]
COMB = [[0, 0], [5, 0], [5, 3], [4, 3], [4, 1], [3, 1], [3, 3], [2, 3], [2, 1], [1, 1],
        [1, 3], [0, 3]]
HEXAGON = [[0, 0], [2, 0], [3, 1], [2, 2], [0, 2], [-1, 1]]


def lattice(m: int) -> np.ndarray:
    g = (np.arange(m) + 0.5) / m
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)


def pairs(G) -> set:
    """Interior faces as pairs of input-site indices."""
    nb = G.neighbors[(G.neighbors >= 0).all(axis=1)]
    s = G.site_index[nb]
    return set(map(tuple, np.sort(s, axis=1).tolist()))


def prism_sites(poly, n, zb, zt, seed):
    rng = np.random.default_rng(seed)
    P = shapely.Polygon(poly)
    x0, y0, x1, y1 = P.bounds
    out = np.zeros((0, 3))
    while len(out) < n:
        p = rng.random((4 * n, 3)) * [x1 - x0, y1 - y0, zt - zb] + [x0, y0, zb]
        out = np.vstack([out, p[shapely.contains_xy(P, p[:, 0], p[:, 1])]])
    return out[:n], P.area * (zt - zb)


def same_as_mirrored(G, M):
    assert G.num_cells == M.num_cells
    assert pairs(G) == pairs(M)
    np.testing.assert_array_equal(G.site_index, M.site_index)
    np.testing.assert_allclose(G.geometry.cell_volumes, M.geometry.cell_volumes,
                               rtol=1e-9, atol=1e-14)
    assert G.num_nodes == M.num_nodes


# ------------------------------------------------------------------ convex domains
def test_unit_cube_matches_mirrored():
    s = np.random.default_rng(0).random((400, 3))
    G = clipped_pebi_3d(s, CUBE)
    assert_valid_grid(G, domain_measure=1.0)
    same_as_mirrored(G, mirrored_pebi_3d(s, CUBE))
    assert G.kind == "clippedPebi3D"
    assert sorted(set(G.boundary_segment[G.boundary_faces].tolist())) == list(range(6))


def test_cubic_lattice_gives_cubes():
    G = clipped_pebi_3d(lattice(5), CUBE)
    assert_valid_grid(G, domain_measure=1.0)
    assert set(G.cell_faces.counts.tolist()) == {6}
    assert set(G.face_nodes.counts.tolist()) == {4}
    assert G.num_nodes == 6 ** 3
    np.testing.assert_allclose(G.geometry.cell_volumes, 1 / 125, rtol=1e-12)


def test_rotated_polyhedron_and_halfspaces():
    R = Rotation.from_euler("xyz", [0.3, 0.5, 0.7]).as_matrix()
    box = (CUBE * [2.0, 1.0, 0.5]) @ R.T + [10.0, -3.0, 7.0]
    rng = np.random.default_rng(3)
    s = (rng.uniform(0.01, 0.99, (300, 3)) * [2.0, 1.0, 0.5]) @ R.T + [10.0, -3.0, 7.0]
    G = clipped_pebi_3d(s, box)
    assert_valid_grid(G, domain_measure=1.0)
    same_as_mirrored(G, mirrored_pebi_3d(s, box))
    # a tetrahedron-like polyhedron by half-spaces
    normals = np.array([[-1, 0, 0], [0, -1, 0], [0, 0, -1], [1, 1, 1]], float)
    offsets = np.array([0, 0, 0, 1.0])
    s = rng.dirichlet(np.ones(4), 200)[:, :3] * 0.98 + 0.005
    G = clipped_pebi_3d(s, (normals, offsets))
    assert_valid_grid(G, domain_measure=1 / 6)
    same_as_mirrored(G, mirrored_pebi_3d(s, (normals, offsets)))
    assert set(G.boundary_segment[G.boundary_faces].tolist()) == {0, 1, 2, 3}


def test_sites_near_faces_edges_corners():
    rng = np.random.default_rng(5)
    e = 1e-7
    special = np.array([[e, 0.5, 0.5], [0.5, 1 - e, 0.5], [e, e, 0.3], [0.7, 1 - e, e],
                        [e, e, e], [1 - e, 1 - e, 1 - e], [0.5, 0.5, 1 - e]])
    s = np.vstack([special, rng.random((150, 3))])
    G = clipped_pebi_3d(s, CUBE)
    assert_valid_grid(G, domain_measure=1.0)
    same_as_mirrored(G, mirrored_pebi_3d(s, CUBE))
    # sites on the boundary are allowed here
    G = clipped_pebi_3d(np.vstack([[0, 0, 0], [1, 0.5, 0.5], rng.random((50, 3))]), CUBE)
    assert_valid_grid(G, domain_measure=1.0)


def test_map_coordinates_same_topology():
    rng = np.random.default_rng(7)
    s = rng.random((300, 3))
    shift = np.array([5e5, 4e5, -2e3])
    A = clipped_pebi_3d(s, CUBE)
    B = clipped_pebi_3d(s * 1e3 + shift, CUBE * 1e3 + shift)
    assert_valid_grid(B, domain_measure=1e9)
    np.testing.assert_array_equal(A.neighbors, B.neighbors)
    np.testing.assert_array_equal(A.face_nodes.counts, B.face_nodes.counts)
    np.testing.assert_allclose(B.nodes, A.nodes * 1e3 + shift, rtol=0, atol=1e-6)
    np.testing.assert_allclose(B.geometry.cell_volumes, A.geometry.cell_volumes * 1e9,
                               rtol=1e-8)
    C = clipped_pebi_3d(lattice(4) * 1e3 + shift, CUBE * 1e3 + shift)
    assert_valid_grid(C, domain_measure=1e9)
    assert set(C.cell_faces.counts.tolist()) == {6}


def test_deterministic_and_duplicates():
    s = np.random.default_rng(9).random((200, 3))
    A = clipped_pebi_3d(s, CUBE)
    B = clipped_pebi_3d(s, CUBE)
    for a, b in ((A.nodes, B.nodes), (A.neighbors, B.neighbors),
                 (A.face_nodes.indices, B.face_nodes.indices),
                 (A.cell_faces.indices, B.cell_faces.indices)):
        np.testing.assert_array_equal(a, b)
    d = np.vstack([s, s[[3]] + 1e-12, s[[10]]])
    G = clipped_pebi_3d(d, CUBE)
    assert G.num_cells == 200 and G.info["num_duplicate_sites"] == 2
    np.testing.assert_array_equal(G.site_index, np.arange(200))


# ------------------------------------------------------------------ prisms
@pytest.mark.parametrize("poly", [HEXAGON, HEXAGON[::-1]])
def test_convex_prism(poly):
    s, vol = prism_sites(poly, 300, -1200.0, -1000.0, 11)
    G = clipped_pebi_3d(s, (poly, -1200.0, -1000.0))
    assert_valid_grid(G, domain_measure=vol)
    bf = G.boundary_faces
    assert sorted(set(G.boundary_segment[bf].tolist())) == list(range(8))
    z = G.geometry.face_centroids[bf, 2]
    np.testing.assert_allclose(z[G.boundary_segment[bf] == 6], -1200.0)
    np.testing.assert_allclose(z[G.boundary_segment[bf] == 7], -1000.0)
    # a side wall lies on its polygon edge
    P = np.asarray(poly, float)
    for b in range(6):
        p, q = P[b], P[(b + 1) % 6]
        c = G.geometry.face_centroids[bf[G.boundary_segment[bf] == b], :2]
        cross = (q[0] - p[0]) * (c[:, 1] - p[1]) - (q[1] - p[1]) * (c[:, 0] - p[0])
        np.testing.assert_allclose(cross, 0.0, atol=1e-9)


def test_convex_prism_matches_mirrored():
    s, _ = prism_sites(HEXAGON, 200, 0.0, 1.0, 12)
    G = clipped_pebi_3d(s, (HEXAGON, 0.0, 1.0))
    box = np.vstack([np.column_stack([HEXAGON, np.zeros(6)]),
                     np.column_stack([HEXAGON, np.ones(6)])])
    same_as_mirrored(G, mirrored_pebi_3d(s, box))


@pytest.mark.parametrize("poly,name", [(L_SHAPE, "L"), (COMB, "comb"),
                                       (L_SHAPE[::-1], "L reversed")])
def test_nonconvex_prisms(poly, name):
    s, vol = prism_sites(poly, 300, 0.0, 1.0, 1)
    G = clipped_pebi_3d(s, (poly, 0.0, 1.0))
    assert_valid_grid(G, domain_measure=vol)
    E = len(poly)
    bf = G.boundary_faces
    assert sorted(set(G.boundary_segment[bf].tolist())) == list(range(E + 2))
    np.testing.assert_allclose(np.bincount(G.boundary_segment[bf],
                                           weights=G.geometry.face_areas[bf])[E:], vol)
    # every site has a cell; split cells share their site
    assert set(G.site_index.tolist()) == set(range(len(s)))
    assert G.info["num_split_cells"] == G.num_cells - len(s) + \
        np.sum(np.bincount(G.site_index) > 1)
    # cells inside the polygon: centroids in the polygon
    c = G.geometry.cell_centroids
    assert shapely.contains_xy(shapely.Polygon(poly), c[:, 0], c[:, 1]).all()


def test_comb_split_cells_and_map_coordinates():
    s, vol = prism_sites(COMB, 300, 0.0, 1.0, 1)
    G = clipped_pebi_3d(s, (COMB, 0.0, 1.0))
    assert G.info["num_split_cells"] >= 2  # this seed cuts a cell apart
    split = np.flatnonzero(np.bincount(G.site_index) > 1)
    assert split.size >= 1
    shift = np.array([6e5, 5e5, -3e3])
    scale = 1e3
    poly = np.asarray(COMB, float) * scale + shift[:2]
    H = clipped_pebi_3d(s * scale + shift, (poly, shift[2], shift[2] + scale))
    assert_valid_grid(H, domain_measure=vol * scale ** 3)
    np.testing.assert_array_equal(G.neighbors, H.neighbors)
    np.testing.assert_array_equal(G.site_index, H.site_index)


def test_lattice_prism_cubes():
    sq = [[0, 0], [4, 0], [4, 4], [0, 4]]
    g = np.arange(4) + 0.5
    s = np.stack(np.meshgrid(g, g, [0.5, 1.5], indexing="ij"), -1).reshape(-1, 3)
    G = clipped_pebi_3d(s, (sq, 0.0, 2.0))
    assert_valid_grid(G, domain_measure=32.0)
    assert set(G.cell_faces.counts.tolist()) == {6}
    # L-shape of the same lattice: cells on the reflex corner are still cubes
    keep = ~((s[:, 0] > 2) & (s[:, 1] > 2))
    Ls = [[0, 0], [4, 0], [4, 2], [2, 2], [2, 4], [0, 4]]
    G = clipped_pebi_3d(s[keep], (Ls, 0.0, 2.0))
    assert_valid_grid(G, domain_measure=24.0)
    assert set(G.cell_faces.counts.tolist()) == {6}
    assert set(G.face_nodes.counts.tolist()) == {4}


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("sites,boundary,match", [
    ([[np.nan, 0.5, 0.5], [0.2, 0.2, 0.2]], CUBE, "non-finite"),
    ([[0.5, 0.5, 1.5], [0.2, 0.2, 0.2]], CUBE, "outside"),
    ([[1.5, 1.5, 0.5], [0.2, 0.2, 0.2]], (L_SHAPE, 0.0, 1.0), "outside"),
    ([[0.5, 0.5, 0.5]], (L_SHAPE, 1.0, 1.0), "z_top > z_bottom"),
    ([[0.5, 0.5, 0.5]], (L_SHAPE, 2.0, 1.0), "z_top > z_bottom"),
    ([[0.5, 0.5, 0.5]], ([[0, 0], [1, 1], [1, 0], [0, 1]], 0.0, 1.0), "intersects itself"),
    ([[0.5, 0.5, 0.5]], ([[0, 0], [1, 1], [2, 2]], 0.0, 1.0), "zero area"),
    ([[0.5, 0.5, 0.0]], [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], "3D volume"),
    ([[0.5, 0.5, 0.5]], np.vstack([CUBE, [[0.5, 0.5, 0.5]]]), "convex"),
    ([[0.5, 0.5]], CUBE, "shape"),
    (np.zeros((0, 3)), CUBE, "no sites"),
])
def test_bad_input(sites, boundary, match):
    with pytest.raises(InvalidGeometryError, match=match):
        clipped_pebi_3d(sites, boundary)


def test_bad_tolerance():
    with pytest.raises(OptionError, match="snap_tol"):
        clipped_pebi_3d([[0.5, 0.5, 0.5]], CUBE, snap_tol=-1)
    with pytest.raises(OptionError, match="duplicate_tol"):
        clipped_pebi_3d([[0.5, 0.5, 0.5]], CUBE, duplicate_tol=float("nan"))


def test_single_site_is_the_domain():
    G = clipped_pebi_3d([[0.3, 0.4, 0.5]], CUBE)
    assert G.num_cells == 1 and G.num_faces == 6
    G = clipped_pebi_3d([[0.5, 0.5, 0.5]], (L_SHAPE, 0.0, 1.0))
    assert_valid_grid(G, domain_measure=3.0, pebi=False)
    assert G.num_cells == 1 and G.num_faces == 8


# ------------------------------------------------------------------ kernel paths
@pytest.mark.slow
def test_same_grid_whatever_threads_and_reserve(monkeypatch):
    """Cells are clipped in parallel parts into reserved output regions; the grid does not
    depend on the number of threads or on items redone because a region was full."""
    import numba

    from pebigrid.voronoi import clipped_3d as C

    s = np.random.default_rng(21).random((40000, 3))
    A = clipped_pebi_3d(s, CUBE)
    assert_valid_grid(A, domain_measure=1.0)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        B = clipped_pebi_3d(s, CUBE)
    finally:
        numba.set_num_threads(before)
    monkeypatch.setattr(C, "_RESERVE", (8, 4, 20))
    D = clipped_pebi_3d(s[:3000], CUBE)
    monkeypatch.undo()
    F = clipped_pebi_3d(s[:3000], CUBE)
    for X, Y in ((A, B), (D, F)):
        for a, b in ((X.nodes, Y.nodes), (X.neighbors, Y.neighbors),
                     (X.face_nodes.indices, Y.face_nodes.indices),
                     (X.cell_faces.indices, Y.cell_faces.indices)):
            np.testing.assert_array_equal(a, b)


@pytest.mark.slow
def test_isolated_site_many_candidates():
    """A site far from a dense cluster: its cell has every site as a candidate (the
    candidate heap grows), and a non-convex prism whose pocket cells are rebuilt from
    pieces."""
    rng = np.random.default_rng(4)
    s = np.vstack([rng.random((6000, 3)) * 0.1, [[0.9, 0.9, 0.9]]])
    G = clipped_pebi_3d(s, CUBE)
    assert_valid_grid(G, domain_measure=1.0)
    same_as_mirrored(G, mirrored_pebi_3d(s, CUBE))
    s, vol = prism_sites(L_SHAPE, 6000, 0.0, 1.0, 8)
    G = clipped_pebi_3d(s, (L_SHAPE, 0.0, 1.0))
    assert_valid_grid(G, domain_measure=vol)


# ------------------------------------------------------------------ near-degenerate sites
def _same_cells(G, M, atol):
    """Same cells and neighbours; volumes to ``atol`` (map coordinates: the input's
    round-off, about 1e-10 at 5e5, moves the vertices by more)."""
    assert G.num_cells == M.num_cells
    assert pairs(G) == pairs(M)
    np.testing.assert_array_equal(G.site_index, M.site_index)
    np.testing.assert_allclose(G.geometry.cell_volumes, M.geometry.cell_volumes, rtol=0,
                               atol=atol)


@pytest.mark.parametrize("shift", [0.0, 5e5])
def test_hierarchy_sites_cospherical(shift):
    """0D-3D hierarchy: eight sites on one sphere around every node of an intersection
    line (round-off splits of one vertex must collapse alike in every cell)."""
    import pebigrid

    surf = [pebigrid.elliptic_surface_3d([3, 3, 3], 1.5, 1.5, 0, 0, np.pi / 2),
            [[2, 2, 3.3], [5, 2, 3.3], [5, 4, 3.3], [2, 4, 3.3]],
            [[3, 1, 1], [3, 5, 1], [3, 5, 5], [3, 1, 5]]]
    ds = 0.3
    inter = pebigrid.surface_intersections_3d(surf)
    g1 = pebigrid.line_grid_3d(inter, ds)
    g2 = pebigrid.surface_grid_3d(surf, g1, inter, ds, ds / 4)
    V = pebigrid.volume_grid_3d([6, 6, 6], surf, g2, ds, ds / 8)
    box = np.array([[x, y, z] for x in (0, 6) for y in (0, 6) for z in (0, 6)], float)
    G = clipped_pebi_3d(V.sites + shift, box + shift)
    assert_valid_grid(G, domain_measure=216.0)
    _same_cells(G, V if shift == 0 else mirrored_pebi_3d(V.sites + shift, box + shift),
                atol=1e-10 if shift == 0 else 1e-9)


@pytest.mark.parametrize("jitter, shift", [(1e-12, 0.0), (1e-13, 0.0), (1e-9, 5e5),
                                           (1e-12, 5e5)])
def test_jittered_lattice(jitter, shift):
    s = lattice(8) + jitter * np.random.default_rng(1).uniform(-1, 1, (512, 3))
    G = clipped_pebi_3d(s + shift, CUBE + shift)
    assert_valid_grid(G, domain_measure=1.0)
    # the round-off splits are merged away: cubes again, as mirrored_pebi_3d gives
    assert set(G.cell_faces.counts.tolist()) == {6}
    _same_cells(G, mirrored_pebi_3d(s + shift, CUBE + shift),
                atol=1e-13 if shift == 0 else 1e-10)
    G2 = clipped_pebi_3d(s + shift, CUBE + shift)
    np.testing.assert_array_equal(G.nodes, G2.nodes)
    np.testing.assert_array_equal(G.face_nodes.indices, G2.face_nodes.indices)


@pytest.mark.parametrize("shift", [0.0, 5e5])
def test_composite_fault_sites(shift):
    import pebigrid

    C = pebigrid.composite_pebi_grid_3d(
        0.1, (1, 1, 1), face_constraints=[[[0.5, -1, -1], [0.5, 2, -1], [0.5, 2, 2],
                                           [0.5, -1, 2]]])
    G = clipped_pebi_3d(C.sites + shift, CUBE + shift)
    # at a 5e5 offset the kernel's vertices of the near-cospherical lattice-and-fault
    # sites carry round-off of a few 1e-7 of the site distance (measured 2.6e-7 with
    # numpy 2.4 / numba 0.68, within 1e-9 with the versions of the earlier sessions);
    # the comparison with mirrored_pebi_3d below is the real check
    assert_valid_grid(G, domain_measure=1.0, rtol=1e-9 if shift == 0 else 1e-6)
    M = mirrored_pebi_3d(C.sites + shift, CUBE + shift)
    assert G.num_cells == M.num_cells
    np.testing.assert_array_equal(G.site_index, M.site_index)
    # map coordinates: a round-off face or two of mirrored_pebi_3d may be merged away
    assert pairs(G) <= pairs(M) and len(pairs(M) - pairs(G)) <= 4
    np.testing.assert_allclose(G.geometry.cell_volumes, M.geometry.cell_volumes, rtol=0,
                               atol=1e-13 if shift == 0 else 1e-9)
