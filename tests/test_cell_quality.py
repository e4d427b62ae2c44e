"""Cells a simulator accepts: the size field, the graded background, joined gaps, merged
wedges, convex corners -- and the bounds on the chapter's cases."""

from __future__ import annotations

import functools
import warnings

import numpy as np
import pytest
import shapely

import pebigrid
from pebigrid.geometry.gaps import join_gaps_2d
from pebigrid.geometry.polygons import as_boundary
from pebigrid.checks.metrics import (
    cell_elongations,
    neighbour_volume_ratios,
    nonconvex_cells,
)
from pebigrid.sites.background import lattice_sites
from pebigrid.sites.size_field import SizeField
from pebigrid.testing import assert_face_conformity, assert_valid_grid, example_grid_2d

EX13 = [np.array([[0.2, 0.2], [0.7, 0.05]]), np.array([[0.2, 0.05], [0.7, 0.2]]),
        np.array([[0.1, 0.4], [0.6, 0.6]]), np.array([[0.1, 0.7], [0.45, 0.7], [0.55, 0.3]])]
WELLS = [np.array([[0.1, 0.6], [0.2, 0.6], [0.3, 0.5], [0.4, 0.3]]), np.array([[0.8, 0.8]])]
UNIT = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
L_SHAPE = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], float)


def _quiet(fn, *a, **k):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*a, **k)


# ----------------------------------------------------------------------------- measures
def test_elongation_and_ratios_of_simple_grids():
    G = example_grid_2d(3, 2)                 # unit squares
    assert np.allclose(cell_elongations(G), 2.0 / (8 / (3 * np.sqrt(3))))
    assert np.all(neighbour_volume_ratios(G) == 1.0)
    assert not nonconvex_cells(G).any()
    # a regular hexagonal cell (the interior one of a hexagonal lattice) has elongation 1
    s = 1.0
    pts = [(i * s + (j % 2) * s / 2, j * s * np.sqrt(3) / 2) for i in range(-3, 4)
           for j in range(-3, 4)]
    H = pebigrid.clipped_pebi_2d(pts, [[-10, -10], [10, -10], [10, 10], [-10, 10]])
    centre = np.argmin(np.linalg.norm(H.sites, axis=1))
    assert cell_elongations(H)[centre] == pytest.approx(1.0)


def test_nonconvex_cells_at_a_reflex_corner_and_convex_corners():
    rng = np.random.default_rng(3)
    sites = rng.random((300, 2)) * 2
    G = pebigrid.clipped_pebi_2d(sites, L_SHAPE)
    assert nonconvex_cells(G).sum() >= 1          # the cell at (1, 1) wraps the corner
    C = pebigrid.clipped_pebi_2d(sites, L_SHAPE, convex_corners=True)
    assert not nonconvex_cells(C).any()
    assert C.info["num_corner_sites"] == 2
    assert_valid_grid(C, domain_measure=3.0)
    # the given sites inside the domain keep their cells
    inside = np.flatnonzero(shapely.contains_xy(shapely.Polygon(L_SHAPE), *sites.T))
    assert set(inside.tolist()) <= set(C.site_index.tolist())


def test_quality_report_has_the_shape_fields():
    G = _quiet(pebigrid.pebi_grid_2d, 0.1, (1, 1), face_constraints=EX13[:2])
    q = pebigrid.quality(G)
    assert q.cell_size == 0.1                     # recorded by the builder
    assert q.max_elongation == pytest.approx(cell_elongations(G).max())
    assert q.max_neighbour_volume_ratio == pytest.approx(neighbour_volume_ratios(G).max())
    assert q.min_cell_volume_relative == pytest.approx(
        G.geometry.cell_volumes.min() / 0.01)
    assert len(q.worst_elongation_at) == 2 and q.num_nonconvex_cells == 0
    assert "max_elongation" in q.to_markdown()


# --------------------------------------------------------------------------- size field
def test_size_field_is_the_exact_cone_minimum_and_gradation_limited():
    rng = np.random.default_rng(0)
    src = rng.random((300, 2)) * 10
    hs = 0.05 + rng.random(300) * 2 ** rng.integers(0, 6, 300) * 0.1
    f = SizeField(1.5, 0.25, src, hs)
    x = rng.random((2000, 2)) * 12 - 1
    exact = np.minimum(1.5, (hs[None] + 0.25 * np.linalg.norm(
        x[:, None] - src[None], axis=2)).min(axis=1))
    got = f(x)
    # examined per size class among the nearest few sources: never below the truth, and
    # equal to it but for a rare far, much smaller source
    assert np.all(got >= exact - 1e-12)
    assert np.mean(np.isclose(got, exact)) > 0.99
    # gradation: |h(x) - h(y)| <= g |x - y| (up to the rare miss above)
    y = x + rng.normal(size=x.shape) * 0.05
    slope = np.abs(f(y) - got) / np.linalg.norm(y - x, axis=1)
    assert np.quantile(slope, 0.99) <= 0.25 + 1e-9


