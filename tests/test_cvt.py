"""CVT energy and centroidal PEBI grids (cvt_energy_2d, cpg_2d)."""

from __future__ import annotations

import doctest

import numpy as np
import pytest
import shapely

import pebigrid
from pebigrid import clipped_pebi_2d, cpg_2d, cvt_energy_2d
from pebigrid.errors import InvalidGeometryError, OptionError
from pebigrid.optimize.cvt import CIRCLE_MARGIN
from pebigrid.testing import assert_valid_grid

UNIT = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
L_SHAPE = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float)


def _comb():
    pts = [[0.0, 0.0], [5.0, 0.0], [5.0, 3.0]]
    for k in range(5, 0, -1):
        pts += [[k - 0.3, 3.0], [k - 0.3, 0.5], [k - 0.7, 0.5], [k - 0.7, 3.0]]
    return np.array(pts[:-1] + [[0.0, 3.0]])


COMB = _comb()
HOLED = shapely.Polygon(UNIT, [[[0.3, 0.3], [0.3, 0.7], [0.7, 0.7], [0.7, 0.3]]])
DOMAINS = {"unit": UNIT, "L": L_SHAPE, "comb": COMB, "hole": HOLED,
           "map": UNIT * 1e3 + 5e5}


def _inside(boundary, n, seed):
    poly = boundary if isinstance(boundary, shapely.Polygon) else shapely.Polygon(boundary)
    x0, y0, x1, y1 = poly.bounds
    rng = np.random.default_rng(seed)
    out = np.zeros((0, 2))
    while len(out) < n:
        p = np.column_stack([rng.uniform(x0, x1, 4 * n), rng.uniform(y0, y1, 4 * n)])
        out = np.vstack([out, p[shapely.contains_xy(poly, p[:, 0], p[:, 1])]])
    return out[:n]


def _area(boundary):
    return (boundary if isinstance(boundary, shapely.Polygon) else shapely.Polygon(boundary)).area


# ------------------------------------------------------------- independent reference
def _gauss_triangle(k=6):
    """Collapsed (Duffy) Gauss-Legendre rule on the unit triangle: exact to degree 2k-2."""
    t, w = np.polynomial.legendre.leggauss(k)
    t = 0.5 * (t + 1.0)
    w = 0.5 * w
    u, v = np.meshgrid(t, t, indexing="ij")
    wu, wv = np.meshgrid(w, w, indexing="ij")
    # (u, v) in the square -> (a, b) = (u, v (1 - u)) in the triangle, Jacobian 1 - u
    a = u.ravel()
    b = (v * (1.0 - u)).ravel()
    return a, b, (wu * wv * (1.0 - u)).ravel()


def _grid_integrals(G, density=None):
    """Per-site mass, first moment about the site and energy of the Grid's own cells, by
    signed triangles from a node of each cell to each of its faces and a tensor Gauss rule
    (independent of the code under test; exact for cells with holes too)."""
    a, b, w = _gauss_triangle()
    cf = G.cell_faces
    cell = cf.row_of_entry
    faces = cf.indices
    fn = G.face_nodes.indices.reshape(-1, 2)
    out = G.neighbors[faces, 0] == cell  # the face's normal points out of this cell
    first = np.where(out, fn[faces, 0], fn[faces, 1])
    second = np.where(out, fn[faces, 1], fn[faces, 0])
    # signed triangles from a reference node of each cell to its faces, oriented outward
    p0 = G.nodes[first[cf.indptr[:-1]]][cell]
    p1 = G.nodes[first]
    p2 = G.nodes[second]
    s = G.sites[cell]
    e1 = p1 - p0
    e2 = p2 - p0
    jac = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]   # twice the signed area
    x = p0[:, None, :] + a[None, :, None] * e1[:, None, :] + b[None, :, None] * e2[:, None, :]
    rel = x - s[:, None, :]
    flat = x.reshape(-1, 2)
    rho = np.ones(len(flat)) if density is None else density(flat)
    wt = (jac[:, None] * w[None, :]) * rho.reshape(x.shape[:2])
    site = G.site_index[cell]
    n = int(G.site_index.max()) + 1
    mass = np.bincount(site, wt.sum(axis=1), minlength=n)
    m1 = np.column_stack([np.bincount(site, (wt * rel[:, :, k]).sum(axis=1), minlength=n)
                          for k in range(2)])
    j = np.bincount(site, (wt * (rel ** 2).sum(axis=2)).sum(axis=1), minlength=n)
    return mass, m1, j


