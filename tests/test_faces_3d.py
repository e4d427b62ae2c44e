"""Fault surfaces in 3D: surface_sites_3d and composite_pebi_grid_3d(face_constraints=...)."""

import numpy as np
import pytest
import shapely

from pebigrid import composite_pebi_grid_3d, surface_sites_3d
from pebigrid.errors import ConstraintConflictError, InvalidGeometryError, PebigridError
from pebigrid.sites.face_sites_3d import surface_conflict_removal_3d
from pebigrid.testing import assert_valid_grid

H = 0.1
_C = 1 / np.tan(np.pi / 3)
PLANAR = {
    # vertical fault through the whole box
    "vertical": [[0.5, -1, -1], [0.5, 2, -1], [0.5, 2, 2], [0.5, -1, 2]],
    # vertical fault ending inside the box (a rim to trace)
    "inner": [[0.5, 0.2, 0.2], [0.5, 0.8, 0.25], [0.5, 0.75, 0.8], [0.5, 0.2, 0.7]],
    # fault dipping at 60 degrees, through top and bottom
    "dipping": [[0.3 - _C, -1, -1], [0.3 - _C, 2, -1], [0.3 + 2 * _C, 2, 2],
                [0.3 + 2 * _C, -1, 2]],
    # dipping fault ending inside the box
    "dipping_inner": [[0.3, 0.15, 0.1], [0.3, 0.85, 0.1], [0.3 + 0.8 * _C, 0.85, 0.9],
                      [0.3 + 0.8 * _C, 0.15, 0.9]],
}


def _plane(poly):
    p = np.asarray(poly, float)
    c = p.mean(axis=0)
    n = np.linalg.svd(p - c)[2][2]
    e1 = np.cross(n, [0, 0, 1.0])
    e1 /= np.linalg.norm(e1)
    return c, e1, np.cross(n, e1), n


def _box_polygon(poly, lo, hi):
    """The polygon clipped to the box, in its plane coordinates."""
    c, e1, e2, n = _plane(poly)
    q = np.asarray(poly, float) - c
    P = shapely.Polygon(np.column_stack([q @ e1, q @ e2]))
    # the plane's section of the box (dense sampling of the box edges is enough here)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    sd = (corners - c) @ n
    pts = []
    for a in range(8):
        for b in range(a + 1, 8):
            if bin(a ^ b).count("1") == 1 and sd[a] * sd[b] < 0:
                t = sd[a] / (sd[a] - sd[b])
                pts.append(corners[a] + t * (corners[b] - corners[a]))
    pts = np.asarray(pts) - c
    sec = shapely.MultiPoint(np.column_stack([pts @ e1, pts @ e2])).convex_hull
    return P.intersection(sec), (c, e1, e2, n)


def _conformity(G, poly, origin=np.zeros(3), size=np.ones(3)):
    target, (c, e1, e2, n) = _box_polygon(poly, origin, origin + size)
    f = np.flatnonzero(G.face_constraint == 0)
    fn = G.face_nodes
    off, polys = 0.0, []
    for i in f:
        x = G.nodes[fn.indices[fn.indptr[i]:fn.indptr[i + 1]]] - c
        off = max(off, float(np.abs(x @ n).max()))
        polys.append(shapely.Polygon(np.column_stack([x @ e1, x @ e2])))
    union = shapely.union_all(polys)
    cover = union.intersection(target).area / target.area
    over = union.difference(target).area / target.area
    area = G.geometry.face_areas[f].sum() / target.area
    return off / np.linalg.norm(size), cover, over, area