def test_size_field_gradient_matches_differences():
    f = SizeField(1.0, 0.2, [[0.0, 0.0]], [0.1])
    x = np.array([[1.0, 2.0], [0.5, -0.3]])
    h, g = f.gradient(x)
    d = 1e-6
    fd = np.column_stack([(f(x + [d, 0]) - f(x - [d, 0])) / (2 * d),
                          (f(x + [0, d]) - f(x - [0, d])) / (2 * d)])
    np.testing.assert_allclose(g, fd, atol=1e-6)


def test_lattice_sites_follow_the_field():
    P = shapely.box(0, 0, 1, 1)
    uniform = lattice_sites(P, SizeField(0.1, 0.25), 0.1)
    assert uniform.regular.all()                 # the triangular lattice itself
    d = np.sort(np.linalg.norm(uniform.points[:, None] - uniform.points[None], axis=2),
                axis=1)[:, 1]
    assert np.allclose(d, 0.1)
    f = SizeField(0.1, 0.25, [[0.5, 0.5]], [0.01])
    b = lattice_sites(P, f, 0.1)
    # the number of sites matches the field's density 2 / (sqrt(3) h^2) to a few percent
    g = np.linspace(0, 1, 401)
    X, Y = np.meshgrid(0.5 * (g[1:] + g[:-1]), 0.5 * (g[1:] + g[:-1]))
    h = f(np.column_stack([X.ravel(), Y.ravel()]))
    expected = np.sum(2 / (np.sqrt(3) * h ** 2)) / h.size
    assert abs(len(b.points) / expected - 1) < 0.08
    # and the same call gives the same sites (no randomness)
    assert np.array_equal(b.points, lattice_sites(P, f, 0.1).points)
    q = lattice_sites(P, f, 0.1, kind="square")
    assert len(q.points) > len(lattice_sites(P, SizeField(0.1, 0.25), 0.1, kind="square").points)


# ------------------------------------------------------------------------------- gaps
def test_join_gaps_extends_trims_and_snaps():
    bnd = as_boundary(UNIT)
    lines = [np.array([[0.5, 0.2], [0.5, 0.8]]),          # the target
             np.array([[0.1, 0.5], [0.49, 0.5]]),         # stops 0.01 short of it
             np.array([[0.52, 0.3], [0.9, 0.3]]),         # starts 0.02 past it... no:
             np.array([[0.2, 0.9], [0.2, 0.995]])]        # stops 0.005 short of the top
    lines[2] = np.array([[0.9, 0.3], [0.48, 0.3]])        # runs 0.02 past the target
    out, joins = join_gaps_2d(lines, bnd, 0.05)
    what = {(j.constraint, j.end): (j.action, j.target) for j in joins}
    assert what[(1, 1)] == ("extended", "face_constraints[0]")
    assert what[(2, 1)] == ("trimmed", "face_constraints[0]")
    assert what[(3, 1)] == ("extended", "boundary")
    np.testing.assert_allclose(out[1][-1], [0.5, 0.5])
    np.testing.assert_allclose(out[2][-1], [0.5, 0.3])
    np.testing.assert_allclose(out[3][-1], [0.2, 1.0])
    # the junction points are vertices of the target now
    assert any(np.allclose(v, [0.5, 0.5]) for v in out[0])
    assert any(np.allclose(v, [0.5, 0.3]) for v in out[0])
    # the input is untouched, and a zero tolerance joins nothing
    assert lines[1][-1, 0] == 0.49
    assert join_gaps_2d(lines, bnd, 0.0)[1] == []
    # beyond the tolerance nothing moves
    assert join_gaps_2d(lines, bnd, 0.004)[1] == []


