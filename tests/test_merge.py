"""Near-parallel face constraints below the grid's resolution are merged (issue 15):
pebigrid.geometry.merge and what the 2D builders make of it."""

import warnings

import numpy as np
import pytest
import shapely

import pebigrid
from pebigrid.geometry.merge import merge_close_constraints_2d
from pebigrid.geometry.polygons import as_boundary
from pebigrid.testing import assert_face_conformity, assert_valid_grid, face_conformity_2d

UNIT = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
LONG = np.array([[0.1, 0.4], [0.9, 0.5]])
NORMAL = np.array([-0.1, 0.8]) / np.hypot(0.1, 0.8)


def _quiet(f, *a, **k):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return f(*a, **k)


def test_a_second_trace_merges_whole_into_the_longer():
    copy = LONG[:] * [1, 1] + 1e-4 * NORMAL
    short = np.array([LONG[0] + 0.1 * (LONG[1] - LONG[0]),
                      LONG[0] + 0.9 * (LONG[1] - LONG[0])]) + 1e-4 * NORMAL
    parts, merges = merge_close_constraints_2d([short, LONG], None, 0.005)
    assert len(parts[0]) == 0 and parts[1][0] is LONG     # the longer one kept whole
    (m,) = merges
    assert m.constraint == 0 and m.into == ("face_constraints[1]",)
    assert m.length == pytest.approx(np.hypot(*(short[1] - short[0])))
    assert m.distance == pytest.approx(1e-4, rel=1e-6)
    # of two as long, the lower index is kept
    parts, merges = merge_close_constraints_2d([LONG, copy], None, 0.005)
    assert len(parts[0]) == 1 and parts[1] == [] and merges[0].constraint == 1


def test_a_middle_stretch_merges_and_the_rest_ends_on_the_other():
    a = np.array([[-0.5, 0.0], [1.5, 0.0]])
    b = np.array([[0.2, 0.3], [0.3, 1e-3], [0.7, 1e-3], [0.8, 0.3]])
    parts, merges = merge_close_constraints_2d([a, b], None, 0.01)
    assert len(parts[0]) == 1 and len(parts[1]) == 2
    kept = shapely.LineString(a)
    for piece in parts[1]:
        # the cut ends lie exactly on the kept line, the free ends where they were
        assert kept.distance(shapely.Point(piece[-1] if piece[0][1] > 0.1 else piece[0])) \
            < 1e-15
        assert np.any(np.all(np.isin(piece, b), axis=1))
    (m,) = merges
    assert 0.4 < m.length < 0.5 and m.point[1] == pytest.approx(1e-3)


@pytest.mark.parametrize("angle", [20.0, 45.0, 90.0])
def test_crossings_and_t_junctions_are_kept(angle):
    t = np.radians(angle)
    cross = np.array([[0.5 - 0.3 * np.cos(t), -0.3 * np.sin(t)],
                      [0.5 + 0.3 * np.cos(t), 0.3 * np.sin(t)]])
    tee = np.array([[0.3, 0.0], [0.3 + 0.3 * np.cos(t), 0.3 * np.sin(t)]])
    a = np.array([[0.0, 0.0], [1.0, 0.0]])
    parts, merges = merge_close_constraints_2d([a, cross, tee], None, 0.01)
    assert merges == [] and all(len(p) == 1 for p in parts)


@pytest.mark.parametrize("angle", [0.5, 1.0, 3.0, 6.0])
def test_narrow_junctions_and_crossings_are_kept(angle):
    """A V junction or a crossing at a small angle lies within the tolerance of the other
    line over a stretch far longer than 16 times its mean distance, but it opens steadily
    from the point where they meet: a wedge, kept where it is (merging moved it)."""
    t = np.radians(angle)
    a = np.array([[0.1, 0.5], [0.9, 0.5]])
    vee = np.array([[0.1, 0.5], [0.1 + 0.8 * np.cos(t), 0.5 + 0.8 * np.sin(t)]])
    cross = np.array([[0.5 - 0.4 * np.cos(t), 0.5 - 0.4 * np.sin(t)],
                      [0.5 + 0.4 * np.cos(t), 0.5 + 0.4 * np.sin(t)]])
    for other in (vee, cross):
        parts, merges = merge_close_constraints_2d([a, other], None, 0.0125)
        assert merges == [] and parts[1][0] is other


def test_a_copy_crossing_its_original_at_a_bend_merges():
    """A translated copy of a bent trace crosses the original near the bend: it touches
    it there but keeps its distance on both sides (a plateau, not a ramp), so it merges."""
    # headings -30 and -60 degrees; the offset, at -45 degrees, lies between them
    q = np.cumsum([[0.2, 0.8], [0.3 * np.cos(np.pi / 6), -0.15],
                   [0.15, -0.3 * np.cos(np.pi / 6)]], axis=0)
    copy = q + 2e-3 * np.array([1.0, -1.0])
    assert shapely.LineString(q).intersects(shapely.LineString(copy))
    parts, merges = merge_close_constraints_2d([q, copy], None, 0.0125)
    assert parts[1] == [] and merges and merges[0].constraint == 1


def test_a_trace_hugging_the_outline_merges_into_it():
    bnd = as_boundary(UNIT)
    hug = np.array([[0.2, 0.999], [0.5, 0.9992], [0.8, 0.5]])
    parts, merges = merge_close_constraints_2d([hug], bnd, 0.005)
    assert merges[0].into == ("boundary",)
    (piece,) = parts[0]
    assert piece[-1].tolist() == [0.8, 0.5]
    assert bnd.polygon.exterior.distance(shapely.Point(piece[0])) < 1e-15


def test_zero_tolerance_merges_nothing():
    copy = LONG + 1e-6 * NORMAL
    parts, merges = merge_close_constraints_2d([LONG, copy], None, 0.0)
    assert merges == [] and parts[1][0] is copy


