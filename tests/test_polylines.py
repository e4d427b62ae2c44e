"""Polyline constraints: validation (as_polylines) and splitting/clipping
(split_at_intersections_2d) on hand-made configurations and the bundled datasets."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import pebigrid
from pebigrid.errors import InvalidGeometryError, OptionError
from pebigrid.geometry.polylines import (
    CELL,
    FACE,
    as_polylines,
    split_at_intersections_2d,
)

UNIT = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
L_SHAPE = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float)


# --------------------------------------------------------------------------- helpers
def check_split(s, faces, cells=(), boundary=None):
    """Invariants every SplitLines must satisfy; returns the validated input lines."""
    faces = as_polylines(faces)
    cells = as_polylines(cells, "cell_constraints", allow_points=True)
    lines = faces + cells
    n = s.num_pieces
    assert s.kind.shape == s.source.shape == (n,)
    assert s.piece_nodes.shape == s.cut.shape == s.piece_span.shape == (n, 2)
    assert np.all(s.source < np.where(s.kind == FACE, len(faces), len(cells)))
    con = s.constraint
    for p, piece in enumerate(s.pieces):
        # ends are the nodes, bit for bit; interior vertices are the source's, bit for bit
        assert np.array_equal(piece[0], s.nodes[s.piece_nodes[p, 0]])
        assert np.array_equal(piece[-1], s.nodes[s.piece_nodes[p, 1]])
        src = lines[con[p]]
        for v in piece[1:-1]:
            assert np.any(np.all(src == v, axis=1)), (p, v)
        # the whole piece lies on its source
        geom = shapely.LineString(src) if src.shape[0] > 1 else shapely.Point(src[0])
        d = shapely.distance(geom, shapely.points(piece))
        assert d.max() <= 4 * s.tol + 1e-15, (p, d.max())
    # node degrees and the nodes themselves
    ends = np.where((np.array([p.shape[0] for p in s.pieces]) == 1)[:, None],
                    [True, False], True) if n else np.zeros((0, 2), bool)
    assert np.array_equal(s.node_degree, np.bincount(s.piece_nodes[ends],
                                                     minlength=s.num_nodes))
    assert np.all(s.node_degree > 0)
    if s.num_nodes > 1:
        dist = np.hypot(*(s.nodes[:, None] - s.nodes[None]).transpose(2, 0, 1))
        np.fill_diagonal(dist, np.inf)
        assert dist.min() > s.tol
    # pieces meet only at their end points
    geoms = [shapely.LineString(p) if p.shape[0] > 1 else shapely.Point(p[0])
             for p in s.pieces]
    if n > 1:
        tree = shapely.STRtree(geoms)
        a, b = tree.query(geoms, predicate="intersects")
        for i, j in zip(a[a < b], b[a < b]):
            inter = shapely.get_coordinates(shapely.intersection(geoms[i], geoms[j]))
            shared = set(s.piece_nodes[i].tolist()) & set(s.piece_nodes[j].tolist())
            allowed = s.nodes[sorted(shared)] if shared else np.zeros((0, 2))
            for x in inter:
                assert np.any(np.all(allowed == x, axis=1)), (i, j, x)
    # every constraint is its pieces (inside the domain)
    poly = None if boundary is None else shapely.Polygon(boundary)
    for c, line in enumerate(lines):
        rows = s.constraint_pieces.row(c)
        if line.shape[0] == 1:
            assert rows.size == 1 and s.pieces[rows[0]].shape == (1, 2)
            continue
        inside = shapely.LineString(line)
        expected = inside.length
        if poly is not None:  # stretches along the boundary are dropped
            expected = shapely.intersection(inside, poly).length \
                - shapely.intersection(inside, poly.boundary).length
        length = sum(shapely.length(geoms[p]) for p in rows)
        assert length == pytest.approx(expected, rel=1e-12, abs=1e-12 * inside.length)
    if boundary is not None and n:
        bnd = shapely.Polygon(boundary).boundary
        np.testing.assert_array_equal(
            s.node_on_boundary, shapely.distance(bnd, shapely.points(s.nodes)) <= s.tol)
        for g in geoms:
            assert shapely.covers(shapely.buffer(poly, 4 * s.tol), g)
    return lines


def node_at(s, xy):
    d = np.hypot(*(s.nodes - np.asarray(xy, float)).T)
    k = int(np.argmin(d))
    assert d[k] <= 1e-12
    return k


def exact_crossing(p0, p1, q0, q1):
    """The crossing point of two segments, in exact rational arithmetic."""
    p0, p1, q0, q1 = ([Fraction(float(v)) for v in a] for a in (p0, p1, q0, q1))
    r = (p1[0] - p0[0], p1[1] - p0[1])
    s = (q1[0] - q0[0], q1[1] - q0[1])
    d = (q0[0] - p0[0], q0[1] - p0[1])
    t = (d[0] * s[1] - d[1] * s[0]) / (r[0] * s[1] - r[1] * s[0])
    return np.array([float(p0[0] + t * r[0]), float(p0[1] + t * r[1])])


def transformed(lines, shift, scale):
    return [np.asarray(a, float) * scale + shift for a in lines]


# --------------------------------------------------------------------------- as_polylines
def test_as_polylines_removes_repeated_vertices_and_copies():
    user = np.array([[0.1, 0.2], [0.1, 0.2], [0.3, 0.7], [0.3, 0.7], [0.3, 0.7], [1.0, 0.0]])
    (out,) = as_polylines([user])
    np.testing.assert_array_equal(out, user[[0, 2, 5]])
    out[0, 0] = 99.0
    assert user[0, 0] == 0.1  # the input is never modified or shared


def test_as_polylines_accepts_lists_tuples_and_shapely():
    out = as_polylines([((0, 0), (1, 1)), shapely.LineString([(0, 1), (1, 0), (2, 0)])])
    assert [a.shape for a in out] == [(2, 2), (3, 2)]
    assert all(a.dtype == np.float64 for a in out)


@pytest.mark.parametrize("point", [[0.5, 0.25], [[0.5, 0.25]], [[0.5, 0.25], [0.5, 0.25]],
                                   shapely.Point(0.5, 0.25)])
def test_as_polylines_points_only_when_allowed(point):
    (out,) = as_polylines([point], "cell_constraints", allow_points=True)
    np.testing.assert_array_equal(out, [[0.5, 0.25]])
    with pytest.raises(InvalidGeometryError, match=r"face_constraints\[0\]"):
        as_polylines([point])


@pytest.mark.parametrize("bad, match", [
    ([[0, 0], [1, np.nan]], r"face_constraints\[1\] must have finite coordinates; vertex 1"),
    ([[0, 0], [np.inf, 1]], r"face_constraints\[1\] must have finite coordinates; vertex 1"),
    ([[0, 0, 0], [1, 1, 1]], r"face_constraints\[1\] must be a \(k, 2\) array.*\(2, 3\)"),
    ([], r"face_constraints\[1\] must be a \(k, 2\) array.*\(0,\)"),
    ([["a", "b"], [1, 2]], r"face_constraints\[1\] must be a \(k, 2\) array of vertex coord"),
    ([[1, 1], [1, 1], [1, 1]], r"face_constraints\[1\] needs at least two distinct vertices"),
    ([[0, 0], [2, 0], [1, 1], [1, -1]], r"face_constraints\[1\] crosses itself near \(1, 0\)"),
    ([[0, 0], [2, 0], [1, 0]], r"face_constraints\[1\] (overlaps|turns back on) itself"),
    ([[0, 0], [2, 0], [2, 1], [1, 0]], r"face_constraints\[1\] touches itself near \(1, 0\)"),
    ([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0]],
     r"face_constraints\[1\] touches itself near \(0.5, 0\)"),
])
def test_as_polylines_errors_name_the_constraint_and_problem(bad, match):
    with pytest.raises(InvalidGeometryError, match=match):
        as_polylines([[[0, 0], [1, 1]], bad])


def test_as_polylines_rejects_a_single_array_and_non_sequences():
    with pytest.raises(InvalidGeometryError, match="wrap a single polyline in a list"):
        as_polylines(np.array([[0.0, 0.0], [1.0, 1.0]]))
    with pytest.raises(InvalidGeometryError, match="wrap a single polyline in a list"):
        as_polylines(shapely.LineString([(0, 0), (1, 1)]))
    for bad in (None, "abc", 3.0):
        with pytest.raises(InvalidGeometryError, match="sequence of polylines"):
            as_polylines(bad)


def test_as_polylines_allows_closed_rings():
    ring = [[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]]
    (out,) = as_polylines([ring])
    assert out.shape == (5, 2) and np.array_equal(out[0], out[-1])


# --------------------------------------------------------------------------- crossings
@pytest.mark.parametrize("angle", [90, 60, 30, 10, 5, 2, 1, 0.1, 0.01])
@pytest.mark.parametrize("shift, scale", [(0.0, 1.0), (1e6, 1e4)])
def test_x_crossing_is_one_accurate_node_shared_by_four_arms(angle, shift, scale):
    c = np.array([0.3123, 0.7377])
    a = np.array([np.cos(0.3), np.sin(0.3)])
    b = np.array([np.cos(0.3 + np.radians(angle)), np.sin(0.3 + np.radians(angle))])
    lines = transformed([[c - 0.71 * a, c + 0.53 * a], [c - 0.37 * b, c + 0.89 * b]],
                        shift, scale)
    s = split_at_intersections_2d(lines)
    check_split(s, lines)
    assert s.num_pieces == 4 and s.num_nodes == 5
    x = s.piece_nodes[0, 1]
    assert np.all(s.piece_nodes[[0, 2], 1] == x) and np.all(s.piece_nodes[[1, 3], 0] == x)
    assert s.node_degree[x] == 4
    np.testing.assert_array_equal(s.cut, [[False, True], [True, False]] * 2)
    exact = exact_crossing(*lines[0], *lines[1])
    # within two units in the last place, at every angle (the naive formula loses
    # accuracy as 1 / sin(angle))
    assert np.all(np.abs(s.nodes[x] - exact) <= 2 * np.spacing(np.abs(exact)))
    # and the original end points are untouched
    np.testing.assert_array_equal(s.pieces[0][0], lines[0][0])
    np.testing.assert_array_equal(s.pieces[3][-1], lines[1][1])


def test_t_junction_splits_the_bar_not_the_stem():
    bar = [[0, 0], [1, 0]]
    stem = [[0.3, 0.8], [0.3, 0.0]]  # ends exactly on the bar
    s = split_at_intersections_2d([bar, stem])
    check_split(s, [bar, stem])
    assert s.source.tolist() == [0, 0, 1]
    t = node_at(s, [0.3, 0])
    assert s.node_degree[t] == 3
    assert s.cut.tolist() == [[False, True], [True, False], [False, False]]
    assert s.pieces_of("face", 0).tolist() == [0, 1]


def test_line_ending_within_tolerance_of_another_is_a_t_junction():
    stem = [[0.3, 0.8], [0.3, 4e-13]]
    s = split_at_intersections_2d([[[0, 0], [1, 0]], stem])
    assert s.num_pieces == 3
    t = s.piece_nodes[2, 1]
    assert s.node_degree[t] == 3
    np.testing.assert_array_equal(s.nodes[t], stem[1])  # a user vertex is the node


def test_line_ending_on_a_vertex_of_another_splits_it_there():
    bent = [[0, 0], [0.5, 0.1], [1, 0]]
    stem = [[0.5, 0.9], [0.5, 0.1]]
    s = split_at_intersections_2d([bent, stem])
    check_split(s, [bent, stem])
    assert s.num_pieces == 3
    assert s.node_degree[node_at(s, [0.5, 0.1])] == 3
    np.testing.assert_array_equal(s.pieces[0], [[0, 0], [0.5, 0.1]])


def test_two_lines_crossing_at_a_shared_interior_vertex():
    a = [[0, 0], [0.5, 0.5], [1, 0]]
    b = [[0, 1], [0.5, 0.5], [1, 1]]
    s = split_at_intersections_2d([a, b])
    check_split(s, [a, b])
    assert s.num_pieces == 4 and s.node_degree[node_at(s, [0.5, 0.5])] == 4


def test_many_lines_through_one_point_meet_at_one_node():
    c = np.array([0.41, 0.29])
    angles = np.radians([0, 7, 23, 45, 61, 90, 113, 150, 171])
    lines = [[c - (0.2 + 0.01 * k) * np.array([np.cos(t), np.sin(t)]),
              c + (0.3 - 0.02 * k) * np.array([np.cos(t), np.sin(t)])]
             for k, t in enumerate(angles)]
    s = split_at_intersections_2d(lines)
    check_split(s, lines)
    assert s.num_pieces == 2 * len(lines)
    centre = np.flatnonzero(s.node_degree == 2 * len(lines))
    assert centre.size == 1
    assert np.abs(s.nodes[centre[0]] - c).max() < 1e-15


@pytest.mark.parametrize("angle", [30.0, 3.4, 0.57, 0.01])
def test_v_junction_shares_its_end_point_and_keeps_the_lines(angle):
    tip = np.array([0.25, 0.5])
    a = [tip, tip + [0.6, 0.1]]
    t = np.arctan2(0.1, 0.6) + np.radians(angle)
    b = [tip + 0.55 * np.array([np.cos(t), np.sin(t)]), tip]
    s = split_at_intersections_2d([a, b])
    check_split(s, [a, b])
    assert s.num_pieces == 2 and not s.cut.any()
    v = node_at(s, tip)
    assert s.node_degree[v] == 2 and s.piece_nodes[0, 0] == v == s.piece_nodes[1, 1]
    np.testing.assert_array_equal(s.pieces[0], a)
    np.testing.assert_array_equal(s.pieces[1], b)


def test_v_junction_with_ends_closer_than_tol_merges_to_the_lower_numbered_vertex():
    a = [[0, 0], [1, 0.2]]
    b = [[1, -0.1], [3e-13, 1e-13]]
    s = split_at_intersections_2d([a, b])
    assert s.num_nodes == 3 and s.node_degree[0] == 2
    np.testing.assert_array_equal(s.pieces[1][-1], [0.0, 0.0])


def test_collinear_overlap_becomes_one_piece_of_the_lower_numbered_constraint():
    a = [[0, 0], [2, 0]]
    b = [[3, 0], [1, 0]]  # overlaps a on [1, 2], in the opposite direction
    s = split_at_intersections_2d([a, b])
    check_split(s, [a, b])
    assert s.source.tolist() == [0, 0, 1]
    np.testing.assert_array_equal(s.pieces[1], [[1, 0], [2, 0]])
    assert s.overlaps.tolist() == [[1, FACE, 1]]
    np.testing.assert_allclose(s.overlap_span, [[1.0, 2.0]])
    assert s.pieces_of(FACE, 1).tolist() == [2, 1]
    rows = s.constraint_pieces
    rev = s.constraint_piece_reversed[rows.indptr[1]:rows.indptr[2]]
    assert rev.tolist() == [False, True]


def test_identical_polylines_overlap_segment_by_segment():
    a = [[0, 0], [0.4, 0.3], [1, 0.2]]
    s = split_at_intersections_2d([a, a[::-1]], [a])
    check_split(s, [a, a[::-1]], [a])
    assert s.num_pieces == 2 and s.source.tolist() == [0, 0]
    assert sorted(map(tuple, s.overlaps.tolist())) == [(0, 0, 1), (0, 1, 0), (1, 0, 1),
                                                       (1, 1, 0)]
    assert s.pieces_of("cell", 0).tolist() == [0, 1]


def test_face_line_overlapping_a_well_keeps_the_face():
    s = split_at_intersections_2d([[[0, 0], [1, 0]]], [[[0.5, 0], [2, 0]]])
    assert s.kind.tolist() == [FACE, FACE, CELL]
    assert s.overlaps.tolist() == [[1, CELL, 0]]


def test_repeated_and_near_zero_length_vertices():
    line = np.array([[0, 0], [0, 0], [0.5, 0.5], [0.5, 0.5 + 1e-14], [1, 0], [1, 1e-15]])
    other = [[0.75, -1], [0.75, 1]]
    s = split_at_intersections_2d([line, other])
    check_split(s, [line, other])
    assert s.num_pieces == 4
    # the vertices kept are the user's, bit for bit; of [1, 0] and [1, 1e-15], closer than
    # tol, the line's last vertex is kept
    np.testing.assert_array_equal(s.pieces[0][:2], [[0, 0], [0.5, 0.5]])
    np.testing.assert_array_equal(s.pieces[1][-1], [1, 1e-15])
    exact = exact_crossing([0.5, 0.5], [1, 1e-15], *other)
    np.testing.assert_array_equal(s.pieces[0][-1], exact)
    assert all(np.all(np.hypot(*np.diff(p, axis=0).T) > s.tol) for p in s.pieces)


def test_face_line_crossing_a_well():
    fault = [[0, 0.5], [1, 0.5]]
    well = [[0.2, 0.1], [0.4, 0.9], [0.8, 0.9]]
    s = split_at_intersections_2d([fault], [well])
    check_split(s, [fault], [well])
    assert s.kind.tolist() == [FACE, FACE, CELL, CELL]
    assert s.source.tolist() == [0, 0, 0, 0]
    x = node_at(s, [0.3, 0.5])
    assert s.node_degree[x] == 4
    assert s.pieces_of(CELL, 0).tolist() == [2, 3]
    np.testing.assert_array_equal(s.pieces[3], [[0.3, 0.5], [0.4, 0.9], [0.8, 0.9]])


def test_point_well_on_a_fault_cuts_it():
    s = split_at_intersections_2d([[[0, 0], [1, 1]]], [[0.25, 0.25], [0.9, 0.1]])
    check_split(s, [[[0, 0], [1, 1]]], [[0.25, 0.25], [0.9, 0.1]])
    assert s.kind.tolist() == [FACE, FACE, CELL, CELL]
    w = s.piece_nodes[2, 0]
    assert s.piece_nodes[2, 1] == w and s.node_degree[w] == 3  # two fault ends + the well
    assert s.pieces[2].shape == (1, 2)


def test_self_intersection_is_an_error_here_too():
    with pytest.raises(InvalidGeometryError, match=r"face_constraints\[1\] crosses itself"):
        split_at_intersections_2d([[[0, 0], [1, 0]], [[0, 0], [2, 0], [1, 1], [1, -1]]])
    with pytest.raises(InvalidGeometryError, match=r"cell_constraints\[0\] crosses itself"):
        split_at_intersections_2d([], [[[0, 0], [2, 0], [1, 1], [1, -1]]])
    # a line that comes within tol of itself (not touching exactly)
    hook = [[0, 0], [2, 0], [2, 1], [1, 1e-9]]
    with pytest.raises(InvalidGeometryError, match=r"face_constraints\[0\] comes within the "
                                                   r"tolerance 1e-08 of itself near \(1, "):
        split_at_intersections_2d([hook], tol=1e-8)
    check_split(split_at_intersections_2d([hook]), [hook])
    # a spike narrower than tol: the line turns back on itself within it
    spike = [[0, 0], [1, 0], [0.5, 1e-13]]
    assert as_polylines([spike])[0].shape == (3, 2)  # simple, exactly
    with pytest.raises(InvalidGeometryError, match=r"face_constraints\[0\] comes within"):
        split_at_intersections_2d([spike])


def test_closed_ring_is_one_loop_or_pieces_between_cuts():
    ring = [[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]]
    s = split_at_intersections_2d([ring])
    assert s.num_pieces == 1 and s.piece_nodes.tolist() == [[0, 0]]
    assert s.node_degree.tolist() == [2] and not s.cut.any()
    cross = [[0.5, -1], [0.5, 2]]
    s = split_at_intersections_2d([ring, cross])
    check_split(s, [ring, cross])
    assert s.source.tolist() == [0, 0, 1, 1, 1]
    assert s.cut[:2].all()  # the closing vertex is no end of a ring
    np.testing.assert_array_equal(s.pieces[1], [[0.5, 1], [0, 1], [0, 0], [0.5, 0]])
    np.testing.assert_allclose(s.piece_span[:2], [[0.5, 2.5], [2.5, 0.5]])  # wraps


def test_tol_validation_and_empty_input():
    with pytest.raises(OptionError, match="tol must be a finite length"):
        split_at_intersections_2d([[[0, 0], [1, 1]]], tol=-1.0)
    s = split_at_intersections_2d([])
    assert s.num_pieces == 0 and s.nodes.shape == (0, 2)
    with pytest.raises(IndexError):
        s.pieces_of("face", 0)
    with pytest.raises(ValueError):
        split_at_intersections_2d([[[0, 0], [1, 1]]]).pieces_of("well", 0)


def test_line_shorter_than_tol_is_an_error_or_a_point():
    with pytest.raises(InvalidGeometryError, match=r"face_constraints\[1\] is shorter than"):
        split_at_intersections_2d([[[0, 0], [1, 1]], [[0.5, 0], [0.5, 1e-14]]])
    s = split_at_intersections_2d([[[0, 0], [1, 1]]], [[[0.5, 0], [0.5, 1e-14]]])
    np.testing.assert_array_equal(s.pieces[1], [[0.5, 0]])  # a well shorter than tol


# --------------------------------------------------------------------------- boundary
def test_line_partly_outside_is_clipped_exactly_at_the_boundary():
    line = [[-0.5, 0.2], [0.4, 0.5], [1.7, 0.9]]
    s = split_at_intersections_2d([line], boundary=UNIT)
    check_split(s, [line], boundary=UNIT)
    assert s.num_pieces == 1
    p = s.pieces[0]
    assert p[0, 0] == 0.0 and p[-1, 0] == pytest.approx(1.0, abs=1e-16)
    np.testing.assert_array_equal(p[1], line[1])
    assert s.cut.tolist() == [[True, True]] and s.node_on_boundary.all()


def test_line_ending_on_the_boundary_is_not_cut_there():
    line = [[0.0, 0.3], [0.6, 0.6]]
    s = split_at_intersections_2d([line], boundary=UNIT)
    assert s.cut.tolist() == [[False, False]]
    assert s.node_on_boundary.tolist() == [True, False]
    np.testing.assert_array_equal(s.pieces[0], line)


def test_line_crossing_a_non_convex_boundary_gives_pieces_inside():
    line = [[-1, 1.5], [3, 1.5]]  # inside the L for x in [0, 1] only
    diag = [[0.5, 1.9], [1.9, 0.5]]  # leaves the L through its notch and comes back
    s = split_at_intersections_2d([line, diag], boundary=L_SHAPE)
    check_split(s, [line, diag], boundary=L_SHAPE)
    assert s.source.tolist() == [0, 0, 1, 1, 1]
    x = node_at(s, [0.9, 1.5])
    assert s.node_degree[x] == 4
    np.testing.assert_allclose(s.pieces[3], [[0.9, 1.5], [1.0, 1.4]], rtol=0, atol=1e-15)
    np.testing.assert_allclose(s.pieces[4], [[1.4, 1.0], [1.9, 0.5]], rtol=0, atol=1e-15)
    assert s.cut.tolist() == [[True, True], [True, True], [False, True], [True, True],
                              [True, False]]
    assert s.node_on_boundary.sum() == 4


def test_clipping_against_a_polygon_with_a_hole():
    hole = [[0.4, 0.4], [0.6, 0.4], [0.6, 0.6], [0.4, 0.6]]
    domain = shapely.Polygon(UNIT, [hole])
    line = [[-0.1, 0.5], [1.1, 0.5]]
    s = split_at_intersections_2d([line], boundary=domain)
    check_split(s, [line], boundary=domain)
    np.testing.assert_allclose([p[[0, -1], 0] for p in s.pieces], [[0, 0.4], [0.6, 1]])


def test_constraint_outside_or_along_the_boundary_is_an_error():
    with pytest.raises(InvalidGeometryError,
                       match=r"face_constraints\[1\] lies outside the domain.*x in \[2, 3\]"):
        split_at_intersections_2d([[[0, 0], [1, 1]], [[2, 2], [3, 3]]], boundary=UNIT)
    with pytest.raises(InvalidGeometryError,
                       match=r"face_constraints\[0\] runs along the boundary only"):
        split_at_intersections_2d([[[0.2, 0], [0.7, 0]]], boundary=UNIT)
    with pytest.raises(InvalidGeometryError,
                       match=r"face_constraints\[0\] lies outside the domain and along"):
        split_at_intersections_2d([[[1, 0.5], [1, 1.5]]], boundary=UNIT)
    with pytest.raises(InvalidGeometryError, match=r"cell_constraints\[1\] lies outside"):
        split_at_intersections_2d([], [[0.5, 0.5], [1.5, 0.5]], boundary=UNIT)


def test_line_along_the_boundary_drops_only_that_stretch():
    line = [[0.5, 0.5], [1.0, 0.5], [1.0, 0.9]]
    s = split_at_intersections_2d([line], boundary=UNIT)
    assert s.num_pieces == 1
    np.testing.assert_array_equal(s.pieces[0], line[:2])
    assert s.cut.tolist() == [[False, True]]


def test_point_well_on_the_boundary_is_kept():
    s = split_at_intersections_2d([], [[1.0, 0.5]], boundary=UNIT)
    assert s.num_pieces == 1 and s.node_on_boundary.tolist() == [True]


# --------------------------------------------------------------------------- datasets
def _same_topology(s, t):
    for name in ("kind", "source", "piece_nodes", "cut", "node_degree", "node_on_boundary",
                 "overlaps"):
        np.testing.assert_array_equal(getattr(s, name), getattr(t, name), err_msg=name)
    assert [p.shape for p in s.pieces] == [p.shape for p in t.pieces]


def test_branets_splits_into_75_pieces_inside_the_boundary():
    ex = pebigrid.load_example("branets")
    free = split_at_intersections_2d(ex["faults"])
    check_split(free, ex["faults"])
    s = split_at_intersections_2d(ex["faults"], boundary=ex["boundary"])
    check_split(s, ex["faults"], boundary=ex["boundary"])
    # 21 faults and 27 crossings: 21 + 2 * 27 = 75, as the chapter says; clipping trims
    # the five faults that reach beyond the boundary without adding a piece.
    assert free.num_pieces == s.num_pieces == 75
    assert np.bincount(s.node_degree).tolist() == [0, 42, 0, 0, 27]
    assert s.node_on_boundary.sum() == 5
    assert s.cut.sum() - free.cut.sum() == 5
    assert len(s.overlaps) == 0
    # the same pieces as GEOS's noding, before clipping
    geos = shapely.get_parts(shapely.node(shapely.MultiLineString(ex["faults"])))
    assert len(geos) == 75


def test_statistical_fractures_keep_their_v_junctions():
    ex = pebigrid.load_example("fractures")
    s = split_at_intersections_2d(ex["fractures"], boundary=ex["boundary"])
    check_split(s, ex["fractures"], boundary=ex["boundary"])
    assert s.num_pieces == 79
    geos = shapely.get_parts(shapely.node(shapely.MultiLineString(ex["fractures"])))
    assert len(geos) == 79
    # five V junctions (two fractures sharing an end point), none of them cut
    v = np.flatnonzero(s.node_degree == 2)
    assert v.size == 5
    at_v = np.isin(s.piece_nodes, v)
    assert not s.cut[at_v].any()


def test_geothermal_faults_and_wells_in_a_clockwise_closed_outline():
    ex = pebigrid.load_example("geothermal")
    s = split_at_intersections_2d(ex["faults"], ex["wells"], boundary=ex["boundary"])
    check_split(s, ex["faults"], ex["wells"], boundary=ex["boundary"])
    assert (s.kind == CELL).sum() == len(ex["wells"]) == 8
    assert s.node_on_boundary.sum() == 2
    for j, w in enumerate(ex["wells"]):
        (p,) = s.pieces_of(CELL, j)
        np.testing.assert_array_equal(s.pieces[p], w)


@pytest.mark.parametrize("name, key", [("branets", "faults"), ("fractures", "fractures"),
                                       ("geothermal", "faults")])
def test_topology_is_independent_of_shift_and_scale(name, key):
    ex = pebigrid.load_example(name)
    s = split_at_intersections_2d(ex[key], ex["wells"], boundary=ex["boundary"])
    t = split_at_intersections_2d(transformed(ex[key], 1e6, 1e4),
                                  transformed(ex["wells"], 1e6, 1e4),
                                  boundary=ex["boundary"] * 1e4 + 1e6)
    _same_topology(s, t)
    np.testing.assert_allclose(t.nodes, s.nodes * 1e4 + 1e6, rtol=0, atol=1e-6)
    # deterministic: the same call twice gives the same arrays
    u = split_at_intersections_2d(ex[key], ex["wells"], boundary=ex["boundary"])
    _same_topology(s, u)
    np.testing.assert_array_equal(s.nodes, u.nodes)


def test_pieces_are_read_only():
    s = split_at_intersections_2d([[[0, 0], [1, 1]]])
    with pytest.raises(ValueError):
        s.pieces[0][0, 0] = 1.0
    with pytest.raises(ValueError):
        s.kind[0] = 1


# --------------------------------------------------------------------------- properties
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**32 - 1), st.integers(2, 12), st.sampled_from([(0.0, 1.0),
                                                                      (1e6, 1e4)]))
def test_random_polylines_split_like_geos(seed, num, transform):
    rng = np.random.default_rng(seed)
    lines = []
    for _ in range(num):
        k = rng.integers(2, 5)
        line = np.cumsum(rng.normal(size=(k, 2)) * 0.3, axis=0) + rng.random(2)
        if shapely.is_simple(shapely.LineString(line)):
            lines.append(line * transform[1] + transform[0])
    if not lines:
        return
    s = split_at_intersections_2d(lines)
    check_split(s, lines)
    geos = shapely.get_parts(shapely.node(shapely.MultiLineString(lines)))
    assert s.num_pieces == len(geos)
    box = np.array([[-2, -2], [3, -2], [3, 3], [-2, 3.0]]) * transform[1] + transform[0]
    t = split_at_intersections_2d(lines, boundary=box[::-1])  # clockwise
    check_split(t, lines, boundary=box[::-1])


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**32 - 1), st.integers(2, 10), st.sampled_from([(0.0, 1.0),
                                                                      (1e6, 1e4)]))
def test_random_lattice_polylines_with_every_degeneracy(seed, num, transform):
    """Vertices on a 4 x 4 lattice: shared vertices, T junctions, lines through vertices,
    collinear overlaps and lines along the boundary are the rule, not the exception."""
    rng = np.random.default_rng(seed)
    lines = []
    for _ in range(num):
        line = rng.integers(0, 4, size=(rng.integers(2, 4), 2)).astype(float)
        line = line[np.r_[True, np.any(line[1:] != line[:-1], axis=1)]]
        if line.shape[0] >= 2 and shapely.is_simple(shapely.LineString(line)):
            lines.append(line * transform[1] + transform[0])
    if not lines:
        return
    s = split_at_intersections_2d(lines)
    check_split(s, lines)
    union = shapely.unary_union([shapely.LineString(a) for a in lines])
    total = sum(shapely.length(shapely.LineString(p)) for p in s.pieces)
    assert total == pytest.approx(union.length, rel=1e-12)
    box = np.array([[0, 0], [3, 0], [3, 2], [0, 2.0]]) * transform[1] + transform[0]
    poly = shapely.Polygon(box)
    inside = [a for a in lines
              if shapely.intersection(shapely.LineString(a), poly).length
              > shapely.intersection(shapely.LineString(a), poly.boundary).length]
    if not inside:
        return
    t = split_at_intersections_2d(inside, boundary=box)
    check_split(t, inside, boundary=box)