def test_join_gaps_moves_an_end_on_the_outline_onto_a_corner_beside_it():
    # a fault ending on the top side 2.6e-4 from the corner (1, 1) (random 25-fracture
    # network seed 6): cells of 4e-7 h^2 there; now it ends at the corner
    bnd = as_boundary(UNIT)
    fault = np.array([[0.655, 0.961], [0.99974, 1.0]])
    out, joins = join_gaps_2d([fault], bnd, 0.01)
    assert [(j.action, j.target) for j in joins] == [("snapped", "boundary")]
    assert out[0][-1].tolist() == [1.0, 1.0] and out[0][0].tolist() == fault[0].tolist()
    assert joins[0].gap == pytest.approx(2.6e-4)
    # farther from the corner than the tolerance, or than a quarter of the last segment
    # (the end would turn too much): left alone
    assert join_gaps_2d([fault], bnd, 1e-4)[1] == []
    short = np.array([[0.7, 0.9], [0.99935, 0.9995], [0.99974, 1.0]])
    assert join_gaps_2d([short], bnd, 0.01)[1] == []
    # an end where another fault meets it stays (moving one line would open the
    # junction), and so does an end already on a corner (not moved to the next one)
    pair = [fault, np.array([[0.99974, 1.0], [0.9, 0.5]])]
    assert join_gaps_2d(pair, bnd, 0.01)[1] == []
    fine = as_boundary([[0, 0], [1, 0], [1, 0.995], [1, 1], [0, 1]])
    assert join_gaps_2d([np.array([[0.5, 0.5], [1.0, 0.995]])], fine, 0.01)[1] == []


def test_join_gaps_moves_an_end_short_of_a_corner_onto_it():
    # Branets fault 1 ends 1.6 m short of a corner of the outline, at 0.45 of the
    # tolerance: a new 1.6 m segment there (turning by 25 degrees) needed cells of
    # 0.007 h^2; its end vertex moves onto the corner instead (its last segment turns
    # by 1.5 degrees)
    bnd = as_boundary(UNIT)
    fault = np.array([[0.5, 0.6], [0.97, 0.97]])
    out, joins = join_gaps_2d([fault], bnd, 0.1)
    assert [(j.action, j.target) for j in joins] == [("snapped", "boundary")]
    assert out[0].tolist() == [[0.5, 0.6], [1.0, 1.0]]
    # farther than a quarter of the last segment: a new segment, the end stays
    far = np.array([[0.9, 0.92], [0.97, 0.97]])
    out, joins = join_gaps_2d([far], bnd, 0.1)
    assert joins[0].action == "extended" and len(out[0]) == 3
    assert out[0][1].tolist() == [0.97, 0.97]


def test_join_gaps_moves_an_end_onto_a_nearby_end_instead_of_turning():
    # random 25-fracture network seed 0 (h = 0.05): fault 8 ends 0.0095 from where fault
    # 23 starts.  A new 0.0095 segment there turned by 18 degrees (a V with cells of
    # 0.006 h^2 in the network, 0.013 h^2 alone); moving the end vertex turns it by 0.6
    f8 = np.array([[0.0628, 0.6149], [0.2074, 0.8281]])
    f23 = np.array([[0.2101, 0.8372], [0.0, 0.8901]])
    out, joins = join_gaps_2d([f8, f23], as_boundary(UNIT), 0.0125)
    (j,) = joins
    assert (j.constraint, j.end, j.target) == (0, 1, "face_constraints[1]")
    assert out[0].tolist() == [f8[0].tolist(), f23[0].tolist()]
    G = pebigrid.pebi_grid_2d(0.05, (1, 1), face_constraints=[f8, f23])
    q = pebigrid.quality(G, cell_size=0.05)
    assert q.max_neighbour_volume_ratio < 3.0 and q.min_cell_volume_relative > 0.02


def test_join_gaps_cuts_stubs_back_and_keeps_off_the_target():
    """Regressions of the random sweep (issue 15): a stub poking 1e-4 into the domain
    (seed 61), a landing point snapped along the outline onto a crossing 6.75 m away
    while the gap was 1 mm (seed 2), and an end trimmed back onto the far end of a
    segment it then overlapped (dense seed 24)."""
    bnd = as_boundary(UNIT)
    stub = np.array([[1e-4, 0.57], [-0.0145, 0.47], [0.06, 0.4], [0.3, 0.1]])
    out, joins = join_gaps_2d([stub], bnd, 0.03)
    assert [(j.action, j.target) for j in joins] == [("trimmed", "boundary")]
    assert out[0][-1].tolist() == stub[-1].tolist() and out[0][0][0] == 0.0
    assert np.hypot(*(out[0][0] - stub[0])) == pytest.approx(joins[0].gap)
    # 1 mm short of the outline, 6.75 m beside where another fault leaves it (h = 30):
    # joined straight ahead, not along the outline onto that crossing
    near = np.array([[168.5, 525.4], [0.00091, 633.18]])
    leaving = np.array([[101.955, 655.769], [-90.2465, 600.465]])
    out, joins = join_gaps_2d([near, leaving], as_boundary(UNIT * 1000), 7.5)
    (j,) = joins
    assert j.action == "extended" and j.gap < 0.002
    seg = out[0][-1] - out[0][-2]
    assert abs(seg[1]) < abs(seg[0])                    # not laid along x = 0
    # a fault moved 4.5 onto a vertex of another, whose own end then crosses it right
    # there: trimmed to that junction, not onto the far end of the new segment
    l6 = np.array([[500501.7808411, 500237.50937568], [500700.87338448, 500218.47889559]])
    l32 = np.array([[500502.92438805, 500243.17888515], [500414.11135932, 500197.2197084]])
    out, joins = join_gaps_2d([l6, l32], None, 7.5)
    assert [j.action for j in joins] == ["moved", "trimmed"]
    assert joins[0].point == joins[1].point
    overlap = shapely.LineString(out[0]).intersection(shapely.LineString(out[1]))
    assert overlap.geom_type == "Point"