def _bump(x):
    return 1.0 + 30.0 * np.exp(-((x[:, 0] - 0.3) ** 2 + (x[:, 1] - 0.3) ** 2) / 0.02)


def _cubic(x):
    return 2.0 + x[:, 0] - 0.5 * x[:, 1] + x[:, 0] ** 2 * x[:, 1]


# ------------------------------------------------------------------------- energy
@pytest.mark.parametrize("name", sorted(DOMAINS))
def test_energy_matches_grid_geometry(name):
    bnd = DOMAINS[name]
    sites = _inside(bnd, 60 if name == "comb" else 400, seed=1)
    E, grad, info = cvt_energy_2d(sites, bnd)
    G = clipped_pebi_2d(sites, bnd)
    assert_valid_grid(G, domain_measure=_area(bnd))
    assert G.site_index.max() + 1 == len(sites)
    geo = G.geometry
    n = len(sites)
    vol = np.bincount(G.site_index, geo.cell_volumes, minlength=n)
    cent = np.column_stack([np.bincount(G.site_index, geo.cell_volumes * geo.cell_centroids[:, k],
                                        minlength=n) for k in range(2)]) / vol[:, None]
    scale = np.sqrt(_area(bnd))
    np.testing.assert_allclose(info["area"], vol, rtol=1e-10, atol=1e-13 * scale ** 2)
    np.testing.assert_allclose(info["mass"], vol, rtol=1e-10, atol=1e-13 * scale ** 2)
    np.testing.assert_allclose(info["centroids"], cent, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(grad, 2 * vol[:, None] * (sites - cent), rtol=0,
                               atol=1e-9 * np.abs(grad).max())
    _, _, j = _grid_integrals(G)
    np.testing.assert_allclose(info["cell_energy"], j, rtol=1e-9)
    assert E == pytest.approx(j.sum(), rel=1e-11)
    if name in ("L", "comb", "hole"):
        assert info["num_cells_clipped_by_domain"] > 0
    if name == "comb":
        assert G.num_cells > n  # some Voronoi cells are cut into pieces


def _clustered():
    rng = np.random.default_rng(14)
    return np.vstack([0.4 + 1e-3 * rng.random((1500, 2)), rng.random((60, 2))])


@pytest.mark.parametrize("density", [None, _cubic])
def test_crowded_sites_take_the_nearest_query_and_agree_with_the_ring_search(
        density, monkeypatch):
    """Graded sites crowd the uniform bucket grid (a refined junction: thousands of sites
    in a few buckets); their cells then take their neighbours from a k-nearest query.
    It gives the ring search's integrals to round-off, the large cells beside the crowd
    included, in a non-convex domain."""
    import pebigrid.optimize.cvt as cvt

    bnd = DOMAINS["L"]
    rng = np.random.default_rng(3)
    crowd = 0.25 + 0.02 * rng.random((3000, 2))
    sites = np.vstack([crowd, _inside(bnd, 300, seed=2)])
    listed = cvt_energy_2d(sites, bnd, density=density)
    used = []
    real = cvt._crowding_tree
    monkeypatch.setattr(cvt, "_crowding_tree", lambda *a: used.append(real(*a)) or used[-1])
    cvt_energy_2d(sites, bnd, density=density)
    assert used and used[0] is not None          # the crowded path was taken
    monkeypatch.setattr(cvt, "_crowding_tree", lambda *a: None)
    rings = cvt_energy_2d(sites, bnd, density=density)
    assert listed[0] == pytest.approx(rings[0], rel=1e-12)
    np.testing.assert_allclose(listed[1], rings[1], rtol=0, atol=1e-12 * np.abs(rings[1]).max())
    np.testing.assert_allclose(listed[2]["area"], rings[2]["area"], rtol=1e-11, atol=1e-16)


def _ring():
    t = 2 * np.pi * np.arange(40) / 40
    return np.vstack([[0.5, 0.5], 0.5 + 0.1 * np.column_stack([np.cos(t), np.sin(t)]),
                      np.random.default_rng(15).random((30, 2)) * 0.2])


_DISC = np.column_stack([np.cos(np.linspace(0, 2 * np.pi, 200, endpoint=False)),
                         np.sin(np.linspace(0, 2 * np.pi, 200, endpoint=False))])


PINHOLE = shapely.Polygon(UNIT, [[[0.52, 0.52], [0.52, 0.53], [0.53, 0.53], [0.53, 0.52]]])


@pytest.mark.parametrize("case", ["clustered", "ring", "disc", "ring-L", "pinhole"])
def test_adversarial_configurations_match_grid(case):
    """Clustered sites (a bucket holds a thousand), a cell with 40 vertices (more than the
    kernel stores at first), a convex domain with 200 edges, all exact."""
    bnd, sites = {"clustered": (UNIT, _clustered()), "ring": (UNIT, _ring()),
                  "disc": (_DISC, _inside(_DISC, 500, seed=16)),
                  "ring-L": (L_SHAPE, _ring() + [0.4, 0.4]),
                  "pinhole": (PINHOLE, _inside(PINHOLE, 30, seed=17))}[case]
    G = clipped_pebi_2d(sites, bnd)
    assert G.site_index.max() + 1 == len(sites)
    geo = G.geometry
    vol = np.bincount(G.site_index, geo.cell_volumes)
    lin = geo.cell_volumes * (4.0 + geo.cell_centroids[:, 0] + 2.0 * geo.cell_centroids[:, 1])
    _, grad, info = cvt_energy_2d(sites, bnd)
    np.testing.assert_allclose(info["area"], vol, rtol=1e-9, atol=1e-15)
    _, _, j = _grid_integrals(G)
    np.testing.assert_allclose(info["cell_energy"], j, rtol=1e-8, atol=1e-20)
    _, _, dinfo = cvt_energy_2d(sites, bnd, density=lambda x: 4.0 + x[:, 0] + 2.0 * x[:, 1])
    np.testing.assert_allclose(dinfo["mass"], np.bincount(G.site_index, lin), rtol=1e-9,
                               atol=1e-15)
    np.testing.assert_allclose(dinfo["area"], info["area"], rtol=1e-12, atol=1e-18)


@pytest.mark.parametrize("name", ["unit", "L", "hole"])
def test_density_integrals_match_reference(name):
    bnd = DOMAINS[name]
    sites = _inside(bnd, 300, seed=2)
    G = clipped_pebi_2d(sites, bnd)
    # a cubic density: the 7-point rule is exact, so is the reference
    _, grad, info = cvt_energy_2d(sites, bnd, density=_cubic)
    mass, m1, j = _grid_integrals(G, _cubic)
    np.testing.assert_allclose(info["mass"], mass, rtol=1e-10)
    np.testing.assert_allclose(info["cell_energy"], j, rtol=1e-9)
    np.testing.assert_allclose(grad, -2 * m1, rtol=0, atol=1e-9 * np.abs(grad).max())
    # the mass against the Grid's own geometry: a linear density integrates to rho(c) A
    _, _, info = cvt_energy_2d(sites, bnd, density=lambda x: 1.0 + x[:, 0] + 2.0 * x[:, 1])
    geo = G.geometry
    lin = geo.cell_volumes * (1.0 + geo.cell_centroids[:, 0] + 2.0 * geo.cell_centroids[:, 1])
    np.testing.assert_allclose(info["mass"], np.bincount(G.site_index, lin), rtol=1e-10)
    # rho = 1 through the quadrature equals the exact path
    e0, g0, _ = cvt_energy_2d(sites, bnd)
    e1, g1, _ = cvt_energy_2d(sites, bnd, density=lambda x: np.ones(len(x)))
    assert e1 == pytest.approx(e0, rel=1e-13)
    np.testing.assert_allclose(g1, g0, rtol=0, atol=1e-12 * np.abs(g0).max())


@pytest.mark.parametrize("name,density", [("unit", None), ("L", None), ("unit", _bump),
                                          ("hole", _bump)])
def test_gradient_matches_finite_differences(name, density):
    bnd = DOMAINS[name]
    sites = _inside(bnd, 200, seed=3)
    _, grad, _ = cvt_energy_2d(sites, bnd, density=density)
    h = 1e-6 * np.sqrt(_area(bnd) / len(sites))
    rng = np.random.default_rng(0)
    for i in rng.choice(len(sites), 6, replace=False):
        for k in range(2):
            sp = sites.copy()
            sp[i, k] += h
            sm = sites.copy()
            sm[i, k] -= h
            fd = (cvt_energy_2d(sp, bnd, density=density)[0]
                  - cvt_energy_2d(sm, bnd, density=density)[0]) / (2 * h)
            # quadrature of a non-polynomial density is not exactly differentiable
            tol = 1e-6 if density is None else 1e-4
            assert fd == pytest.approx(grad[i, k], abs=tol * np.abs(grad).max())


def test_energy_of_a_single_cell_and_map_coordinates():
    E, g, info = cvt_energy_2d([[0.5, 0.5]], UNIT)
    assert E == pytest.approx(1 / 6, rel=1e-14)
    assert np.all(g == 0) and info["area"][0] == pytest.approx(1.0, rel=1e-14)
    sites = _inside(UNIT, 500, seed=4)
    e0, g0, i0 = cvt_energy_2d(sites, UNIT)
    e1, g1, i1 = cvt_energy_2d(sites * 1e3 + 5e5, UNIT * 1e3 + 5e5)
    assert e1 == pytest.approx(e0 * 1e12, rel=1e-9)
    np.testing.assert_allclose(g1, g0 * 1e9, rtol=0, atol=1e-8 * np.abs(g1).max())
    np.testing.assert_allclose((i1["centroids"] - 5e5) / 1e3, i0["centroids"], rtol=0, atol=1e-9)


# ------------------------------------------------------------------------- cpg_2d
def _monotone(energies):
    e = np.asarray(energies)
    return bool(np.all(np.diff(e) <= 0))


def test_random_start_4000_sites_converges():
    """The issue's requirement: within 300 iterations the gradient norm falls by 1e3 and the
    mean centroid offset of the free sites is under 1e-3 of the mean cell diameter."""
    sites = np.random.default_rng(0).random((4000, 2))
    G = cpg_2d(sites, UNIT, max_iter=300)
    cvt = G.info["cvt"]
    assert cvt["iterations"] <= 300
    assert _monotone(cvt["energies"])
    assert cvt["gradient_norms"][-1] <= 1e-3 * cvt["gradient_norms"][0]
    assert cvt["free_mean_offset"] < 1e-3
    assert cvt["fixed_mean_offset"] is None and cvt["num_fixed"] == 0
    assert G.num_cells == 4000
    assert_valid_grid(G, domain_measure=1.0)
    # the grid's own centroids agree
    off = np.hypot(*(G.geometry.cell_centroids - G.sites).T)
    diam = np.sqrt(4 * G.geometry.cell_volumes / np.pi)
    assert off.mean() / diam.mean() == pytest.approx(cvt["free_mean_offset"], rel=1e-6)
    q0 = pebigrid.quality(clipped_pebi_2d(sites, UNIT))
    q1 = pebigrid.quality(G)
    assert q1.tpfa_centroid_error < 0.2 * q0.tpfa_centroid_error


def test_lbfgs_reaches_lloyds_energy_in_fewer_evaluations():
    sites = np.random.default_rng(5).random((1000, 2))
    lloyd = cpg_2d(sites, UNIT, method="lloyd", max_iter=200, tol=0).info["cvt"]
    assert lloyd["iterations"] == 200 and lloyd["evaluations"] == 201
    assert _monotone(lloyd["energies"])
    target = lloyd["energies"][-1]
    lb = cpg_2d(sites, UNIT, max_iter=200, tol=0).info["cvt"]
    assert _monotone(lb["energies"])
    reached = np.flatnonzero(np.asarray(lb["energies"]) <= target)
    assert reached.size
    evals = lb["evaluation_counts"][reached[0]]
    assert evals < 0.5 * lloyd["evaluations"]


def test_fixed_points_never_move_and_come_first():
    fixed = np.array([[0.25, 0.25], [0.75, 0.25], [0.5, 0.8], [0.1, 0.9]]) + 1e-3 / 3
    sites = _inside(UNIT, 300, seed=6)
    G = cpg_2d(sites, UNIT, fixed_points=fixed, max_iter=50)
    cvt = G.info["cvt"]
    assert cvt["num_fixed"] == 4 and cvt["num_free"] == 300
    first = np.r_[True, G.site_index[1:] != G.site_index[:-1]]
    site_xy = G.sites[first]
    assert np.array_equal(site_xy[:4], fixed)  # bit for bit
    assert cvt["fixed_mean_offset"] > 0 and cvt["fixed_max_offset"] >= cvt["fixed_mean_offset"]
    assert _monotone(cvt["energies"])
    assert_valid_grid(G, domain_measure=1.0)


def test_free_sites_stay_out_of_synthetic_circles():
    centres = np.array([[0.3, 0.3], [0.36, 0.3], [0.7, 0.6]])
    radii = np.array([0.05, 0.05, 0.12])
    sites = pebigrid.remove_conflict_points(_inside(UNIT, 400, seed=7), centres, radii)
    for method in ("lbfgs", "lloyd"):
        for it in (1, 4, 40):
            G = cpg_2d(sites, UNIT, max_iter=it, method=method,
                       forbidden_circles=(centres, radii))
            d = np.linalg.norm(G.sites[:, None, :] - centres[None], axis=2)
            assert np.all(d >= radii * (1 + CIRCLE_MARGIN) * (1 - 1e-12)), (method, it)
            assert _monotone(G.info["cvt"]["energies"]) or method == "lloyd"
    assert G.info["cvt"]["num_free_blocked"] > 0  # the circles hold some sites back


def test_fault_sites_fixed_and_circles_keep_conformity():
    lines = [np.array([[0.2, 0.3], [0.8, 0.6]]), np.array([[0.3, 0.8], [0.7, 0.2]])]
    F = pebigrid.surface_sites_2d(lines, 0.05, boundary=UNIT)
    bg = pebigrid.remove_conflict_points(np.random.default_rng(0).random((600, 2)),
                                         F.vertices, F.radii)
    G = cpg_2d(bg, UNIT, fixed_points=F.sites, forbidden_circles=(F.vertices, F.radii),
               max_iter=300)
    cvt = G.info["cvt"]
    assert _monotone(cvt["energies"])
    assert cvt["converged"], cvt["stop_reason"]
    assert_valid_grid(G, domain_measure=1.0)
    nf = len(F.sites)
    free = G.sites[G.site_index >= nf]
    d = np.linalg.norm(free[:, None, :] - F.vertices[None], axis=2)
    assert np.all(d >= F.radii * (1 + CIRCLE_MARGIN) * (1 - 1e-12))
    # every 1D cell of the faults is a face between its two sites
    cell = np.full(G.site_index.max() + 1, -1)
    cell[G.site_index] = np.arange(G.num_cells)
    faces = {tuple(sorted(nb)): f for f, nb in enumerate(G.neighbors.tolist()) if min(nb) >= 0}
    fn = G.face_nodes.indices.reshape(-1, 2)
    for (a, b), seg in zip(F.pairs, F.segments):
        f = faces[tuple(sorted((int(cell[a]), int(cell[b]))))]
        ends = G.nodes[fn[f]]
        v = F.vertices[seg]
        assert np.allclose(ends, v, atol=1e-9) or np.allclose(ends, v[::-1], atol=1e-9)
    q0 = pebigrid.quality(clipped_pebi_2d(np.vstack([F.sites, bg]), UNIT))
    assert pebigrid.quality(G).tpfa_centroid_error < 0.5 * q0.tpfa_centroid_error


def test_map_coordinates_give_the_same_sites_up_to_scale():
    sites = _inside(UNIT, 300, seed=8)
    G0 = cpg_2d(sites, UNIT, max_iter=30)
    G1 = cpg_2d(sites * 1e3 + 5e5, UNIT * 1e3 + 5e5, max_iter=30)
    np.testing.assert_allclose((G1.sites - 5e5) / 1e3, G0.sites, rtol=0, atol=1e-8)
    e0 = np.asarray(G0.info["cvt"]["energies"])
    e1 = np.asarray(G1.info["cvt"]["energies"])
    np.testing.assert_allclose(e1, e0 * 1e12, rtol=1e-8)
    assert G1.info["cvt"]["iterations"] == G0.info["cvt"]["iterations"]
    assert_valid_grid(G1, domain_measure=1e6)


def test_l_shaped_domain():
    sites = _inside(L_SHAPE, 600, seed=9)
    G = cpg_2d(sites, L_SHAPE, max_iter=300)
    cvt = G.info["cvt"]
    assert _monotone(cvt["energies"])
    assert cvt["free_mean_offset"] < 1e-3
    assert cvt["gradient_norms"][-1] < 1e-3 * cvt["gradient_norms"][0]
    assert cvt["num_cells_clipped_by_domain"] > 0
    assert_valid_grid(G, domain_measure=3.0)
    assert shapely.contains_xy(shapely.Polygon(L_SHAPE), *G.sites.T).all()


def test_density_gives_graded_cells():
    sites = np.random.default_rng(10).random((800, 2))
    G = cpg_2d(sites, UNIT, density=_bump, max_iter=150)
    cvt = G.info["cvt"]
    assert _monotone(cvt["energies"])
    assert cvt["free_mean_offset"] < 2e-3
    assert_valid_grid(G, domain_measure=1.0)
    vol = G.geometry.cell_volumes
    r = np.hypot(*(G.sites - 0.3).T)
    assert vol[r < 0.1].mean() < 0.4 * vol[r > 0.5].mean()
    # the uniform result has no such grading
    U = cpg_2d(sites, UNIT, max_iter=150)
    v = U.geometry.cell_volumes
    r = np.hypot(*(U.sites - 0.3).T)
    assert v[r < 0.1].mean() > 0.8 * v[r > 0.5].mean()


def test_deterministic_bit_for_bit():
    sites = _inside(L_SHAPE, 300, seed=11)
    kw = dict(max_iter=40, density=lambda x: 1.0 + x[:, 0])
    a = cpg_2d(sites, L_SHAPE, **kw)
    b = cpg_2d(sites, L_SHAPE, **kw)
    assert np.array_equal(a.sites, b.sites)
    assert np.array_equal(a.nodes, b.nodes)
    assert a.info["cvt"]["energies"] == b.info["cvt"]["energies"]
    c = cpg_2d(200, L_SHAPE, max_iter=10, seed=3)
    d = cpg_2d(200, L_SHAPE, max_iter=10, seed=3)
    e = cpg_2d(200, L_SHAPE, max_iter=10, seed=4)
    assert np.array_equal(c.sites, d.sites) and not np.array_equal(c.sites, e.sites)
    assert c.info["cvt"]["num_free"] == 200


def test_callback_progress_and_stop():
    calls = []

    def cb(it, energy, grad_norm):
        calls.append((it, energy, grad_norm))
        return it == 5

    G = cpg_2d(_inside(UNIT, 200, seed=12), UNIT, callback=cb)
    cvt = G.info["cvt"]
    assert [c[0] for c in calls] == [1, 2, 3, 4, 5]
    assert cvt["iterations"] == 5 and cvt["stop_reason"] == "callback"
    assert [c[1] for c in calls] == cvt["energies"][1:]
    assert [c[2] for c in calls] == cvt["gradient_norms"][1:]


def test_max_iter_zero_and_tol_stop():
    sites = _inside(UNIT, 100, seed=13)
    G = cpg_2d(sites, UNIT, max_iter=0)
    assert G.info["cvt"]["iterations"] == 0 and G.info["cvt"]["evaluations"] == 1
    assert np.array_equal(G.sites, sites)
    G = cpg_2d(sites, UNIT, tol=1e-2)
    cvt = G.info["cvt"]
    assert cvt["converged"] and cvt["stop_reason"] == "converged"
    assert cvt["free_mean_projected_offset"] <= 1e-2 and cvt["iterations"] < 300


@pytest.mark.parametrize("call, fragment", [
    (lambda: cvt_energy_2d([[0.5, np.nan]], UNIT), "non-finite"),
    (lambda: cvt_energy_2d([[0.5, 0.5, 0.5]], UNIT), "shape"),
    (lambda: cvt_energy_2d([[0.5, 0.5], [1.5, 0.5]], UNIT), "outside"),
    (lambda: cvt_energy_2d([[0.5, 0.5], [0.5, 0.5]], UNIT), "coincide"),
    (lambda: cvt_energy_2d([[0.5, 0.5]], UNIT, density=3.0), "callable"),
    (lambda: cvt_energy_2d([[0.5, 0.5]], UNIT, density=lambda x: -np.ones(len(x))),
     "positive"),
    (lambda: cvt_energy_2d([[0.5, 0.5]], UNIT, density=lambda x: np.full(len(x), np.nan)),
     "positive"),
    (lambda: cvt_energy_2d([[0.5, 0.5]], UNIT, density=lambda x: np.ones(3)), "one value"),
    (lambda: cvt_energy_2d([[0.5, 0.5]], [[0, 0], [1, 1], [1, 0], [0, 1]]), "intersects"),
    (lambda: cpg_2d([[0.5, 0.5]], UNIT, max_iter=-1), "max_iter"),
    (lambda: cpg_2d([[0.5, 0.5]], UNIT, max_iter=2.5), "max_iter"),
    (lambda: cpg_2d([[0.5, 0.5]], UNIT, tol=-1), "tol"),
    (lambda: cpg_2d([[0.5, 0.5]], UNIT, method="newton"), "method"),
    (lambda: cpg_2d([[0.5, 0.5]], UNIT, callback=3), "callback"),
    (lambda: cpg_2d([[0.5, 0.5]], UNIT, fixed_points=[[2.0, 0.5]]), "fixed point 0"),
    (lambda: cpg_2d([[0.5, 0.5]], UNIT, fixed_points=[[0.5, 0.5]]), "fixed point 0 and site 0"),
    (lambda: cpg_2d([[0.5, 0.5], [0.2, np.inf]], UNIT), "row 1"),
    (lambda: cpg_2d([[0.5, 0.5]], UNIT, forbidden_circles=([[0.5, 0.5]], [0.1])),
     "inside a forbidden circle"),
    (lambda: cpg_2d([[0.5, 0.5]], UNIT, forbidden_circles=([[0.1, 0.1]], [0.1, 0.2])),
     "radii"),
    (lambda: cpg_2d([[0.5, 0.5]], UNIT, forbidden_circles=([[0.1, 0.1]], [-0.1])),
     "positive"),
    (lambda: cpg_2d([[0.5, 0.5]], UNIT, forbidden_circles=[[0.1, 0.1]]), "pair"),
    (lambda: cpg_2d(np.zeros((0, 2)), UNIT), "no sites"),
    (lambda: cpg_2d([[0.5, 0.5]], UNIT, seed=1.5), "seed"),
])
def test_bad_input_raises_named_errors(call, fragment):
    # bad shapes are geometry errors, bad options option errors: both name the problem
    with pytest.raises((InvalidGeometryError, OptionError), match=fragment):
        call()
    assert issubclass(InvalidGeometryError, ValueError)


def test_module_examples():
    import pebigrid.optimize.cvt as C

    failures, _ = doctest.testmod(C, optionflags=doctest.ELLIPSIS)
    assert failures == 0