@pytest.mark.parametrize("name", list(PLANAR))
def test_planar_fault_conformity(name):
    G = composite_pebi_grid_3d(H, (1, 1, 1), face_constraints=[PLANAR[name]])
    assert_valid_grid(G, domain_measure=1.0)
    off, cover, over, area = _conformity(G, PLANAR[name])
    assert off <= 1e-9
    assert cover >= 0.98
    assert over <= 0.05
    # the labelled areas from the grid geometry agree (faces do not overlap)
    assert area == pytest.approx(cover + over, rel=1e-9)
    # every surface triangle is a face, and the faces are the triangles
    P, T, _ = G.info["fault_triangles"]
    tri_area = 0.5 * np.linalg.norm(np.cross(P[T[:, 1]] - P[T[:, 0]],
                                             P[T[:, 2]] - P[T[:, 0]]), axis=1)
    np.testing.assert_allclose(G.geometry.face_areas[G.info["fault_faces"]], tri_area,
                               rtol=1e-8)


def test_fault_through_box_is_exact():
    G = composite_pebi_grid_3d(H, (1, 1, 1), face_constraints=[PLANAR["vertical"]])
    assert G.geometry.face_areas[G.face_constraint == 0].sum() == pytest.approx(1.0, abs=1e-12)
    G = composite_pebi_grid_3d(H, (1, 1, 1), face_constraints=[PLANAR["dipping"]])
    assert G.geometry.face_areas[G.face_constraint == 0].sum() == pytest.approx(
        1 / np.sin(np.pi / 3), abs=1e-12)


def _cylinder_patch(radius=0.8, h=H):
    """A curved fault: part of a cylinder with axis along y, inside the unit box."""
    nth = 9
    th = np.linspace(-0.55, 0.55, nth)
    ny = int(round(0.8 / h)) + 1
    ys = np.linspace(0.1, 0.9, ny)
    pts, idx = [], {}
    for j, y in enumerate(ys):
        shift = 0.5 * (th[1] - th[0]) * (j % 2)
        for i, t in enumerate(th + shift if j % 2 else th):
            if j % 2 and i == nth - 1:
                continue
            idx[j, i] = len(pts)
            pts.append([1.2 - radius * np.cos(t), y, 0.5 + radius * np.sin(t)])
    pts = np.asarray(pts)
    # triangulate in (theta, y) parameter space
    from scipy.spatial import Delaunay
    uv = np.column_stack([np.arcsin((pts[:, 2] - 0.5) / radius) * radius, pts[:, 1]])
    tri = Delaunay(uv).simplices
    a, b, c = uv[tri[:, 0]], uv[tri[:, 1]], uv[tri[:, 2]]
    area = 0.5 * np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    return pts, tri[area > 1e-6]


def test_curved_surface_sheet():
    pts, tri = _cylinder_patch()
    G = composite_pebi_grid_3d(H, (1, 1, 1), face_constraints=[(pts, tri)])
    assert_valid_grid(G, domain_measure=1.0)
    f = np.flatnonzero(G.face_constraint == 0)
    tri_area = 0.5 * np.linalg.norm(np.cross(pts[tri[:, 1]] - pts[tri[:, 0]],
                                             pts[tri[:, 2]] - pts[tri[:, 0]]), axis=1)
    # coverage: the labelled faces are the triangles (100%)
    assert G.geometry.face_areas[f].sum() / tri_area.sum() >= 0.99
    # within 5% of the local cell size of the input surface: on the triangles' planes
    fn = G.face_nodes
    P, T, _ = G.info["fault_triangles"]
    nrm = np.cross(P[T[:, 1]] - P[T[:, 0]], P[T[:, 2]] - P[T[:, 0]])
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    for t, face in enumerate(G.info["fault_faces"]):
        x = G.nodes[fn.indices[fn.indptr[face]:fn.indptr[face + 1]]]
        assert np.abs((x - P[T[t, 0]]) @ nrm[t]).max() <= 0.05 * H
        # and the distance to the true cylinder is small too
        r = np.hypot(x[:, 0] - 1.2, x[:, 2] - 0.5)
        assert np.abs(r - 0.8).max() <= 0.05 * H
    # connected sheet: faces sharing an edge (two nodes)
    edges = {}
    for i in f:
        nodes = fn.indices[fn.indptr[i]:fn.indptr[i + 1]]
        for a, b in zip(nodes, np.roll(nodes, -1)):
            edges.setdefault((min(a, b), max(a, b)), []).append(i)
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    pos = {x: k for k, x in enumerate(f)}
    r, c = [], []
    for lst in edges.values():
        for a in lst[1:]:
            r.append(pos[lst[0]])
            c.append(pos[a])
    A = coo_matrix((np.ones(len(r)), (r, c)), shape=(f.size, f.size))
    assert connected_components(A, directed=False)[0] == 1