def test_builders_join_gaps_and_report_them():
    faults = [[[0.5, 0.0], [0.5, 1.0]], [[0.0, 0.5], [0.495, 0.5]]]
    G = _quiet(pebigrid.pebi_grid_2d, 0.05, (1, 1), face_constraints=faults)
    (j,) = [j for j in G.info["joined_gaps"] if j["constraint"] == 1]
    assert j["action"] == "extended" and j["target"] == "face_constraints[0]"
    assert_face_conformity(G, G.info["joined_face_constraints"], boundary=UNIT)
    # two compartments on the side of the T: the junction is exact
    assert len(np.unique(pebigrid.compartments(G))) == 3
    K = _quiet(pebigrid.pebi_grid_2d, 0.05, (1, 1), face_constraints=faults, join_gaps=0)
    assert K.info["joined_gaps"] == [] and "joined_face_constraints" not in K.info
    assert_face_conformity(K, faults, boundary=UNIT)
    assert K.geometry.cell_volumes.min() < G.geometry.cell_volumes.min()


# ---------------------------------------------------------------------- merged wedges
def test_acute_crossing_shares_one_site_per_wedge():
    a = np.radians(30.0)
    lines = [[[0.2, 0.5], [0.8, 0.5]],
             [[0.5 - 0.3 * np.cos(a), 0.5 - 0.3 * np.sin(a)],
              [0.5 + 0.3 * np.cos(a), 0.5 + 0.3 * np.sin(a)]]]
    F = pebigrid.surface_sites_2d(lines, 0.05, boundary=UNIT)
    shared = F.site_circles[:, 2] >= 0
    assert shared.sum() == 2                     # one per acute wedge of the X
    G = _quiet(pebigrid.pebi_grid_2d, 0.05, (1, 1), face_constraints=lines)
    assert_face_conformity(G, lines, boundary=UNIT)
    # the apex cells span the whole 30-degree wedge: elongation about 1.3 / sin(30)
    assert cell_elongations(G).max() < 1.3 / np.sin(a) * 1.15


def test_narrow_wedge_gets_a_ladder_of_cells_spanning_it():
    # an 18-degree Y: beyond the shared apex site, one row of rung sites (each on two
    # circles of each arm) while the wedge is narrower than a cell -- not two rows of
    # half-width cells -- and the faults still exact
    a = np.radians(18.0)
    lines = [[[0.1, 0.5], [0.9, 0.5]],
             [[0.3, 0.5], [0.3 + 0.6 * np.cos(a), 0.5 + 0.6 * np.sin(a)]]]
    F = pebigrid.surface_sites_2d(lines, 0.05, boundary=UNIT)
    rungs = (F.site_circles >= 0).all(axis=1)
    assert rungs.sum() >= 3
    rel = F.sites[rungs] - [0.3, 0.5]
    ang = np.arctan2(rel[:, 1], rel[:, 0])
    assert np.all((ang > 0) & (ang < a))         # inside the wedge
    for site in np.flatnonzero(rungs):           # on its four circles
        v = F.site_circles[site]
        assert np.allclose(np.linalg.norm(F.vertices[v] - F.sites[site], axis=1),
                           F.radii[v], rtol=1e-9)
    G = _quiet(pebigrid.pebi_grid_2d, 0.05, (1, 1), face_constraints=lines)
    assert_face_conformity(G, lines, boundary=UNIT)
    q = pebigrid.quality(G, cell_size=0.05)
    # the apex cell is a triangle, 1.3 / sin(18 deg) = 4.2; the rungs are better shaped
    assert q.max_elongation < 1.3 / np.sin(a) * 1.1
    assert q.min_cell_volume_relative > 0.05 and q.num_nonconvex_cells == 0


