"""3D Voronoi grids of convex polyhedra (mirrored_pebi_3d) and from scipy (voronoi_to_grid_3d)."""

from __future__ import annotations

import types

import numpy as np
import pytest
from scipy.spatial import ConvexHull, Voronoi
from scipy.spatial.transform import Rotation

import pebigrid
from pebigrid import InvalidGeometryError, mirrored_pebi_3d, voronoi_to_grid_3d
from pebigrid.errors import OptionError
from pebigrid.geometry.polyhedra import as_convex_polyhedron
from pebigrid.checks.metrics import duplicate_nodes, quality, tpfa_linear_pressure_error
from pebigrid.testing import assert_valid_grid

CUBE = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
ROT = Rotation.from_euler("xyz", [0.3, 0.5, 0.7]).as_matrix()


def lattice(m: int) -> np.ndarray:
    g = (np.arange(m) + 0.5) / m
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)


def inside(poly, n, rng, margin=1e-3):
    P = as_convex_polyhedron(poly)
    lo, hi = P.vertices.min(axis=0), P.vertices.max(axis=0)
    out = np.zeros((0, 3))
    while len(out) < n:
        x = lo + (hi - lo) * rng.random((4 * n, 3))
        ok = (P.signed_distances(x - P.centre) < -margin * P.diameter).all(axis=1)
        out = np.vstack([out, x[ok]])
    return out[:n], P


# ------------------------------------------------------------------ geometric invariants
def check_faces(G, rtol=1e-10):
    """Every face planar, its nodes cyclically ordered (a convex polygon turning
    counter-clockwise about its normal), every node on at least three faces."""
    fn = G.face_nodes
    geo = G.geometry
    L = float(np.linalg.norm(np.ptp(G.nodes, axis=0)))
    f = fn.row_of_entry
    x = G.nodes[fn.indices] - geo.face_centroids[f]
    off = np.abs(np.einsum("ij,ij->i", x, geo.face_normals[f]))
    assert off.max() <= rtol * L
    nxt = np.arange(fn.indices.size) + 1
    nxt[fn.indptr[1:] - 1] = fn.indptr[:-1]
    turn = np.einsum("ij,ij->i", np.cross(x, x[nxt]), geo.face_normals[f])
    assert turn.min() > 0
    assert np.bincount(fn.indices, minlength=G.num_nodes).min() >= 3


def check_boundary_planes(G):
    planes = G.info["boundary_planes"]
    L = G.info["length_scale"]
    b = G.boundary_faces
    assert np.all(G.neighbors[b, 1] == -1)
    seg = G.boundary_segment
    assert np.all(seg[b] >= 0) and np.all(np.delete(seg, b) == -1)
    fn = G.face_nodes
    per_node_face = fn.row_of_entry
    on_b = np.isin(per_node_face, b)
    p = planes[seg[per_node_face[on_b]]]
    dist = np.abs(np.einsum("ij,ij->i", G.nodes[fn.indices[on_b]], p[:, :3]) - p[:, 3])
    assert dist.max() <= 1e-11 * L
    # boundary normals are the planes' outward normals
    n = G.geometry.face_normals[b]
    assert np.allclose(n, planes[seg[b], :3], atol=1e-9)


# ------------------------------------------------------------------ the unit cube
def test_random_sites_in_the_unit_cube():
    rng = np.random.default_rng(0)
    sites = rng.random((400, 3))
    G = mirrored_pebi_3d(sites, CUBE)
    assert G.num_cells == 400 and G.dim == 3 and G.kind == "mirroredPebi3D"
    assert np.array_equal(G.sites, sites) and np.array_equal(G.site_index, np.arange(400))
    assert_valid_grid(G, domain_measure=1.0)
    assert abs(G.geometry.cell_volumes.sum() - 1.0) < 1e-13
    check_faces(G)
    check_boundary_planes(G)
    assert sorted(set(G.boundary_segment[G.boundary_faces].tolist())) == [0, 1, 2, 3, 4, 5]
    assert tpfa_linear_pressure_error(G) < 1e-12
    assert G.info["num_foreign_mirror_faces"] == 0
    # the cells are the cells of scipy's Voronoi diagram wherever that one is bounded
    # and inside the cube
    interior = np.flatnonzero(~np.isin(np.arange(400), G.neighbors[G.boundary_faces, 0]))
    vor = Voronoi(sites)
    for i in interior[:40]:
        region = vor.regions[vor.point_region[i]]
        if -1 in region or np.any((vor.vertices[region] < 0) | (vor.vertices[region] > 1)):
            continue
        vol = ConvexHull(vor.vertices[region]).volume
        assert abs(G.geometry.cell_volumes[i] - vol) < 1e-12


