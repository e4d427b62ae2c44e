"""Invariants of clipped 2D PEBI grids on real and adversarial geometry."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import pebigrid
from pebigrid import clipped_pebi_2d
from pebigrid.errors import InvalidGeometryError, OptionError, PebigridError
from pebigrid.testing import assert_valid_grid

DATA = Path(pebigrid.__file__).parent / "data"
UNIT = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
L_SHAPE = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float)


def _comb():
    pts = [[0.0, 0.0], [5.0, 0.0], [5.0, 3.0]]
    for k in range(5, 0, -1):
        pts += [[k - 0.3, 3.0], [k - 0.3, 0.5], [k - 0.7, 0.5], [k - 0.7, 3.0]]
    return np.array(pts[:-1] + [[0.0, 3.0]])


COMB = _comb()
BRANETS = np.array(json.loads((DATA / "branets_fault_network.json").read_text())["boundary"])
BOUNDARIES = {"unit": UNIT, "L": L_SHAPE, "comb": COMB, "branets": BRANETS}


def _random_sites(boundary, n, seed):
    x0, y0, x1, y1 = shapely.Polygon(boundary).bounds
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)])


def _lattice(n, lo=0.0, hi=1.0, centred=True):
    h = (hi - lo) / n
    x = lo + (np.arange(n) + 0.5) * h if centred else lo + np.arange(n + 1) * h
    xx, yy = np.meshgrid(x, x)
    return np.column_stack([xx.ravel(), yy.ravel()])


def assert_boundary_covered(g, boundary_xy_rings, tol=1e-11):
    """Every boundary face lies on the segment it names, and the faces of each segment
    cover it exactly (their lengths sum to the segment length)."""
    starts = np.vstack([r for r in boundary_xy_rings])
    ends = np.vstack([np.roll(r, -1, axis=0) for r in boundary_xy_rings])
    bf = g.boundary_faces
    seg = g.boundary_segment[bf]
    assert np.all(seg >= 0)
    assert np.all(g.boundary_segment[np.setdiff1d(np.arange(g.num_faces), bf)] == -1)
    scale = np.ptp(np.vstack([starts, ends]), axis=0).max()
    # node coordinates cannot be closer than their own representation allows
    scale += 1e4 * np.finfo(float).eps * np.abs(starts).max() / tol
    fn = g.face_nodes.indices.reshape(-1, 2)[bf]
    a, b = starts[seg], ends[seg]
    u = (b - a) / np.linalg.norm(b - a, axis=1)[:, None]
    for k in (0, 1):
        p = g.nodes[fn[:, k]] - a
        dist = np.abs(p[:, 0] * u[:, 1] - p[:, 1] * u[:, 0])
        assert dist.max() <= tol * scale, dist.max()
    covered = np.bincount(seg, weights=g.geometry.face_areas[bf], minlength=len(starts))
    np.testing.assert_allclose(covered, np.linalg.norm(ends - starts, axis=1),
                               rtol=1e-12, atol=tol * scale)


def _rings(boundary):
    if isinstance(boundary, shapely.Polygon):
        return [np.asarray(boundary.exterior.coords)[:-1]] + \
            [np.asarray(r.coords)[:-1] for r in boundary.interiors]
    b = np.asarray(boundary, dtype=float)
    if np.array_equal(b[0], b[-1]):
        b = b[:-1]
    return [b]


# ------------------------------------------------------------------------------- validity
@pytest.mark.parametrize("name", sorted(BOUNDARIES))
@pytest.mark.parametrize("n", [7, 300, 3000])
def test_random_sites_give_valid_grids(name, n):
    bnd = BOUNDARIES[name]
    sites = _random_sites(bnd, n, seed=n)
    g = clipped_pebi_2d(sites, bnd)
    area = shapely.Polygon(bnd).area
    assert_valid_grid(g, domain_measure=area)
    assert_boundary_covered(g, _rings(bnd))
    inside = shapely.intersects_xy(shapely.Polygon(bnd), sites[:, 0], sites[:, 1])
    # every inside site generates at least one cell, in input order
    assert np.array_equal(np.unique(g.site_index), np.flatnonzero(inside))
    assert np.all(np.diff(g.site_index) >= 0)
    assert np.array_equal(g.sites, sites[g.site_index])
    assert g.kind == "clippedPebi2D" and g.dim == 2


@pytest.mark.parametrize("name", sorted(BOUNDARIES))
def test_map_coordinates_give_the_same_topology(name):
    bnd = BOUNDARIES[name]
    sites = _random_sites(bnd, 800, seed=3)
    g1 = clipped_pebi_2d(sites, bnd)
    g2 = clipped_pebi_2d(sites * 1e4 + 1e6, bnd * 1e4 + 1e6)
    g3 = clipped_pebi_2d(sites * 1e3 - 5e5, bnd * 1e3 - 5e5)
    for g in (g2, g3):
        assert np.array_equal(g.neighbors, g1.neighbors)
        assert np.array_equal(g.face_nodes.indices, g1.face_nodes.indices)
        assert np.array_equal(g.cell_faces.indices, g1.cell_faces.indices)
        assert np.array_equal(g.boundary_segment, g1.boundary_segment)
    assert_valid_grid(g2, domain_measure=shapely.Polygon(bnd).area * 1e8)
    np.testing.assert_allclose(g2.geometry.cell_volumes, g1.geometry.cell_volumes * 1e8,
                               rtol=1e-9)


def test_same_input_gives_bit_identical_grids():
    sites = _random_sites(BRANETS, 5000, seed=11)
    g1 = clipped_pebi_2d(sites, BRANETS)
    g2 = clipped_pebi_2d(sites.copy(), BRANETS.copy())
    for name in ("nodes", "neighbors", "sites", "boundary_segment", "site_index"):
        assert np.array_equal(getattr(g1, name), getattr(g2, name))
    assert g1.nodes.tobytes() == g2.nodes.tobytes()
    assert np.array_equal(g1.cell_faces.indices, g2.cell_faces.indices)


# ---------------------------------------------------------------------------- degeneracy
@pytest.mark.parametrize("scale,offset", [(1.0, 0.0), (1e4, 1e6), (1e3, -3e5), (1e-3, 0.0)])
@pytest.mark.parametrize("n", [5, 20, 37])
def test_cartesian_lattice_gives_square_cells(n, scale, offset):
    sites = _lattice(n) * scale + offset
    g = clipped_pebi_2d(sites, UNIT * scale + offset)
    assert g.num_cells == n * n
    assert np.all(g.cell_faces.counts == 4)
    assert g.num_faces == 2 * n * (n + 1)
    assert g.num_nodes == (n + 1) ** 2
    # node coordinates carry the round-off of map coordinates (ulp of the offset)
    np.testing.assert_allclose(g.geometry.cell_volumes, (scale / n) ** 2, rtol=1e-10)
    assert_valid_grid(g, domain_measure=scale * scale)


def test_lattice_with_sites_on_the_boundary():
    sites = _lattice(10, centred=False)
    g = clipped_pebi_2d(sites, UNIT)
    assert g.num_cells == 121 and np.all(g.cell_faces.counts == 4)
    assert_valid_grid(g, domain_measure=1.0)


@pytest.mark.parametrize("n", [4, 16])
def test_lattice_in_an_l_shape(n):
    sites = _lattice(n, 0.0, 2.0)
    g = clipped_pebi_2d(sites, L_SHAPE)
    assert g.num_cells == 3 * n * n // 4
    assert np.all(g.cell_faces.counts == 4)
    assert_valid_grid(g, domain_measure=3.0)
    assert_boundary_covered(g, [L_SHAPE])


def test_rotated_lattice_and_cocircular_rings():
    th = 0.3
    rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    sites = (_lattice(15) - 0.5) @ rot.T * 0.6 + 0.5
    g = clipped_pebi_2d(sites, UNIT)
    assert np.count_nonzero(g.cell_faces.counts == 4) >= 0.5 * g.num_cells
    assert_valid_grid(g, domain_measure=1.0)
    # a site at the centre of 12 cocircular sites
    ang = np.arange(12) * np.pi / 6
    ring = 0.5 + 0.3 * np.column_stack([np.cos(ang), np.sin(ang)])
    g = clipped_pebi_2d(np.vstack([[0.5, 0.5], ring]), UNIT)
    assert g.cell_faces.counts[0] == 12
    assert_valid_grid(g, domain_measure=1.0)


def test_near_duplicate_and_duplicate_sites_are_merged():
    sites = _random_sites(UNIT, 500, seed=5)
    extra = np.vstack([sites[:20] + 1e-13, sites[20:30]])  # near and exact copies
    g = clipped_pebi_2d(np.vstack([sites, extra]), UNIT)
    assert g.num_cells == 500
    assert np.array_equal(g.site_index, np.arange(500))  # the first of each is kept
    assert g.info["num_duplicate_sites"] == 30
    assert_valid_grid(g, domain_measure=1.0)
    # Copies listed first keep their own index.
    g2 = clipped_pebi_2d(np.vstack([extra, sites]), UNIT)
    assert g2.num_cells == 500 and g2.site_index[0] == 0
    # Sites 1e-7 apart are distinct (above the tolerance) and still valid.
    g3 = clipped_pebi_2d(np.vstack([sites, sites[:5] + [1e-7, 0]]), UNIT)
    assert g3.num_cells == 505
    assert_valid_grid(g3, domain_measure=1.0)


def test_sites_outside_are_dropped_and_sites_on_the_boundary_kept():
    sites = np.array([[0.5, 0.5], [2.0, 2.0], [0.0, 0.3], [1.0, 1.0], [-1e-3, 0.5],
                      [0.25, 0.75]])
    g = clipped_pebi_2d(sites, UNIT)
    assert g.site_index.tolist() == [0, 2, 3, 5]
    assert g.info["num_sites_outside"] == 2
    assert_valid_grid(g, domain_measure=1.0)


def test_collinear_sites_single_site_and_two_sites():
    sites = np.column_stack([np.linspace(0.05, 0.95, 10), np.full(10, 0.5)])
    g = clipped_pebi_2d(sites, UNIT)
    assert g.num_cells == 10
    assert_valid_grid(g, domain_measure=1.0)
    one = clipped_pebi_2d([[0.3, 0.4]], L_SHAPE)
    assert one.num_cells == 1 and one.num_faces == 6
    assert_valid_grid(one, domain_measure=3.0)
    two = clipped_pebi_2d([[0.3, 0.4], [0.6, 0.4]], UNIT)
    assert two.num_cells == 2 and two.num_faces == 7


# -------------------------------------------------------------------- non-convex domains
def test_comb_cuts_cells_into_pieces_that_keep_their_site():
    sites = _random_sites(COMB, 30, seed=1)
    g = clipped_pebi_2d(sites, COMB)
    assert_valid_grid(g, domain_measure=shapely.Polygon(COMB).area)
    counts = np.bincount(g.site_index)
    split = np.flatnonzero(counts > 1)
    assert split.size > 0  # this seed cuts cells apart across the teeth
    assert g.info["num_split_cells"] == counts[split].sum()
    assert pebigrid.quality(g).num_split_cells == counts[split].sum()
    # every cell is one connected polygon: each node of a cell in exactly two of its faces
    for c in range(g.num_cells):
        nodes = g.face_nodes.indices.reshape(-1, 2)[g.cell_faces.row(c)].ravel()
        assert np.all(np.bincount(nodes)[np.unique(nodes)] == 2)


def test_polygon_with_holes():
    poly = shapely.Polygon(UNIT, [[[0.3, 0.3], [0.3, 0.6], [0.6, 0.6], [0.6, 0.3]],
                                  [[0.7, 0.7], [0.8, 0.7], [0.75, 0.9]]])
    sites = _random_sites(UNIT, 2000, seed=2)
    g = clipped_pebi_2d(sites, poly)
    assert_valid_grid(g, domain_measure=poly.area)
    assert_boundary_covered(g, _rings(poly))
    # no site inside a hole generates a cell
    assert not shapely.contains_xy(shapely.Polygon(poly.interiors[0]),
                                   g.sites[:, 0], g.sites[:, 1]).any()
    # edges of the holes are numbered after the outer ring
    assert set(np.unique(g.boundary_segment[g.boundary_faces])) == set(range(4 + 4 + 3))


def test_orientation_and_closing_vertex_do_not_matter():
    sites = _random_sites(BRANETS, 1000, seed=4)
    g1 = clipped_pebi_2d(sites, BRANETS)
    g2 = clipped_pebi_2d(sites, np.vstack([BRANETS, BRANETS[:1]]))
    g3 = clipped_pebi_2d(sites, BRANETS[::-1])
    assert np.array_equal(g1.neighbors, g2.neighbors)
    assert g3.num_cells == g1.num_cells
    np.testing.assert_allclose(g3.geometry.cell_volumes, g1.geometry.cell_volumes,
                               rtol=1e-10)
    assert_boundary_covered(g3, [BRANETS[::-1]])


def test_geothermal_outline_closed_clockwise():
    data = json.loads((DATA / "geothermal_reservoir_outline.json").read_text())
    bnd = np.asarray(data["boundary"], dtype=float)
    sites = _random_sites(bnd, 3000, seed=8)
    g = clipped_pebi_2d(sites, bnd)
    assert_valid_grid(g, domain_measure=shapely.Polygon(bnd).area)
    assert_boundary_covered(g, _rings(bnd))


# ---------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("boundary,message", [
    ([[0, 0], [1, 0]], "at least 3"),
    ([[0, 0], [1, 1], [1, 0], [0, 1]], "intersects itself"),
    ([[0, 0], [1, 0], [np.nan, 1]], "non-finite"),
    ([[0, 0], [1, 0], [1, 0], [0, 1]], "zero-length edge"),
    ([[0, 0], [1, 0], [2, 0]], "zero area"),
    ([[0, 0, 0], [1, 0, 0], [1, 1, 0]], "shape"),
    (shapely.MultiPolygon([shapely.box(0, 0, 1, 1), shapely.box(2, 2, 3, 3)]),
     "MultiPolygon"),
    ("not a polygon", "numeric"),
])
def test_bad_boundary_raises_a_clear_error(boundary, message):
    with pytest.raises(InvalidGeometryError, match=message):
        clipped_pebi_2d([[0.5, 0.5]], boundary)


@pytest.mark.parametrize("sites,kwargs,message", [
    ([[0.5, np.inf]], {}, "non-finite"),
    ([[0.5, 0.5, 0.5]], {}, "shape"),
    ([[3.0, 3.0]], {}, "none of the 1 sites"),
    (np.zeros((0, 2)), {}, "none of the 0 sites"),
    ([[0.5, 0.5]], {"snap_tol": -1.0}, "snap_tol"),
    ([[0.5, 0.5]], {"duplicate_tol": np.nan}, "duplicate_tol"),
])
def test_bad_sites_raise_a_clear_error(sites, kwargs, message):
    with pytest.raises((OptionError, InvalidGeometryError), match=message):
        clipped_pebi_2d(sites, UNIT, **kwargs)


def test_errors_are_value_errors():
    assert issubclass(InvalidGeometryError, PebigridError)
    assert issubclass(PebigridError, ValueError)


# ------------------------------------------------------------------- property-based tests
@st.composite
def star_polygons(draw):
    """Random simple (star-shaped) polygons with 3-24 vertices, at random scale/offset."""
    k = draw(st.integers(3, 24))
    ang = np.sort(np.array(draw(st.lists(st.floats(0, 2 * np.pi, exclude_max=True),
                                         min_size=k, max_size=k, unique=True))))
    if np.min(np.diff(np.r_[ang, ang[0] + 2 * np.pi])) < 1e-3 or ang[-1] - ang[0] < np.pi:
        ang = np.linspace(0, 2 * np.pi, k, endpoint=False)
    rad = np.array(draw(st.lists(st.floats(0.2, 1.0), min_size=k, max_size=k)))
    poly = np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])
    scale = draw(st.sampled_from([1.0, 1e3, 1e-2]))
    offset = draw(st.sampled_from([0.0, 1e5, -7e5]))
    return poly * scale + offset


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(star_polygons(), st.integers(1, 400), st.integers(0, 2**31 - 1),
       st.booleans())
def test_property_random_polygons_and_sites(poly, n, seed, snap_to_lattice):
    shp = shapely.Polygon(poly)
    if not shp.is_valid or shp.area <= 0:
        return
    sites = _random_sites(poly, n, seed)
    if snap_to_lattice:  # provoke cocircular sites and duplicates
        x0, y0, x1, y1 = shp.bounds
        h = max(x1 - x0, y1 - y0) / 12
        sites = np.round((sites - [x0, y0]) / h) * h + [x0, y0]
    inside = shapely.intersects_xy(shp, sites[:, 0], sites[:, 1])
    if not inside.any():
        with pytest.raises(InvalidGeometryError):
            clipped_pebi_2d(sites, poly)
        return
    g = clipped_pebi_2d(sites, poly)
    # a polygon 0.02 across at an offset of 7e5 has coordinates good to ~1e-8 of its
    # size: the linear-pressure solve is as exact as the coordinates allow
    x0, y0, x1, y1 = shp.bounds
    resolution = np.finfo(float).eps * np.abs(poly).max() / max(x1 - x0, y1 - y0)
    assert_valid_grid(g, domain_measure=shp.area, tpfa_tol=max(1e-8, 1e3 * resolution))
    assert_boundary_covered(g, [poly])


@pytest.mark.parametrize("snap", [False, True])
def test_strongly_clustered_sites(snap):
    """3000 sites in 1e-4 of the area (more than 1024 in one bucket: the k-nearest
    fallback with the vertex certificate), with and without lattice snapping."""
    rng = np.random.default_rng(4)
    sites = np.vstack([0.3 + 0.01 * rng.random((3000, 2)), rng.random((200, 2))])
    if snap:
        sites = np.round(sites * 4000) / 4000  # cocircular quadruples and duplicates
    from pebigrid.geometry.polygons import as_boundary
    from pebigrid.voronoi.clipped_2d import Buckets, Hull

    assert Buckets(sites - 0.5, Hull(as_boundary(UNIT), np.array([0.5, 0.5]))).clustered
    g = clipped_pebi_2d(sites, UNIT)
    assert_valid_grid(g, domain_measure=1.0)
    assert g.num_cells == len(np.unique(sites, axis=0))


FAULT_PAIRS = Path(__file__).parent / "data" / "clipped2d_fault_pairs_239.npy"


def _site_pairs(g):
    """Neighbouring sites (input indices) of every interior face."""
    inner = g.neighbors[(g.neighbors >= 0).all(axis=1)]
    return set(map(tuple, np.sort(g.site_index[inner], axis=1).tolist()))


def test_fault_pair_sites_in_map_coordinates():
    """Regression: 239 sites of a fault sweep in a 1000 m square at 5e5 (pairs of sites
    1e-4 of the domain apart about 1D cells, so nearly cocircular quadruples).  The cell
    of a third site saw the pair's bisectors meet at a tiny angle and dropped a 5e-12 edge
    the pair's cells kept; their vertices were not flagged alike, so the face did not
    match ("unmatched interior face between sites 5 and 36")."""
    X = np.load(FAULT_PAIRS)
    g = clipped_pebi_2d(X, UNIT * 1e3 + 5e5)
    assert_valid_grid(g, domain_measure=1e6)
    u = clipped_pebi_2d((X - 5e5) / 1e3, UNIT)
    assert_valid_grid(u, domain_measure=1.0)
    assert np.array_equal(g.site_index, u.site_index)
    assert _site_pairs(g) == _site_pairs(u)


@pytest.mark.parametrize("clustered", [False, True])
def test_fault_pair_sites_at_any_offset_and_scale(clustered, monkeypatch):
    """The same sites (those inside the square: three lie outside by 2e-11, which is on
    the boundary at 5e5 with a 1 m square, where coordinates resolve only 1e-10) under
    several offsets and scales, through the bucket kernel and the k-nearest fallback:
    always a valid grid with the same topology."""
    if clustered:
        from pebigrid.voronoi.clipped_2d import Buckets

        monkeypatch.setattr(Buckets, "clustered", property(lambda self: True))
    P = (np.load(FAULT_PAIRS) - 5e5) / 1e3
    P = P[((P >= 0.0) & (P <= 1.0)).all(axis=1)]
    ref = clipped_pebi_2d(P, UNIT)
    assert_valid_grid(ref, domain_measure=1.0)
    assert ref.num_cells == len(P)
    for scale, offset in [(1e3, 5e5), (1.0, 5e5), (1e3, 0.0), (1e-3, 0.0), (7.3, -2e4)]:
        g = clipped_pebi_2d(P * scale + offset, UNIT * scale + offset)
        assert_valid_grid(g, domain_measure=scale * scale)
        assert np.array_equal(g.site_index, ref.site_index)
        assert _site_pairs(g) == _site_pairs(ref), (scale, offset)


@pytest.mark.parametrize("shift", [0.0, 5e5])
def test_cell_touching_the_boundary_at_one_point_clustered(shift):
    # A hexagonal lattice whose rows alternate 0.5 and 1 spacing from x = 0: three sites'
    # circumcentre lies on the boundary, where one cell touches it at a point and its
    # neighbours have a vertex named by two sites and the boundary edge.  With a cluster
    # of 1500 sites (k-nearest path) the two names were not merged: "unmatched interior
    # face" (dense random network, seed 42 of the sweep)
    s = 0.02
    rows = []
    for j in range(int(1 / (s * np.sqrt(3) / 2)) + 1):
        x = np.arange(0.01 if j % 2 == 0 else 0.02, 1.0, s)
        rows.append(np.column_stack([x, np.full(x.size, 0.01 + j * s * np.sqrt(3) / 2)]))
    pts = np.vstack(rows)
    pts = pts[pts[:, 1] < 1]
    cluster = 0.5 + np.random.default_rng(1).random((1500, 2)) * 1e-3
    for P in (pts, np.vstack([pts, cluster])):
        G = clipped_pebi_2d(P * 1.0 + shift, [[shift, shift], [1 + shift, shift],
                                              [1 + shift, 1 + shift], [shift, 1 + shift]])
        assert_valid_grid(G, domain_measure=1.0)
        assert G.num_cells == len(P)


def test_degenerate_vertex_named_alike_in_both_cells():
    # Four sites, two 1.2e-3 apart, in map coordinates (from dense random network 66):
    # the lowest site's cell names their near-degenerate vertex otherwise, so the other
    # two cells each made a vertex of the same name; only one of them was flagged for the
    # tolerance merge, and their common face lost its twin ("unmatched interior face")
    sites = [[500720.08065408166, 500688.5011710886], [500719.2600519796, 500687.70777905255],
             [500719.48032789974, 500687.5301673237], [500720.0817025466, 500688.5003256958]]
    box = [[5e5, 5e5], [501000.0, 5e5], [501000.0, 501000.0], [5e5, 501000.0]]
    G = clipped_pebi_2d(sites, box)
    assert_valid_grid(G, domain_measure=1e6)
    assert G.num_cells == 4