@pytest.mark.parametrize("start", [0.3, 0.0])      # on the side x = 0, at a corner
def test_fault_meeting_the_boundary_at_an_acute_angle_gets_a_ladder(start):
    # a fault leaving the side x = 0 at 15 degrees: in the wedge between them one row of
    # cells, each with a face on the fault and one on the boundary, instead of cells
    # squeezed between the fault's sites and the outline
    a = np.radians(15.0)
    fault = [[0.0, start], [0.6 * np.sin(a), start + 0.6 * np.cos(a)]]
    G = _quiet(pebigrid.pebi_grid_2d, 0.05, (1, 1), face_constraints=[fault])
    assert_face_conformity(G, [fault], boundary=UNIT)
    N, fcen, cc = G.neighbors, G.geometry.face_centroids, G.geometry.cell_centroids
    cells = np.unique(N[G.face_constraint >= 0].ravel())
    cells = cells[cells >= 0]
    d = np.subtract(fault[1], fault[0])
    wedge = cells[(d[0] * (cc[cells, 1] - start) - d[1] * cc[cells, 0] > 0) &
                  (cc[cells, 1] < start + 0.15)]
    on_side = np.unique(N[(N < 0).any(axis=1) & (np.abs(fcen[:, 0]) < 1e-12)].max(axis=1))
    assert len(wedge) >= 4 and np.isin(wedge, on_side).all()
    q = pebigrid.quality(G, cell_size=0.05)
    # the apex cell is a triangle, 1.3 / sin(15 deg) = 5.0
    assert q.max_elongation < 1.3 / np.sin(a) * 1.05
    assert q.min_cell_volume_relative > 0.05 and q.num_nonconvex_cells == 0


def test_node_arms_do_not_shrink_their_own_node():
    # a Y junction: node 0 (size 6) with two arms whose vertices are small because the
    # arms face each other; a foreign vertex near the node keeps its own size
    from pebigrid.builders.pebi_2d import _node_arm_sources

    V = np.array([[0, 0], [-5, 0], [2, 0.4], [4, 0.8], [2, -0.4], [4, -0.8], [0.5, 3.0]],
                 float)
    S = np.array([[0, 1], [0, 2], [2, 3], [0, 4], [4, 5]])
    own = np.array([6.0, 6.0, 0.8, 1.5, 0.8, 1.5, 0.3])
    out = _node_arm_sources(V, S, own, 0.25)
    d = np.linalg.norm(V - V[0], axis=1)
    arms = [2, 3, 4, 5]
    assert np.allclose(out[arms], np.maximum(own[arms], 6.0 - 0.25 * d[arms]))
    assert out[6] == own[6] and out[0] == 6.0
    # the graded field at the node is then the node's own size, not that of its arms
    f = SizeField(100.0, 0.25, V[:6], out[:6])
    assert f(V[:1])[0] == pytest.approx(6.0)


def test_march_leaves_no_sliver_before_a_stop():
    # a locked walk from a node grading up (g = 0.25) that runs into a mandatory vertex
    # (a stop) used to end a fifth of the local size short of it: the last 1D cell was
    # a sliver beside full-size ones (Branets, fault 7's bend at (295, -343))
    from pebigrid.sites.face_sites import _march

    worst = np.inf
    for sB in np.linspace(15.0, 60.0, 400):
        s = np.linspace(0.0, sB, 50)
        h = 2.0 + 0.25 * s
        p = _march(s, h, 0.0, sB, (sB, s, h), None, sB)
        assert p[0] == 0.0 and p[-1] == sB and (np.diff(p) > 0).all()
        worst = min(worst, (np.diff(p) / np.interp(p[1:], s, h)).min())
    assert worst > 0.25


def test_flat_reflex_corner_beside_a_fault_circle_gets_two_sites():
    # a reflex corner of 181 degrees with a fault vertex's circle over the equal split
    from pebigrid.sites.corner_sites import reflex_corner_sites, reflex_corners

    dip = np.tan(np.radians(0.5)) * 50
    bnd = as_boundary([[0, 0], [100, 0], [100, 50], [50, 50 - dip], [0, 50]])
    P, D, A = reflex_corners(bnd)
    assert len(P) == 1 and np.degrees(A[0]) == pytest.approx(181, abs=0.01)
    avoid = P + [[0.0, -9.0]]          # straight below the corner, inside the domain
    radii = np.array([7.8])
    cs = reflex_corner_sites(bnd, 25.0, avoid=avoid, avoid_radii=radii)
    assert len(cs.skipped) == 0 and len(cs.sites) == 2
    assert np.all(np.linalg.norm(cs.sites - avoid, axis=1) > radii)
    # the face between the two cells runs through the corner, inside the domain, and
    # leaves each cell at most 150 degrees of the corner
    t = np.sort((np.arctan2(*(cs.sites - P).T[::-1]) - np.arctan2(D[0, 1], D[0, 0]))
                % (2 * np.pi))
    mid = np.degrees(t.mean())
    assert np.degrees(A[0]) - 150 <= mid <= 150
    assert shapely.contains_xy(bnd.polygon, cs.sites[:, 0], cs.sites[:, 1]).all()