def test_cubic_lattice_gives_exact_cubes():
    m = 5
    G = mirrored_pebi_3d(lattice(m), CUBE)
    assert G.num_cells == m**3
    assert np.all(G.cell_faces.counts == 6)  # coplanar pieces merged, diagonal faces gone
    assert np.all(G.face_nodes.counts == 4)
    assert G.num_nodes == (m + 1) ** 3
    assert G.num_faces == 3 * m * m * (m + 1)
    assert np.allclose(G.geometry.cell_volumes, 1.0 / m**3, rtol=1e-13, atol=0)
    assert np.allclose(G.geometry.face_areas, 1.0 / m**2, rtol=1e-12, atol=0)
    grid_lines = np.round(G.nodes * m)
    assert np.abs(G.nodes * m - grid_lines).max() < 1e-12
    assert_valid_grid(G, domain_measure=1.0)
    check_faces(G)
    check_boundary_planes(G)
    assert quality(G).tpfa_centroid_error < 1e-13  # centroids are the sites


def test_lattice_in_map_coordinates_keeps_its_topology():
    m = 4
    unit = mirrored_pebi_3d(lattice(m), CUBE)
    shift, scale = np.array([5e5, 6e6, -2e3]), 1e3
    G = mirrored_pebi_3d(lattice(m) * scale + shift, CUBE * scale + shift)
    assert np.array_equal(G.neighbors, unit.neighbors)
    assert np.array_equal(G.face_nodes.counts, unit.face_nodes.counts)
    assert np.all(G.cell_faces.counts == 6) and G.num_nodes == unit.num_nodes
    assert_valid_grid(G, domain_measure=scale**3)
    assert np.allclose(G.geometry.cell_volumes, scale**3 / m**3, rtol=1e-10)


def test_random_sites_in_map_coordinates_same_topology():
    rng = np.random.default_rng(1)
    sites = rng.random((300, 3))
    shift, scale = 5e5, 1e3
    a = mirrored_pebi_3d(sites, CUBE)
    b = mirrored_pebi_3d(sites * scale + shift, CUBE * scale + shift)
    assert np.array_equal(a.neighbors, b.neighbors)
    assert np.array_equal(a.boundary_segment, b.boundary_segment)
    assert np.array_equal(a.face_nodes.counts, b.face_nodes.counts)
    assert np.array_equal(a.cell_faces.indices, b.cell_faces.indices)
    ga, gb = a.geometry, b.geometry
    assert np.allclose(gb.cell_volumes / scale**3, ga.cell_volumes, rtol=1e-9, atol=0)
    assert np.allclose((gb.face_centroids - shift) / scale, ga.face_centroids, atol=1e-11)
    assert_valid_grid(b, domain_measure=scale**3)
    check_faces(b)
    check_boundary_planes(b)
    assert tpfa_linear_pressure_error(b) < 1e-10


# ------------------------------------------------------------------ other convex domains
def test_rotated_box_with_rotated_lattice():
    box = (CUBE * [2.0, 1.0, 1.5] - [1.0, 0.5, 0.75]) @ ROT.T + [10.0, -3.0, 7.0]
    g = [(np.arange(k) + 0.5) / k * s - s / 2 for k, s in ((6, 2.0), (3, 1.0), (4, 1.5))]
    lat = np.stack(np.meshgrid(*g, indexing="ij"), -1).reshape(-1, 3) @ ROT.T + [10, -3, 7]
    G = mirrored_pebi_3d(lat, box)
    assert np.all(G.cell_faces.counts == 6) and np.all(G.face_nodes.counts == 4)
    assert np.allclose(G.geometry.cell_volumes, 3.0 / lat.shape[0], rtol=1e-12)
    assert_valid_grid(G, domain_measure=3.0)
    check_faces(G)
    check_boundary_planes(G)


@pytest.mark.parametrize("shape", ["tetrahedron", "hull", "halfspaces"])
def test_random_sites_in_non_axis_aligned_polyhedra(shape):
    rng = np.random.default_rng(2)
    if shape == "tetrahedron":
        poly = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) @ ROT.T
    elif shape == "hull":
        pts = rng.standard_normal((40, 3))
        poly = pts[ConvexHull(pts).vertices]
    else:  # the unit cube cut by x + y + z <= 1.5, and a redundant half-space
        n = np.vstack([-np.eye(3), np.eye(3)[:2], [[0, 0, 1]], [[0, 0, 1]], [[1, 1, 1]]])
        poly = (n, np.r_[0, 0, 0, 1, 1, 3.0, 1, 1.5])
    sites, P = inside(poly, 250, rng)
    G = mirrored_pebi_3d(sites, poly)
    assert G.num_cells == 250
    assert_valid_grid(G, domain_measure=P.volume)
    check_faces(G)
    check_boundary_planes(G)
    assert tpfa_linear_pressure_error(G) < 1e-11
    labels = set(G.boundary_segment[G.boundary_faces].tolist())
    if shape == "halfspaces":
        assert labels == {0, 1, 2, 3, 4, 6, 7}  # the user's numbering, 5 is redundant
        assert P.plane_index.tolist() == [0, 1, 2, 3, 4, 6, 7]
        assert np.isnan(G.info["boundary_planes"][5]).all()
    else:
        assert labels == set(range(P.num_planes))