def test_well_crossing_fault():
    well = [[0.1, 0.45, 0.55], [0.9, 0.45, 0.55]]
    G = composite_pebi_grid_3d(H, (1, 1, 1), face_constraints=[PLANAR["vertical"]],
                               cell_constraints=[well])
    assert_valid_grid(G, domain_measure=1.0)
    wc = np.flatnonzero(G.cell_constraint == 0)
    x = G.geometry.cell_centroids[wc, 0]
    assert (x < 0.5).sum() >= 3 and (x > 0.5).sum() >= 3
    assert G.geometry.face_areas[G.face_constraint == 0].sum() == pytest.approx(1.0, abs=1e-12)
    assert G.info["num_well_sites_removed"] >= 1


def test_map_coordinates_same_topology():
    o = np.array([5e5, 5e5, 5e5])
    poly = np.asarray(PLANAR["dipping_inner"])
    G0 = composite_pebi_grid_3d(H, (1, 1, 1), face_constraints=[poly])
    G1 = composite_pebi_grid_3d(H, (1, 1, 1), face_constraints=[poly + o], origin=o)
    assert G0.num_cells == G1.num_cells
    # same topology up to round-off slivers: the shifted build may split a near-degenerate
    # Voronoi vertex (mirrored_pebi_3d snaps at 64 ulp of the coordinates) into faces of
    # area ~1e-18; count the faces that are not slivers
    big0 = G0.geometry.face_areas > 1e-12 * H ** 2
    big1 = G1.geometry.face_areas > 1e-12 * H ** 2
    assert big0.sum() == big1.sum()
    a0 = np.sort(G0.geometry.face_areas[G0.face_constraint == 0])
    a1 = np.sort(G1.geometry.face_areas[G1.face_constraint == 0])
    np.testing.assert_allclose(a0, a1, rtol=1e-6)
    assert_valid_grid(G1, domain_measure=1.0)
    off, cover, over, _ = _conformity(G1, poly + o, origin=o)
    assert off <= 1e-9 and cover >= 0.98 and over <= 0.05


def test_deterministic():
    a = composite_pebi_grid_3d(H, (1, 1, 1), face_constraints=[PLANAR["inner"]])
    b = composite_pebi_grid_3d(H, (1, 1, 1), face_constraints=[PLANAR["inner"]])
    np.testing.assert_array_equal(a.nodes, b.nodes)
    np.testing.assert_array_equal(a.face_constraint, b.face_constraint)


def test_two_parallel_faults():
    f1 = [[0.3, -1, -1], [0.3, 2, -1], [0.3, 2, 2], [0.3, -1, 2]]
    f2 = [[0.7, 0.2, 0.2], [0.7, 0.8, 0.2], [0.7, 0.8, 0.8], [0.7, 0.2, 0.8]]
    G = composite_pebi_grid_3d(H, (1, 1, 1), face_constraints=[f1, f2])
    assert_valid_grid(G, domain_measure=1.0)
    a = G.geometry.face_areas
    assert a[G.face_constraint == 0].sum() == pytest.approx(1.0, abs=1e-12)
    assert a[G.face_constraint == 1].sum() == pytest.approx(0.36, abs=1e-12)


def test_intersecting_faults_raise():
    f1 = [[0.5, -1, -1], [0.5, 2, -1], [0.5, 2, 2], [0.5, -1, 2]]
    f2 = [[-1, 0.5, -1], [2, 0.5, -1], [2, 0.5, 2], [-1, 0.5, 2]]
    with pytest.raises(ConstraintConflictError, match="not supported"):
        composite_pebi_grid_3d(H, (1, 1, 1), face_constraints=[f1, f2])