def test_reflex_corner_next_to_a_fault_site_is_paired_with_it():
    # a fault's site 2 m from a flat reflex corner leaves no room for a corner circle:
    # one new site as far from the corner makes it a Voronoi vertex of two convex cells
    from pebigrid.sites.corner_sites import reflex_corner_sites, reflex_corners

    dip = np.tan(np.radians(0.5)) * 50
    bnd = as_boundary([[0, 0], [100, 0], [100, 50], [50, 50 - dip], [0, 50]])
    P, D, A = reflex_corners(bnd)
    a = P[0] + 2.0 * np.array([np.cos(np.radians(-60)), np.sin(np.radians(-60))])
    vertex = P[0] + [-14.0, -10.0]
    cs = reflex_corner_sites(bnd, 25.0, avoid=np.vstack([a, vertex]),
                             avoid_radii=np.array([0.0, 12.0]))
    assert len(cs.skipped) == 0 and len(cs.sites) == 1
    b = cs.sites[0]
    assert np.linalg.norm(b - P[0]) == pytest.approx(2.0)
    assert np.linalg.norm(b - vertex) > 12.0
    assert cs.radii[0] == pytest.approx(2.0)
    # the corner is then a point of the face between a and b (their bisector), which
    # leaves each cell at most 150 degrees of the corner: the face's direction into the
    # domain, measured from the corner's leaving edge
    u = (b - a) / np.linalg.norm(b - a)
    assert abs(np.dot(P[0] - 0.5 * (a + b), u)) < 1e-9
    along = np.array([-u[1], u[0]])
    if not shapely.contains_xy(bnd.polygon, *(P[0] + 1e-3 * along)):
        along = -along
    ang = np.degrees((np.arctan2(along[1], along[0]) - np.arctan2(D[0, 1], D[0, 0]))
                     % (2 * np.pi))
    assert np.degrees(A[0]) - 150 <= ang <= 150


# ---------------------------------------------------------------------------- corners
@pytest.mark.parametrize("builder", ["pebi", "composite"])
def test_conforming_builders_give_convex_cells_at_reflex_corners(builder):
    fn = pebigrid.pebi_grid_2d if builder == "pebi" else pebigrid.composite_pebi_grid_2d
    fault = [[[0.2, 0.3], [1.7, 0.6]]]
    G = _quiet(fn, 0.15, boundary=L_SHAPE, face_constraints=fault)
    assert G.info["num_corner_sites"] == 2
    assert not nonconvex_cells(G).any()
    assert_valid_grid(G, domain_measure=3.0)
    N = _quiet(fn, 0.15, boundary=L_SHAPE, face_constraints=fault, convex_corners=False)
    assert N.info["num_corner_sites"] == 0


# ----------------------------------------------------------- the chapter's cases, bounds
def _branets(**kw):
    ex = pebigrid.load_example("branets")
    h = float(ex["boundary"].max() / 50)
    return _quiet(pebigrid.pebi_grid_2d, h, boundary=ex["boundary"],
                  face_constraints=ex["faults"], **kw), h


def _geothermal():
    ex = pebigrid.load_example("geothermal")
    return _quiet(pebigrid.pebi_grid_2d, 25.0, boundary=ex["boundary"],
                  face_constraints=ex["faults"], cell_constraints=ex["wells"],
                  interpolate_fc=True, cc_factor=0.2, cc_refinement=True, cc_eps=100.0), 25.0


CASES = {
    "ex13-pebi": lambda: (_quiet(pebigrid.pebi_grid_2d, 0.05, (1, 1), face_constraints=EX13),
                          0.05),
    "ex13-composite": lambda: (_quiet(pebigrid.composite_pebi_grid_2d, 0.05, (1, 1),
                                      face_constraints=EX13), 0.05),
    "fig112": lambda: (_quiet(pebigrid.pebi_grid_2d, 0.06, (1, 1), face_constraints=EX13,
                              cell_constraints=WELLS, cc_refinement=True, cc_factor=0.2),
                       0.06),
    "branets-exact": lambda: _branets(),
    "branets-interpolate": lambda: _branets(interpolate_fc=True),
    "geothermal": _geothermal,
}
# measured: elongation, neighbour ratio, smallest / h^2 -- the bounds leave ~15% margin,
# except the neighbour ratios of Branets (3.68 exact, 3.36 interpolate_fc since cells
# next to a much smaller one are split) and 1.6.6 (3.59), held at the bound of
# 4, and Branets with interpolate_fc: smallest at the 0.02 (0.024); exact
# Branets' smallest is 0.0129 in the ladder of its 21-degree wedge, through a bend 6 m
# from the junction (below the 0.02)
BOUNDS = {
    "ex13-pebi": (3.0, 3.0, 0.1),
    "ex13-composite": (3.0, 3.2, 0.1),
    "fig112": (3.0, 3.2, 0.03),
    "branets-exact": (4.2, 4.0, 0.011),
    "branets-interpolate": (4.2, 4.0, 0.02),
    "geothermal": (3.7, 4.0, 0.025),
}