def test_sites_very_near_the_boundary():
    rng = np.random.default_rng(3)
    for d in (1e-5, 1e-8):
        sites = rng.random((300, 3))
        k = rng.integers(0, 3, 15)
        sites[np.arange(15), k] = np.where(rng.random(15) < 0.5, d, 1 - d)
        sites[15:20, :2] = d  # near an edge of the cube
        G = mirrored_pebi_3d(sites, CUBE)
        assert_valid_grid(G, domain_measure=1.0)
        check_boundary_planes(G)
        assert G.info["num_foreign_mirror_faces"] == 0


def test_missing_mirrors_are_found_by_the_cell_check(monkeypatch):
    """With no mirror chosen up front, checking every cell adds exactly what is needed."""
    import pebigrid.voronoi.mirrored_3d as M

    sites = np.random.default_rng(10).random((300, 3))
    ref = mirrored_pebi_3d(sites, CUBE)
    monkeypatch.setattr(M, "_REACH", 0.0)
    G = mirrored_pebi_3d(sites, CUBE)
    assert G.info["num_delaunay_passes"] >= 2 and ref.info["num_delaunay_passes"] == 1
    assert_valid_grid(G, domain_measure=1.0)
    assert np.array_equal(G.neighbors, ref.neighbors)
    assert np.allclose(G.geometry.cell_volumes, ref.geometry.cell_volumes, rtol=1e-12)


@pytest.mark.parametrize("n", [1, 2, 5])
def test_very_few_sites(n):
    sites = np.random.default_rng(4).random((n, 3)) * 0.8 + 0.1
    G = mirrored_pebi_3d(sites, CUBE)
    assert G.num_cells == n
    assert_valid_grid(G, domain_measure=1.0)
    if n == 1:
        assert G.num_faces == 6 and G.num_nodes == 8


def test_neighbouring_cells_share_their_nodes():
    G = mirrored_pebi_3d(np.random.default_rng(5).random((200, 3)), CUBE)
    assert duplicate_nodes(G).shape == (0, 2)
    # every interior face is one face of both cells; its nodes are nodes of both cells
    cn = G.cell_nodes
    f = np.flatnonzero(G.neighbors[:, 1] >= 0)
    for face in f[:50]:
        nodes = set(G.face_nodes.row(face).tolist())
        a, b = G.neighbors[face]
        assert nodes <= set(cn.row(a).tolist()) and nodes <= set(cn.row(b).tolist())


