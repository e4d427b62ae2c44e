"""DistMesh force-based smoothing: quality, fixed points, determinism, scale, errors."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import shapely
from scipy.spatial import Delaunay

import pebigrid
from pebigrid.errors import InvalidGeometryError, OptionError, PebigridError
from pebigrid.optimize import (
    ConvergenceWarning,
    DistMeshResult,
    distance_to_points_size,
    distmesh_2d,
    polygon_signed_distance,
    rectangle_signed_distance,
)
from pebigrid.optimize.distmesh import _Triangulation

UNIT_CORNERS = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
BRANETS = pebigrid.load_example("branets")["boundary"]
H_BRANETS = 40.0
# for runs capped on purpose below convergence
capped = pytest.mark.filterwarnings("ignore::pebigrid.optimize.ConvergenceWarning")


def uniform(p):
    return np.ones(len(p))


def radius_ratio(p, t):
    """2 r_in / r_circ of every triangle (1 for equilateral, 0 for degenerate)."""
    a = np.linalg.norm(p[t[:, 1]] - p[t[:, 2]], axis=1)
    b = np.linalg.norm(p[t[:, 2]] - p[t[:, 0]], axis=1)
    c = np.linalg.norm(p[t[:, 0]] - p[t[:, 1]], axis=1)
    return (b + c - a) * (c + a - b) * (a + b - c) / (a * b * c)


def signed_areas(p, t):
    u, v = p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]]
    return 0.5 * (u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])


def unit_square(h=0.1, **kw):
    fd = rectangle_signed_distance(0, 0, 1, 1)
    return distmesh_2d(fd, uniform, h, (0, 0, 1, 1), UNIT_CORNERS, **kw)


def branets(scale=1.0, offset=(0.0, 0.0), h=H_BRANETS, **kw):
    b = BRANETS * scale + np.asarray(offset)
    fd = polygon_signed_distance(b)
    x0, y0 = b.min(axis=0)
    x1, y1 = b.max(axis=0)
    return distmesh_2d(fd, uniform, h * scale, (x0, y0, x1, y1), b, **kw), b


@pytest.fixture(scope="module")
def square():
    return unit_square()


@pytest.fixture(scope="module")
def branets_run():
    return branets()


# ------------------------------------------------------------------------ meshes

def test_unit_square_quality(square):
    r = square
    assert isinstance(r, DistMeshResult)
    assert r.converged and r.max_move < 1e-3 and 0 < r.iterations < 500
    assert r.num_fixed == 4 and r.points.shape == (r.num_points, 2)
    assert r.points.dtype == np.float64 and r.triangles.dtype == np.int64
    # about area / (sqrt(3)/2 h^2) points
    assert 100 < r.num_points < 160
    fd = rectangle_signed_distance(0, 0, 1, 1)
    assert np.all(fd(r.points) <= 1e-3 * 0.1)
    q = radius_ratio(r.points, r.triangles)
    assert q.min() > 0.7 and q.mean() > 0.95
    assert np.all(signed_areas(r.points, r.triangles) > 0)       # counter-clockwise
    # the triangles tile the square
    assert signed_areas(r.points, r.triangles).sum() == pytest.approx(1.0, rel=1e-9)
    # every point is used
    assert np.unique(r.triangles).size == r.num_points


def test_result_is_read_only(square):
    with pytest.raises(ValueError):
        square.points[0, 0] = 1.0
    with pytest.raises(ValueError):
        square.triangles[0, 0] = 1
    np.testing.assert_array_equal(square.fixed_points, UNIT_CORNERS)
    assert square.free_points.shape[0] == square.num_points - 4


def test_branets_polygon(branets_run):
    r, b = branets_run
    assert r.converged
    poly = shapely.Polygon(b)
    d = shapely.distance(poly.exterior, shapely.points(r.points))
    inside = shapely.contains_xy(poly, r.points[:, 0], r.points[:, 1])
    assert np.all(inside | (d <= 1e-3 * H_BRANETS))
    cen = r.points[r.triangles].mean(axis=1)
    assert shapely.contains_xy(poly, cen[:, 0], cen[:, 1]).all()
    q = radius_ratio(r.points, r.triangles)
    assert q.mean() > 0.95 and q.min() > 0.3            # the sharp corners cost some
    assert signed_areas(r.points, r.triangles).sum() == pytest.approx(poly.area, rel=0.02)


@capped
def test_fixed_points_bit_for_bit():
    rng = np.random.default_rng(5)
    fixed = np.vstack([UNIT_CORNERS, rng.uniform(0.1, 0.9, (30, 2))])
    r = distmesh_2d(rectangle_signed_distance(0, 0, 1, 1), uniform, 0.1, (0, 0, 1, 1),
                    fixed, max_iter=50)
    assert r.num_fixed == 34
    assert r.points[:34].tobytes() == fixed.tobytes()
    # free points keep away from the fixed ones (initial removal, then repulsion)
    dmin = np.linalg.norm(r.free_points[:, None] - fixed[None], axis=2).min()
    assert dmin > 0.02


@capped
def test_fixed_points_map_coordinates_bit_for_bit():
    off = np.array([512_345.678, 6_712_345.321])
    b = BRANETS * 10.0 + off
    r = distmesh_2d(polygon_signed_distance(b), uniform, 400.0,
                    (*b.min(axis=0), *b.max(axis=0)), b, max_iter=20)
    assert r.points[:len(b)].tobytes() == b.tobytes()


@capped
def test_fixed_points_not_dropped_on_boundary():
    # upr's DistMesh drops fixed points that end up in no triangle; we never drop them
    fixed = np.array([[0.0, 0.5], [0.5, 0.0], [0.3, 0.3], [0.3, 0.3 + 1e-4]])
    r = distmesh_2d(rectangle_signed_distance(0, 0, 1, 1), uniform, 0.1, (0, 0, 1, 1),
                    fixed, max_iter=30)
    assert r.points[:4].tobytes() == fixed.tobytes()


@capped
def test_deterministic():
    fh = distance_to_points_size([[0.5, 0.5]], 0.05, 0.2, 0.2)
    fd = rectangle_signed_distance(0, 0, 1, 1)
    runs = [distmesh_2d(fd, fh, 0.05, (0, 0, 1, 1), UNIT_CORNERS, max_iter=60, seed=3)
            for _ in range(2)]
    assert runs[0].points.tobytes() == runs[1].points.tobytes()
    assert runs[0].triangles.tobytes() == runs[1].triangles.tobytes()
    other = distmesh_2d(fd, fh, 0.05, (0, 0, 1, 1), UNIT_CORNERS, max_iter=60, seed=4)
    assert other.points.shape != runs[0].points.shape or \
        not np.array_equal(other.points, runs[0].points)


@capped
def test_refinement_follows_size_function():
    fh = distance_to_points_size([[0.0, 0.0]], 0.04, 0.2, 0.25)
    r = distmesh_2d(rectangle_signed_distance(0, 0, 1, 1), fh, 0.04, (0, 0, 1, 1),
                    UNIT_CORNERS, max_iter=300, linearize=True)
    e = np.concatenate([r.triangles[:, [0, 1]], r.triangles[:, [1, 2]],
                        r.triangles[:, [2, 0]]])
    mid = r.points[e].mean(axis=1)
    length = np.linalg.norm(r.points[e[:, 0]] - r.points[e[:, 1]], axis=1)
    near = np.linalg.norm(mid, axis=1) < 0.15
    far = np.linalg.norm(mid - 1, axis=1) < 0.3
    assert length[far].mean() > 2.5 * length[near].mean()
    # the edge lengths follow the size function up to one global factor
    ratio = length / fh(mid)
    assert np.std(ratio) / np.mean(ratio) < 0.2


@capped
def test_linearize_same_for_uniform_size():
    a = unit_square(h=0.1, max_iter=40)
    b = unit_square(h=0.1, max_iter=40, linearize=True)
    np.testing.assert_allclose(a.points, b.points, rtol=0, atol=1e-12)


def test_map_coordinates_same_up_to_scale(branets_run):
    r1, _ = branets_run
    off = np.array([1.0e6, 2.0e6])
    r2, _ = branets(scale=13.7, offset=off)
    assert r2.num_points == r1.num_points and r2.num_fixed == r1.num_fixed
    assert r2.converged
    back = (r2.points - off) / 13.7
    assert np.abs(back - r1.points).max() < 1e-6 * H_BRANETS
    np.testing.assert_array_equal(r2.triangles, r1.triangles)


def test_map_coordinates_square_extent_1e4():
    def run(s, off):
        off = np.asarray(off, dtype=float)
        fh = distance_to_points_size(off + s * np.array([[0.3, 0.4]]), 0.1 * s, 0.3 * s,
                                     0.3 * s)
        return distmesh_2d(rectangle_signed_distance(*off, *(off + s)), fh, 0.1 * s,
                           (*off, *(off + s)), off + s * UNIT_CORNERS, linearize=True)
    r1 = run(1.0, (0.0, 0.0))
    r2 = run(1.0e4, (5.0e5, 6.0e6))
    assert r1.converged and r2.converged and r1.num_points == r2.num_points
    assert np.abs((r2.points - [5.0e5, 6.0e6]) / 1.0e4 - r1.points).max() < 1e-3 * 0.1


def test_non_lipschitz_distance_still_inside():
    # 3 x the distance: the bound-based skipping may miss a point, the final check not
    fd = rectangle_signed_distance(0, 0, 1, 1)
    r = distmesh_2d(lambda p: 3.0 * fd(p), uniform, 0.1, (0, 0, 1, 1), UNIT_CORNERS)
    assert np.all(fd(r.points) <= 1e-3 * 0.1)


@capped
def test_initial_points_override():
    rng = np.random.default_rng(0)
    init = np.vstack([rng.uniform(0, 1, (60, 2)), UNIT_CORNERS[:1], [[0.5, 0.5]] * 2])
    fd = rectangle_signed_distance(0, 0, 1, 1)
    r = distmesh_2d(fd, uniform, 0.1, (0, 0, 1, 1), UNIT_CORNERS, initial_points=init,
                    max_iter=200, seed=123)
    # the copy of a corner and the repeated centre are dropped
    assert r.num_points == 4 + 61
    assert np.all(fd(r.points) <= 1e-3 * 0.1)
    again = distmesh_2d(fd, uniform, 0.1, (0, 0, 1, 1), UNIT_CORNERS, initial_points=init,
                        max_iter=200, seed=7)
    assert again.points.tobytes() == r.points.tobytes()


# ------------------------------------------------------------- convergence, callback

def test_non_convergence_reported_and_warned():
    with pytest.warns(ConvergenceWarning, match="did not converge in 2 iterations"):
        r = unit_square(max_iter=2)
    assert r.converged is False and r.iterations == 2 and r.max_move > 1e-3
    assert not r.stopped
    assert issubclass(ConvergenceWarning, UserWarning)


def test_converged_run_does_not_warn():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert unit_square().converged


def test_callback_called_every_iteration(square):
    calls = []

    def cb(it, pts, move):
        calls.append((it, pts.copy(), move))

    r = unit_square(callback=cb)
    assert [c[0] for c in calls] == list(range(1, r.iterations + 1))
    assert calls[-1][1].tobytes() == r.points.tobytes()
    assert calls[-1][2] == r.max_move
    assert all(c[1].shape == (r.num_points, 2) for c in calls)
    np.testing.assert_array_equal(r.points, square.points)   # watching changes nothing


def test_callback_can_stop():
    seen = []

    def stop(it, pts, move):
        seen.append(it)
        return it == 5

    with warnings.catch_warnings():
        warnings.simplefilter("error")                     # no ConvergenceWarning
        r = unit_square(callback=stop)
    assert seen == [1, 2, 3, 4, 5]
    assert r.iterations == 5 and r.stopped and not r.converged


# -------------------------------------------------------------------- bad input

@pytest.mark.parametrize("h0", [0.0, -0.1, float("nan"), float("inf"), "a"])
def test_bad_h0(h0):
    with pytest.raises(OptionError, match="h0"):
        distmesh_2d(rectangle_signed_distance(0, 0, 1, 1), uniform, h0, (0, 0, 1, 1))


@pytest.mark.parametrize("bbox", [(0, 0, 1), (1, 0, 0, 1), (0, 0, 1, 0),
                                  (0, 0, float("nan"), 1), "abcd"])
def test_bad_bbox(bbox):
    with pytest.raises(InvalidGeometryError, match="bbox"):
        distmesh_2d(rectangle_signed_distance(0, 0, 1, 1), uniform, 0.1, bbox)


def test_fixed_point_outside_named():
    fixed = [[0.5, 0.5], [1.5, 0.5], [2.0, 2.0]]
    with pytest.raises(InvalidGeometryError, match=r"fixed point 1 at \(1\.5, 0\.5\)") as e:
        distmesh_2d(rectangle_signed_distance(0, 0, 1, 1), uniform, 0.1, (0, 0, 1, 1),
                    fixed)
    assert "2 of 3" in str(e.value)
    assert isinstance(e.value, PebigridError) and isinstance(e.value, ValueError)


def test_fixed_points_coincident():
    fixed = [[0.5, 0.5], [0.2, 0.2], [0.5, 0.5 + 1e-12]]
    with pytest.raises(InvalidGeometryError, match="fixed points 0 and 2 coincide"):
        distmesh_2d(rectangle_signed_distance(0, 0, 1, 1), uniform, 0.1, (0, 0, 1, 1),
                    fixed)


def test_fixed_points_bad_shape():
    with pytest.raises(InvalidGeometryError, match="fixed points"):
        distmesh_2d(rectangle_signed_distance(0, 0, 1, 1), uniform, 0.1, (0, 0, 1, 1),
                    [[0.5, 0.5, 0.5]])
    with pytest.raises(InvalidGeometryError, match="non-finite"):
        distmesh_2d(rectangle_signed_distance(0, 0, 1, 1), uniform, 0.1, (0, 0, 1, 1),
                    [[0.5, np.nan]])


def test_bad_functions():
    fd = rectangle_signed_distance(0, 0, 1, 1)
    with pytest.raises(OptionError, match="size_function must return positive"):
        distmesh_2d(fd, lambda p: p[:, 0] - 0.5, 0.1, (0, 0, 1, 1))
    with pytest.raises(OptionError, match="one value per point"):
        distmesh_2d(lambda p: fd(p)[:1], uniform, 0.1, (0, 0, 1, 1))
    with pytest.raises(OptionError, match="signed_distance must return finite"):
        distmesh_2d(lambda p: np.where(p[:, 0] > 0.5, fd(p), np.nan), uniform, 0.1,
                    (0, 0, 1, 1))
    with pytest.raises(OptionError, match="callable"):
        distmesh_2d(fd, 1.0, 0.1, (0, 0, 1, 1))


@pytest.mark.parametrize("kw", [{"tol": 0.0}, {"tol": float("nan")}, {"max_iter": -1},
                                {"max_iter": 2.5}, {"callback": 3}])
def test_bad_options(kw):
    with pytest.raises(OptionError):
        unit_square(**kw)


def test_too_few_points_and_huge_lattice():
    fd = rectangle_signed_distance(0, 0, 1, 1)
    with pytest.raises(InvalidGeometryError, match="only 1 point"):
        distmesh_2d(fd, uniform, 10.0, (0, 0, 1, 1))
    with pytest.raises(OptionError, match="lattice"):
        distmesh_2d(fd, uniform, 1e-5, (0, 0, 1, 1))
    with pytest.raises(InvalidGeometryError, match="collinear"):
        distmesh_2d(fd, uniform, 10.0, (0, 0, 1, 1), [[0, 0], [0.5, 0], [1, 0]])


# ------------------------------------------------------------------------ helpers

def test_polygon_signed_distance_matches_shapely():
    hole = [(300, -500), (400, -500), (400, -400), (300, -400)]
    poly = shapely.Polygon(BRANETS, [hole])
    fd = polygon_signed_distance(poly)
    rng = np.random.default_rng(1)
    q = np.column_stack([rng.uniform(0, 750, 20_000), rng.uniform(-950, 0, 20_000)])
    ref = shapely.distance(shapely.boundary(poly), shapely.points(q))
    ref = np.where(shapely.contains_xy(poly, q[:, 0], q[:, 1]), -ref, ref)
    np.testing.assert_allclose(fd(q), ref, rtol=0, atol=1e-9)
    assert fd(q[:7].reshape(7, 1, 2)).shape == (7, 1)
    # map coordinates: nothing lost
    fd_map = polygon_signed_distance(np.asarray(BRANETS) + [3e6, 4e6])
    np.testing.assert_allclose(fd_map(q[:500] + [3e6, 4e6]),
                               polygon_signed_distance(BRANETS)(q[:500]), atol=1e-8)


def test_polygon_signed_distance_many_edges_tree_path():
    theta = np.linspace(0, 2 * np.pi, 1100, endpoint=False)
    circle = np.column_stack([np.cos(theta), np.sin(theta)])
    fd = polygon_signed_distance(circle)
    q = np.array([[0.0, 0.0], [2.0, 0.0], [0.5, 0.0]])
    np.testing.assert_allclose(fd(q), [-1.0, 1.0, -0.5], atol=1e-5)


def test_polygon_signed_distance_invalid():
    with pytest.raises(InvalidGeometryError):
        polygon_signed_distance([[0, 0], [1, 1], [1, 0], [0, 1]])


def test_rectangle_signed_distance_exact():
    fd = rectangle_signed_distance(1, 2, 3, 5)
    q = np.array([[2, 3], [1, 3], [0, 1], [4, 6], [2, 6], [2.5, 3.5]])
    np.testing.assert_allclose(fd(q), [-1, 0, np.sqrt(2), np.sqrt(2), 1, -0.5])
    with pytest.raises(InvalidGeometryError):
        rectangle_signed_distance(0, 0, 0, 1)


def test_distance_to_points_size_formula():
    pts = np.array([[0.0, 0.0], [10.0, 0.0]])
    fh = distance_to_points_size(pts, 0.5, 2.0, 1.5)
    q = np.array([[0.0, 0.0], [1.0, 0.0], [9.0, 0.0], [5.0, 0.0], [0.0, 100.0]])
    dist = np.array([0.0, 1.0, 1.0, 5.0, 100.0])
    np.testing.assert_allclose(fh(q), np.minimum(2.0, 0.5 * np.exp(dist / 1.5)))
    assert fh(q)[-1] == 2.0
    unbounded = distance_to_points_size(pts, 0.5, np.inf, 1.5)
    assert unbounded([[0.0, 3.0]])[0] == pytest.approx(0.5 * np.exp(2.0))
    assert np.isinf(unbounded([[0.0, 1e5]])[0]) or unbounded([[0.0, 1e5]])[0] > 1e300
    for bad in [(pts, 0.0, 1.0, 1.0), (pts, 1.0, 0.5, 1.0), (pts, 1.0, 2.0, -1.0),
                (np.empty((0, 2)), 1.0, 2.0, 1.0)]:
        # bad sizes are option errors, no points a geometry error
        with pytest.raises((OptionError, InvalidGeometryError)):
            distance_to_points_size(*bad)


# ------------------------------------------------------------- flip repair (internal)

def test_flip_repair_equals_qhull():
    rng = np.random.default_rng(3)
    repairs = 0
    for _ in range(30):
        p = rng.random((int(rng.integers(10, 300)), 2))
        tri = _Triangulation(p)
        for _ in range(4):
            p = p + rng.normal(scale=rng.choice([1e-3, 1e-2]), size=p.shape)
            tri.update(p, lambda c: np.ones(len(c), dtype=bool))
            got = {tuple(r) for r in np.sort(tri.tri, axis=1).tolist()}
            want = {tuple(r) for r in np.sort(Delaunay(p).simplices, axis=1).tolist()}
            assert got == want
            # adjacency stays consistent
            t, k = np.nonzero(tri.nbr >= 0)
            u = tri.nbr[t, k]
            assert np.all((tri.nbr[u] == t[:, None]).sum(axis=1) == 1)
        repairs += tri.repairs
    assert repairs > 10                                  # the flip path was exercised


def test_turned_over_triangles_are_retriangulated_in_their_cavity():
    """A point pushed across the opposite edge of its triangle turns triangles over; the
    cavity around them is re-triangulated (no Qhull call) and the flips finish the job:
    the result is the Delaunay triangulation of the moved points."""
    rng = np.random.default_rng(7)
    untangled = 0
    for trial in range(25):
        p = rng.random((400, 2))
        tri = _Triangulation(p)
        q = p.copy()
        # push a few interior points across a neighbour (triangles turn over)
        inner = np.flatnonzero(np.all((p > 0.2) & (p < 0.8), axis=1))
        for i in rng.choice(inner, 3, replace=False):
            t = np.flatnonzero((tri.tri == i).any(axis=1))[0]
            others = [j for j in tri.tri[t] if j != i]
            mid = 0.5 * (p[others[0]] + p[others[1]])
            q[i] = p[i] + 1.3 * (mid - p[i])
        calls = tri.qhull_calls
        tri.update(q, lambda c: np.ones(len(c), dtype=bool))
        untangled += tri.qhull_calls == calls
        got = {tuple(r) for r in np.sort(tri.tri, axis=1).tolist()}
        d = Delaunay(q)
        want = {tuple(r) for r in np.sort(d.simplices, axis=1).tolist()}
        assert got == want
        u_, v_ = q[tri.tri[:, 1]] - q[tri.tri[:, 0]], q[tri.tri[:, 2]] - q[tri.tri[:, 0]]
        a2 = u_[:, 0] * v_[:, 1] - u_[:, 1] * v_[:, 0]
        assert np.all(a2 > 0)
        t, k = np.nonzero(tri.nbr >= 0)
        u = tri.nbr[t, k]
        assert np.all((tri.nbr[u] == t[:, None]).sum(axis=1) == 1)
    assert untangled >= 15            # most were repaired without Qhull


def test_pebi_grid_warns_only_while_the_distmesh_background_still_moves():
    """At the iteration cap the background is judged by how far it still moves: settled
    (steps under 2% of a cell) is no warning; still moving is one that names only options
    the builder takes (it advised ``tol``, which pebi_grid_2d has not)."""
    from pebigrid import pebi_grid_2d

    fault = [[[0.1, 0.2], [0.9, 0.7]]]
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)
        G = pebi_grid_2d(0.05, (1, 1), face_constraints=fault, background="distmesh")
    info = G.info["distmesh"]
    assert info["settled"] and info["max_move"] <= 0.02
    with pytest.warns(ConvergenceWarning, match="raise max_iter") as caught:
        G = pebi_grid_2d(0.05, (1, 1), face_constraints=fault, background="distmesh",
                         max_iter=3)
    assert not G.info["distmesh"]["settled"]
    assert "tol" not in str(caught[0].message)