@functools.cache
def case(name):
    return CASES[name]()


@pytest.mark.parametrize("name", list(CASES))
def test_cells_of_the_chapter_cases(name):
    G, h = case(name)
    q = pebigrid.quality(G, cell_size=h)
    elong, ratio, smallest = BOUNDS[name]
    print(f"\n[{name}] {G.num_cells} cells, elongation {q.max_elongation:.3g}, neighbour "
          f"ratio {q.max_neighbour_volume_ratio:.3g}, smallest {q.min_cell_volume_relative:.3g}"
          f" h^2, non-convex {q.num_nonconvex_cells}, TPFA(c) {q.tpfa_centroid_error:.2e}")
    assert q.max_elongation <= elong
    assert q.max_neighbour_volume_ratio <= ratio
    assert q.min_cell_volume_relative >= smallest
    assert q.num_nonconvex_cells == 0
    # the centroid-based TPFA error: no worse than upr's grids (5.7e-3 Example 1.3,
    # 3.1e-3 Branets)
    assert q.tpfa_centroid_error < (6e-3 if name.startswith(("ex13", "fig")) else 4e-3)


def test_branets_cell_counts_against_upr():
    # upr: 3263 cells with interpolateFC; the issue asks at most 2x exact, 1.5x interpolated
    assert case("branets-exact")[0].num_cells <= 2 * 3263
    assert case("branets-interpolate")[0].num_cells <= 1.5 * 3263


def test_a_cell_beside_a_much_smaller_one_is_split(monkeypatch):
    # Branets with interpolate_fc: a background site dropped for crowding a T junction
    # left its place to the fault cell beside it, 4.1 times the junction cell's volume
    import pebigrid.builders.pebi_2d as pebi_2d

    G, h = case("branets-interpolate")
    assert G.info["num_background_sites_added_to_split_cells"] >= 1
    ratio = pebigrid.quality(G, cell_size=h).max_neighbour_volume_ratio
    assert ratio <= 4.0
    monkeypatch.setattr(pebi_2d, "_SPLIT_ROUNDS", 0)
    G0, _ = _branets(interpolate_fc=True)
    assert G0.info["num_background_sites_added_to_split_cells"] == 0
    # (4.10 without, 3.36 with)
    assert pebigrid.quality(G0, cell_size=h).max_neighbour_volume_ratio > ratio + 0.5
    # the added sites are background sites only: the faults are traced as before
    for a, b in zip(G.info["traced_face_constraints"], G0.info["traced_face_constraints"]):
        assert np.array_equal(a, b)