def test_deterministic():
    sites = np.random.default_rng(6).random((300, 3))
    a = mirrored_pebi_3d(sites, CUBE)
    b = mirrored_pebi_3d(sites.copy(), CUBE.copy())
    for name in ("nodes", "neighbors", "boundary_segment"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert np.array_equal(a.face_nodes.indices, b.face_nodes.indices)
    assert np.array_equal(a.cell_faces.indices, b.cell_faces.indices)


def test_boundary_plane_numbering_follows_the_axes():
    G = mirrored_pebi_3d(lattice(3), CUBE)
    planes = G.info["boundary_planes"]
    assert planes.tolist() == [[-1, 0, 0, 0], [1, 0, 0, 1], [0, -1, 0, 0], [0, 1, 0, 1],
                               [0, 0, -1, 0], [0, 0, 1, 1]]
    c = G.geometry.face_centroids[G.boundary_faces]
    seg = G.boundary_segment[G.boundary_faces]
    assert np.all(np.abs(c[seg == 0, 0]) < 1e-15) and np.all(np.abs(c[seg == 5, 2] - 1) < 1e-15)


# ------------------------------------------------------------------ bad input
def test_site_outside_is_an_error():
    sites = np.random.default_rng(7).random((20, 3))
    sites[3] = [0.5, 1.2, 0.5]
    with pytest.raises(InvalidGeometryError, match=r"outside the domain.*site 3.*plane 3"):
        mirrored_pebi_3d(sites, CUBE)
    sites[3] = [0.5, 1.0, 0.5]
    with pytest.raises(InvalidGeometryError, match="on the domain's boundary"):
        mirrored_pebi_3d(sites, CUBE)
    with pytest.raises(ValueError):  # a PebigridError is a ValueError
        mirrored_pebi_3d(sites, CUBE)


def test_duplicate_sites_are_merged():
    sites = np.random.default_rng(8).random((30, 3))
    sites = np.vstack([sites, sites[4] + 1e-12])
    G = mirrored_pebi_3d(sites, CUBE)
    assert G.num_cells == 30 and G.info["num_duplicate_sites"] == 1
    assert np.array_equal(G.site_index, np.arange(30))
    assert_valid_grid(G, domain_measure=1.0)


@pytest.mark.parametrize("boundary, match", [
    (np.vstack([CUBE, [[0.5, 0.5, 0.5]]]), "inside the convex hull"),
    (CUBE[:4] * [1, 1, 0], "do not span a 3D volume"),
    (np.where(CUBE == 1, np.nan, CUBE), "non-finite"),
    ((np.vstack([np.eye(3), -np.eye(3)[:2]]), [1, 1, 1, 0, 0]), "finite domain"),
    ((np.vstack([np.eye(3), -np.eye(3)]), [1, 1, 1, -2, 0, 0]), "no common interior"),
])
def test_bad_boundaries(boundary, match):
    with pytest.raises(InvalidGeometryError, match=match):
        mirrored_pebi_3d([[0.5, 0.5, 0.5]], boundary)


def test_bad_sites():
    with pytest.raises(InvalidGeometryError, match="shape"):
        mirrored_pebi_3d(np.zeros((4, 2)), CUBE)
    with pytest.raises(InvalidGeometryError, match="non-finite"):
        mirrored_pebi_3d([[0.5, np.nan, 0.5]], CUBE)
    with pytest.raises(OptionError, match="snap_tol"):
        mirrored_pebi_3d([[0.5, 0.5, 0.5]], CUBE, snap_tol=-1)


# ------------------------------------------------------------------ voronoi_to_grid_3d
def test_voronoi_to_grid_3d_of_a_lattice():
    vor = Voronoi(lattice(4))
    G = voronoi_to_grid_3d(vor)
    assert G.num_cells == 8 and np.all(G.cell_faces.counts == 6)
    assert np.allclose(G.geometry.cell_volumes, 1 / 64)
    assert_valid_grid(G, domain_measure=0.125)
    check_faces(G)
    # num_sites: only the first points get cells
    H = voronoi_to_grid_3d(vor, num_sites=22)
    assert H.site_index.tolist() == [21]


def test_voronoi_to_grid_3d_random_and_mirrored_agree():
    rng = np.random.default_rng(9)
    sites = rng.random((150, 3))
    mirrors = [sites * np.where(np.arange(3) == k, -1, 1) + np.where(np.arange(3) == k, 2 * s, 0)
               for k in range(3) for s in (0, 1)]
    vor = Voronoi(np.vstack([sites, *mirrors]) - 0.5)
    G = voronoi_to_grid_3d(vor, num_sites=150)
    H = mirrored_pebi_3d(sites, CUBE)
    assert G.num_cells == 150
    assert_valid_grid(G, domain_measure=1.0)
    check_faces(G)
    assert np.allclose(G.geometry.cell_volumes, H.geometry.cell_volumes, rtol=1e-10, atol=0)
    assert np.array_equal(np.sort(G.neighbors[:, 0]), np.sort(H.neighbors[:, 0]))


def test_voronoi_to_grid_3d_merges_split_ridges():
    """Qhull may split the bisector facet of two cospherical sites into several ridges."""
    vor = Voronoi(lattice(4))
    rv = [list(r) for r in vor.ridge_vertices]
    rp = vor.ridge_points.tolist()
    k = next(i for i, r in enumerate(rv) if -1 not in r and len(r) == 4)
    a, b, c, d = rv[k]
    rv[k] = [a, b, c]
    rv.append([a, c, d])
    rp.append(rp[k])
    fake = types.SimpleNamespace(points=vor.points, vertices=vor.vertices,
                                 ridge_points=np.array(rp), ridge_vertices=rv)
    G = voronoi_to_grid_3d(fake)
    assert G.info["num_split_ridges"] == 2
    assert np.all(G.cell_faces.counts == 6) and np.all(G.face_nodes.counts == 4)
    assert_valid_grid(G, domain_measure=0.125)


def test_voronoi_to_grid_3d_bad_input():
    with pytest.raises(InvalidGeometryError, match="3D"):
        voronoi_to_grid_3d(Voronoi(np.random.default_rng(0).random((10, 2))))
    with pytest.raises(OptionError, match="num_sites"):
        voronoi_to_grid_3d(Voronoi(lattice(3)), num_sites=0)
    with pytest.raises(InvalidGeometryError, match="no bounded"):
        voronoi_to_grid_3d(Voronoi(lattice(2)))


def test_public_names():
    assert pebigrid.mirrored_pebi_3d is mirrored_pebi_3d
    assert "voronoi_to_grid_3d" in pebigrid.__all__ and "cpg_3d" in pebigrid.__all__