def test_merges_depend_on_relative_geometry_only():
    b = np.array([[0.2, 0.3], [0.3, 1e-3], [0.7, 1e-3], [0.8, 0.3]])
    a = np.array([[-0.5, 0.0], [1.5, 0.0]])
    unit, mu = merge_close_constraints_2d([a, b], None, 0.01)
    scale, shift = 1e4, np.array([6.1e5, 7.3e6])
    mapped, mm = merge_close_constraints_2d([a * scale + shift, b * scale + shift], None,
                                            0.01 * scale)
    assert len(mu) == len(mm) == 1
    assert mm[0].length == pytest.approx(mu[0].length * scale, rel=1e-9)
    for p, q in zip(unit[1], mapped[1]):
        np.testing.assert_allclose(p * scale + shift, q, rtol=0, atol=1e-9 * scale)


@pytest.mark.parametrize("builder", [pebigrid.pebi_grid_2d, pebigrid.composite_pebi_grid_2d])
@pytest.mark.parametrize("frame", ["unit", "map"])
def test_builders_merge_sub_resolution_strands(builder, frame):
    """A fault digitised twice (1e-4 apart) and a branch running 2e-3 beside another
    over half its length, at h = 0.05: merged (reported), a grid of a few hundred cells
    in well under a second or two, conforming to the traced polylines; merge_parallel=0
    resolves them with cells 1e-4 small instead."""
    scale, shift = (1.0, 0.0) if frame == "unit" else (1e3, np.array([5e5, 6e6]))
    f0 = np.array([[0.1, 0.2], [0.9, 0.3]])
    f1 = f0 + 1e-4 * np.array([-0.1, 0.8]) / np.hypot(0.1, 0.8)
    f2 = np.array([[0.1, 0.9], [0.5, 0.5], [0.9, 0.5]])
    f3 = np.array([[0.4, 0.8], [0.5, 0.502], [0.75, 0.502], [0.8, 0.6]])
    lines = [p * scale + shift for p in (f0, f1, f2, f3)]
    box = UNIT * scale + shift
    G = _quiet(builder, 0.05 * scale, boundary=box, face_constraints=lines)
    assert_valid_grid(G, domain_measure=scale * scale)
    merged = {m["constraint"]: m for m in G.info["merged_face_constraints"]}
    assert set(merged) == {1, 3}
    assert merged[1]["into"] == ["face_constraints[0]"]
    assert merged[3]["into"] == ["face_constraints[2]"]
    traced = G.info["joined_face_constraints"]
    assert traced[1] == [] and isinstance(traced[3], list) and len(traced[3]) == 2
    assert_face_conformity(G, traced, boundary=box)
    assert not np.any(G.face_constraint == 1)
    assert G.num_cells < 2000
    q = pebigrid.quality(G)
    assert q.min_cell_volume_relative > 0.01
    # the merged strands lie within the reported distance of what is traced, and the
    # rest of them within a few merge tolerances (0.25 h) where they were re-attached
    for c, into in ((1, 0), (3, 2)):
        near = shapely.LineString(traced[into]).buffer(merged[c]["distance"] * (1 + 1e-9))
        assert merged[c]["distance"] <= 0.25 * 0.05 * scale * (1 + 1e-9)
        rest = shapely.MultiLineString(traced[c]).buffer(4 * 0.25 * 0.05 * scale) \
            if traced[c] else shapely.Point()
        assert shapely.LineString(lines[c]).difference(near.union(rest)).length \
            < 1e-9 * scale


def test_conformity_reads_split_and_merged_constraints():
    import dataclasses

    from pebigrid.testing import example_grid_2d

    grid = example_grid_2d(4, 3)                  # unit squares on [0, 4] x [0, 3]
    fn = grid.face_nodes.indices.reshape(-1, 2)
    on_y1 = np.flatnonzero(np.all(grid.nodes[fn, 1] == 1, axis=1))
    labels = np.full(grid.num_faces, -1)
    labels[on_y1] = 0
    G = dataclasses.replace(grid, face_constraint=labels)
    halves = [np.array([[0.0, 1.0], [2.0, 1.0]]), np.array([[3.0, 1.0], [4.0, 1.0]])]
    r = face_conformity_2d(G, [halves])
    assert r.length[0] == 3.0 and r.fraction[0] == 1.0 and r.num_off[0] == 1  # 2..3
    assert_face_conformity(dataclasses.replace(
        G, face_constraint=np.where(np.all(G.nodes[fn, 0] > 2.5, axis=1) |
                                    np.all(G.nodes[fn, 0] < 2.5, axis=1), labels, -1)),
        [halves])
    # an empty entry (merged whole) labels no face: every face labelled with it is off
    r = face_conformity_2d(G, [[]])
    assert r.length[0] == 0.0 and r.num_off[0] == r.num_faces[0] == 4
    # a part no face traces is uncovered; arc lengths run through the parts in order
    r = face_conformity_2d(G, [[halves[0], np.array([[0.5, 2.0], [1.5, 2.0]])]])
    assert r.fraction[0] == pytest.approx(2.0 / 3.0)
    np.testing.assert_allclose(r.uncovered[0], [[2.0, 3.0]])
    np.testing.assert_allclose(r.uncovered_points[0], [[1.0, 2.0]])


def test_merge_parallel_is_validated():
    with pytest.raises(pebigrid.OptionError, match="merge_parallel"):
        pebigrid.pebi_grid_2d(0.1, (1, 1), merge_parallel=2.0)
    with pytest.raises(pebigrid.OptionError, match="merge_parallel"):
        pebigrid.composite_pebi_grid_2d(0.1, (1, 1), merge_parallel="0.1")