def test_surface_sites_pairs_mirror():
    F = surface_sites_3d([PLANAR["vertical"]], 0.25, bbox=([0, 0, 0], [1, 1, 1]))
    s = F.sites
    np.testing.assert_allclose(s[F.pairs[:, 0], 0] + s[F.pairs[:, 1], 0], 1.0)
    # empty spheres: no site strictly inside a vertex sphere except its own triangle's
    d = np.linalg.norm(s[:, None, :] - F.points[None], axis=2)
    inside = d < F.radii[None] * (1 - 1e-9)
    own = np.zeros_like(inside)
    for k, t in enumerate(F.site_triangle):
        if t >= 0:
            own[k, F.triangles[t]] = True
    assert not (inside & ~own).any()
    bg = np.random.default_rng(0).random((200, 3))
    kept = surface_conflict_removal_3d(bg, F.points, F.radii)
    dk = np.linalg.norm(kept[:, None] - F.points[None], axis=2)
    assert (dk > F.radii[None]).all()


@pytest.mark.parametrize("bad, err", [
    ([[3, 0, 0], [3, 1, 0], [3, 1, 1], [3, 0, 1]], "outside"),
    ([[0.5, 0, 0], [0.5, np.nan, 0], [0.5, 1, 1]], "NaN"),
    ([[0.5, 0, 0], [0.5, 1, 0], [0.5, 2, 0]], "degenerate"),
    (([[0.5, 0.2, 0.2], [0.5, 0.8, 0.2], [0.5, 0.5, 0.2]], [[0, 1, 2]]), "zero area"),
    (([[0.5, 0.2, 0.2], [0.5, 0.8, 0.2]], [[0, 1, 2]]), "indices"),
    ([[0.5, 0, 0], [0.6, 1, 0], [0.5, 1, 1], [0.6, 0, 1]], "not planar"),
])
def test_bad_input(bad, err):
    with pytest.raises(InvalidGeometryError, match=err):
        composite_pebi_grid_3d(H, (1, 1, 1), face_constraints=[bad])


def test_errors_are_pebigrid_errors():
    assert issubclass(ConstraintConflictError, PebigridError)


def _dipping_from_bottom(deg, x0):
    """A plane through the line x = x0 on the bottom face, dipping at ``deg`` degrees."""
    t = np.tan(np.radians(deg))
    return [[x0 - 1, -1, -t], [x0 - 1, 2, -t], [x0 + 2, 2, 2 * t], [x0 + 2, -1, 2 * t]]


@pytest.mark.parametrize("deg, x0", [(60, 0.2), (60, 0.35), (60, 0.3), (65, 0.3),
                                     (70, 0.25), (80, 0.45)])
def test_fault_meeting_the_box_at_60_degrees_and_more(deg, x0):
    """Faults meeting a box face at 60 degrees or more are traced wherever the surface's
    lattice falls (the rim triangles are tall, so the sites stay inside the box)."""
    poly = _dipping_from_bottom(deg, x0)
    G = composite_pebi_grid_3d(H, (1, 1, 1), face_constraints=[poly])
    assert_valid_grid(G, domain_measure=1.0)
    off, cover, over, _ = _conformity(G, poly)
    assert off <= 1e-9
    assert cover >= 0.98
    assert over <= 0.05


@pytest.mark.parametrize("deg, x0, face", [(45, 0.3, "x = 1"), (20, 0.3, "z = 0"),
                                           (60, 0.52, "x = 1")])
def test_fault_meeting_the_box_at_a_sharp_angle_raises(deg, x0, face):
    # (60 degrees from the bottom through x0 = 0.52 leaves through x = 1 at 30 degrees)
    angle = deg if face == "z = 0" or deg == 45 else 90 - deg
    with pytest.raises(ConstraintConflictError,
                       match=rf"meets the box face {face} at {angle} degrees"):
        composite_pebi_grid_3d(H, (1, 1, 1), face_constraints=[_dipping_from_bottom(deg, x0)])