def _example(stem):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / f"{stem}.py"
    spec = importlib.util.spec_from_file_location(f"example_{stem}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_3d_worked_examples_keep_their_cells():
    # the issue: 3D builders keep or improve the figures of its day -- two curved
    # faults (1.6.4, h = 1/20) elongation 2.3, neighbour ratio 5.2; the multilateral
    # well (1.6.5, h = 1/25) 2.0, 3.5 (measured: 2.34 / 5.22 and 1.99 / 3.49; the bounds
    # are those figures to their last digit)
    sheet = _example("two_curved_faults_3d").curved_sheet
    h = 1 / 20
    faults = [sheet(lambda y, z: 0.3 + 0.08 * np.sin(np.pi * z) + 0.05 * (y - 0.5), h),
              sheet(lambda y, z: 0.72 - 0.12 * (y - 0.5) ** 2 - 0.06 * np.cos(np.pi * z), h)]
    G = pebigrid.composite_pebi_grid_3d(h, (1, 1, 1), face_constraints=faults)
    q = pebigrid.quality(G, cell_size=h)
    assert q.max_elongation < 2.35 and q.max_neighbour_volume_ratio < 5.25
    assert q.num_nonconvex_cells == 0
    well = _example("multilateral_well_3d").WELL
    G = pebigrid.composite_pebi_grid_3d(1 / 25, (1, 1, 1), cell_constraints=well,
                                        cc_factor=0.5)
    q = pebigrid.quality(G, cell_size=1 / 25)
    assert q.max_elongation < 2.05 and q.max_neighbour_volume_ratio < 3.55
    assert q.num_nonconvex_cells == 0


def test_geothermal_faults_reach_the_outline():
    G, _ = case("geothermal")
    joined = [j for j in G.info["joined_gaps"] if j["target"] == "boundary"]
    assert len(joined) == 4                 # three faults, four ends 0.5-2 m short
    assert len(np.unique(pebigrid.compartments(G))) == 6


@pytest.mark.parametrize("builder", ["pebi", "composite"])
def test_same_input_same_grid(builder):
    fn = pebigrid.pebi_grid_2d if builder == "pebi" else pebigrid.composite_pebi_grid_2d
    a = _quiet(fn, 0.08, (1, 1), face_constraints=EX13, cell_constraints=WELLS)
    b = _quiet(fn, 0.08, (1, 1), face_constraints=EX13, cell_constraints=WELLS)
    assert a.sites.tobytes() == b.sites.tobytes()
    assert np.array_equal(a.face_nodes.indices, b.face_nodes.indices)


# ------------------------------------------------------------ MRST, where it is installed
def _mrst_tool():
    """``../shared/tools/mrst-octave.sh`` next to the checkout, with Octave and an MRST
    set up by it (``/tmp/mrst-src``); None otherwise (CI machines have neither)."""
    import shutil
    from pathlib import Path

    tool = Path(__file__).resolve().parents[2] / "shared" / "tools" / "mrst-octave.sh"
    if not tool.exists() or shutil.which("octave-cli") is None or \
            not Path("/tmp/mrst-src/startup.m").exists():
        return None
    return tool


@pytest.mark.parametrize("name, upr", [("ex13-pebi", 5.7e-3), ("ex13-composite", 5.0e-3),
                                       ("branets-interpolate", 3.1e-3)])
def test_mrst_tpfa_no_worse_than_upr(name, upr, tmp_path):
    """Real MRST (GNU Octave) loads the .mat we write, runs its own computeGeometry and
    incompTPFA on p = x + 0.37 y: the error is below that of upr's own grids."""
    import subprocess

    tool = _mrst_tool()
    if tool is None:
        pytest.skip("GNU Octave with MRST (../shared/tools/mrst-octave.sh setup) not here")
    G, _ = case(name)
    path = tmp_path / "g.mat"
    pebigrid.write(G, path)
    out = subprocess.run(["bash", str(tool), "tpfa", str(path)], capture_output=True,
                         text=True, timeout=600).stdout
    err = float(out.split("tpfa_error")[1])
    print(f"\n[{name}] MRST {out.strip()}")
    assert f"cells {G.num_cells} " in out
    assert err < upr


@pytest.mark.parametrize("angle", [15.0, 18.43])
def test_v_junction_just_above_the_merged_wedge_limit(angle):
    # Two faults ending at one point at 15-18 degrees (the statistical fractures have one
    # at (20, 95)): the merged wedge conflicted at every size, each conflict halved the
    # size, and the graded second placement started merged again -- cells of 2e-7 h^2.
    # Now a wedge that still conflicts after one halving gets one site per arm at the same
    # size, and the second placement starts there.
    a = np.deg2rad(angle)
    lines = [np.array([[0.0, 0.0], [0.0, -0.8]]),
             np.array([[0.0, 0.0], [0.8 * np.sin(a), -0.8 * np.cos(a)]])]
    box = np.array([[-1, -1], [2, -1], [2, 2], [-1, 2]], float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        G = pebigrid.composite_pebi_grid_2d(0.1, boundary=box, face_constraints=lines)
    assert_valid_grid(G, domain_measure=9.0)
    assert_face_conformity(G, lines, boundary=box)
    assert pebigrid.quality(G, cell_size=0.1).min_cell_volume_relative > 1e-4


@pytest.mark.slow
def test_statistical_fractures_apex_cells_near_the_bound_of_their_sharpest_junction():
    # the set's 4.8-degree T junction (fractures 18 and 21) cannot have an apex cell
    # below 1.3 / sin(4.8 deg) = 15.5 with both faults exact; one shared site and a ladder
    # come within 10% of that (two sites per arm gave 31)
    fr = pebigrid.load_example("fractures")
    G = _quiet(pebigrid.composite_pebi_grid_2d, 3.75, fr["domain"],
               face_constraints=fr["fractures"])
    W, H = fr["domain"]
    assert_face_conformity(G, G.info.get("joined_face_constraints", fr["fractures"]),
                           boundary=[[0, 0], [W, 0], [W, H], [0, H]])
    q = pebigrid.quality(G, cell_size=3.75)
    assert q.max_elongation <= 1.1 * 1.3 / np.sin(np.radians(4.8))
    assert q.max_neighbour_volume_ratio < 16.0 and q.num_nonconvex_cells == 0
