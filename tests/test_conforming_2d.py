"""Exact conformity of the 2D conforming builders (``composite_pebi_grid_2d``,
``pebi_grid_2d``) on the chapter's examples, the shared datasets and a catalogue of
intersection configurations, in unit and in map coordinates; bad input.

Every grid is checked for

* the foundation's validity (closure, volumes summing to the domain, PEBI orthogonality and
  bisector, TPFA linear-pressure solve): :func:`pebigrid.testing.assert_valid_grid`;
* exact face conformity: every face constraint covered along its whole length inside the
  domain by faces labelled with it that lie on it to 1e-9 of the domain size, no labelled
  face off its constraint: :func:`pebigrid.testing.assert_face_conformity`;
* labels: ``G.face_constraint`` / ``G.cell_constraint`` are -1 or indices into the user's
  lists; every well inside the domain has labelled cells, and ``G.info["well_cells"]``
  lists, in order along the path, cells that really cover the path (checked with shapely,
  independently of :func:`pebigrid.testing.path_cells_2d`).

Measured values (face-length ratio, well-cell centroid offsets) are printed; run with
``pytest -s`` to see them.  Known bugs are ``xfail(strict=True)`` with the reason.
"""

from __future__ import annotations

import dataclasses
import functools
import re
import warnings

import numpy as np
import pytest
import shapely

import pebigrid
from pebigrid import composite_pebi_grid_2d, pebi_grid_2d
from pebigrid.errors import PebigridError
from pebigrid.testing import (
    assert_face_conformity,
    assert_valid_grid,
    face_conformity_2d,
    well_cell_offsets,
)

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")

BUILDERS = {"composite": composite_pebi_grid_2d, "pebi": pebi_grid_2d}
UNIT = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
#: map coordinates: x -> MAP_SCALE * x + MAP_SHIFT
MAP_SHIFT, MAP_SCALE = 5e5, 1e3
REL_TOL = 1e-9  # of the domain size (bounding-box diagonal), as the issue asks

# The chapter's Example 1.3: four faults, two of them crossing at a sharp angle.
EX13_LINES = [
    np.array([[0.2, 0.2], [0.7, 0.05]]),
    np.array([[0.2, 0.05], [0.7, 0.2]]),
    np.array([[0.1, 0.4], [0.6, 0.6]]),
    np.array([[0.1, 0.7], [0.45, 0.7], [0.55, 0.3]]),
]
# Figure 1.12: the same faults and two wells (a polyline and a vertical well).
FIG112_WELLS = [np.array([[0.1, 0.6], [0.2, 0.6], [0.3, 0.5], [0.4, 0.3]]),
                np.array([[0.8, 0.8]])]


def _quiet(builder, *args, **kwargs):
    """Call a builder with DistMesh's ConvergenceWarning silenced (reported in G.info)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return builder(*args, **kwargs)


# --------------------------------------------------------------------------- checks
def _cell_polygons(G):
    cn = G.cell_nodes
    rings = shapely.linearrings(G.nodes[cn.indices], indices=cn.row_of_entry)
    return shapely.polygons(rings)


def _diameter(G):
    return float(np.linalg.norm(np.ptp(G.nodes, axis=0)))


def check_labels(G, num_face, num_cell):
    """Labels are -1 or valid indices into the user's lists; every face constraint that
    was not merged whole into another labels a face."""
    fc, cc = G.face_constraint, G.cell_constraint
    assert fc.shape == (G.num_faces,) and cc.shape == (G.num_cells,)
    assert np.issubdtype(fc.dtype, np.integer) and np.issubdtype(cc.dtype, np.integer)
    assert fc.min(initial=-1) >= -1 and fc.max(initial=-1) < num_face, \
        f"face_constraint outside -1..{num_face - 1}: {np.unique(fc)}"
    assert cc.min(initial=-1) >= -1 and cc.max(initial=-1) < num_cell, \
        f"cell_constraint outside -1..{num_cell - 1}: {np.unique(cc)}"
    # every face constraint that reaches into the domain labels at least one face
    joined = G.info.get("joined_face_constraints") or [None] * num_face
    gone = {c for c, t in enumerate(joined) if isinstance(t, list) and not t}
    assert set(np.unique(fc[fc >= 0]).tolist()) == set(range(num_face)) - gone
    # a label sits on an interior face (a fault inside the domain separates two cells)
    lab = np.flatnonzero(fc >= 0)
    assert np.all((G.neighbors[lab] >= 0).all(axis=1)), "a labelled face is a boundary face"


def check_wells(G, wells, boundary):
    """``cell_constraint`` and ``info["well_cells"]`` against the geometry of the paths.

    Returns the :class:`~pebigrid.testing.WellCellOffsets`.
    """
    wc = G.info["well_cells"]
    assert len(wc) == len(wells)
    polys = _cell_polygons(G)
    domain = shapely.Polygon(boundary)
    diam = _diameter(G)
    eps = REL_TOL * diam
    for c, path in enumerate(wells):
        path = np.asarray(path, dtype=float).reshape(-1, 2)
        cells = np.asarray(wc[c])
        assert cells.ndim == 1 and np.issubdtype(cells.dtype, np.integer)
        assert cells.size, f"well {c} inside the domain has no well_cells"
        assert cells.min() >= 0 and cells.max() < G.num_cells
        labelled = np.flatnonzero(G.cell_constraint == c)
        assert labelled.size, f"well {c} has no cell with cell_constraint == {c}"
        if len(path) == 1:
            p = shapely.Point(path[0])
            assert cells.size == 1
            assert shapely.distance(polys[cells[0]], p) <= eps, \
                f"well {c}: its cell does not contain the well point"
            assert labelled.size == 1 and labelled[0] == cells[0]
            continue
        line = shapely.LineString(path)
        # every listed cell meets the path, and together they cover it inside the domain
        d = shapely.distance(polys[cells], line)
        assert d.max() <= eps, f"well {c}: well_cells {cells[d > eps]} do not touch the path"
        union = shapely.union_all(polys[np.unique(cells)])
        inside = shapely.intersection(line, domain).length
        covered = shapely.intersection(line, union).length
        assert covered >= (1 - 1e-9) * inside, \
            f"well {c}: well_cells cover {covered:.6g} of the {inside:.6g} of the path inside"
        # ordered along the path: consecutive cells touch, first/last hold the path's ends
        for a, b in zip(cells[:-1], cells[1:]):
            assert a != b
            assert shapely.distance(polys[a], polys[b]) <= eps, \
                f"well {c}: consecutive well cells {a}, {b} do not touch"
        for end, k in ((path[0], cells[0]), (path[-1], cells[-1])):
            if domain.contains(shapely.Point(end)):
                assert shapely.distance(polys[k], shapely.Point(end)) <= eps, \
                    f"well {c}: cell {k} at the list's end does not hold the path end {end}"
        # labelled cells whose site is inside them are crossed by the path
        strict = labelled[shapely.contains_xy(polys[labelled], G.sites[labelled, 0],
                                              G.sites[labelled, 1])]
        missing = np.setdiff1d(strict, cells)
        assert missing.size == 0, f"well {c}: labelled cells {missing} not in well_cells"
        # and their sites lie on the path
        ds = shapely.distance(line, shapely.points(G.sites[labelled]))
        assert ds.max() <= eps, f"well {c}: a labelled cell's site is {ds.max():.3g} off"
    return well_cell_offsets(G, wells)


def check_grid(G, face_constraints, boundary, *, wells=(), shared=False,
               interpolated=False):
    """All checks of the issue on one grid; returns the well offsets (or None).

    Where the builder joined sub-resolution gaps (``G.info["joined_gaps"]``) the faces
    trace the joined polylines (``G.info["joined_face_constraints"]``) exactly, and the
    user's own polylines are covered but for the dangling ends cut back to a crossing
    (not checked for ``interpolated`` constraints, whose chords cut corners by design).
    """
    area = shapely.Polygon(boundary).area
    assert_valid_grid(G, domain_measure=area)
    check_labels(G, len(face_constraints), len(wells))
    traced = G.info.get("joined_face_constraints", face_constraints)
    if shared:
        assert_shared_conformity(G, traced, boundary)
    else:
        assert_face_conformity(G, traced, boundary=boundary, tol=REL_TOL)
    if traced is not face_constraints and not interpolated:
        check_joined_coverage(G, face_constraints, boundary)
    return check_wells(G, wells, boundary) if len(wells) else None


def _traced_geometry(traced):
    parts = traced if isinstance(traced, list) else [traced]
    return shapely.MultiLineString([np.asarray(p) for p in parts])


def check_joined_coverage(G, face_constraints, boundary):
    """The faces trace the joined polylines exactly (checked by the caller); here: every
    user polyline lies on its joined one, or within the gap where an end turned onto
    its target (a join lengthens the line collinearly, or moves its end vertex by the
    gap), or within the merge distance of the constraint a stretch merged into (or
    three of them of the re-attached part left), except
    for the dangling ends cut back to a crossing (``"trimmed"`` joins), which are no
    longer than the join reported."""
    joined = G.info["joined_face_constraints"]
    tol = REL_TOL * _diameter(G)
    trimmed = np.zeros(len(face_constraints))
    moved = np.zeros(len(face_constraints))
    for j in G.info["joined_gaps"]:
        if j["action"] == "trimmed":
            trimmed[j["constraint"]] += j["gap"]
        else:
            moved[j["constraint"]] = max(moved[j["constraint"]], j["gap"])
    dom = shapely.Polygon(boundary)
    for c, (user, traced) in enumerate(zip(face_constraints, joined)):
        inside = shapely.LineString(user).intersection(dom)
        near = [_traced_geometry(traced).buffer(tol + moved[c])]
        for m in G.info.get("merged_face_constraints", []):
            if m["constraint"] == c:
                for into in m["into"]:
                    target = dom.exterior if into == "boundary" else \
                        _traced_geometry(joined[int(into.split("[")[1][:-1])])
                    near.append(target.buffer(m["distance"] * (1 + 1e-6) + tol))
                # the part left is re-attached onto the target: its end moves by at most
                # the merge tolerance, or onto a vertex of the target within three
                near.append(_traced_geometry(traced).buffer(3.0 * m["distance"] + tol))
        off = inside.difference(shapely.union_all(near))
        assert off.length <= trimmed[c] * (1 + 1e-6) + tol, (c, off.length, trimmed[c])


def assert_shared_conformity(G, face_constraints, boundary):
    """Conformity where constraints overlap (one label per face): labelled faces lie on
    their own constraint, and each constraint is covered by labelled faces (of any label)
    lying on it."""
    r = face_conformity_2d(G, face_constraints, boundary=boundary, tol=REL_TOL)
    assert r.num_off.sum() == 0, f"labelled faces off their constraint: {r.off_faces}"
    fn = G.face_nodes.indices.reshape(-1, 2)
    tol = REL_TOL * _diameter(G)
    for c, line in enumerate(face_constraints):
        geom = shapely.LineString(line)
        d = np.maximum(shapely.distance(geom, shapely.points(G.nodes[fn[:, 0]])),
                       shapely.distance(geom, shapely.points(G.nodes[fn[:, 1]])))
        on = (G.face_constraint >= 0) & (d <= tol)
        H = dataclasses.replace(G, face_constraint=np.where(on, 0, -1))
        assert_face_conformity(H, [line], boundary=boundary, tol=REL_TOL)


def report(name, G, offsets=None):
    q = pebigrid.quality(G)
    line = (f"[{name}] cells {G.num_cells} faces {G.num_faces} "
            f"face_area_ratio {q.face_area_ratio:.4g}")
    if "background" in G.info:
        line += f" background {G.info['background']}"
    print("\n" + line)
    if offsets is not None:
        for c in range(offsets.num_cells.size):
            print(f"    well {c}: {offsets.num_cells[c]} cells, centroid offset / cell size "
                  f"median {offsets.median_ratio[c]:.3g} max {offsets.max_ratio[c]:.3g}")
    return q


# --------------------------------------------------------------------------- Example 1.3
@functools.cache
def example_13(builder):
    return _quiet(BUILDERS[builder], 0.05, (1, 1), face_constraints=EX13_LINES)


@pytest.mark.parametrize("builder", BUILDERS)
def test_example_1_3(builder):
    G = example_13(builder)
    check_grid(G, EX13_LINES, UNIT)
    q = report(f"Example 1.3 {builder}", G)
    # the reference: composite 969, pebiGrid2D 4746 in the chapter (1860 measured here);
    # mirrored arms at the crossings and dropped crowding background sites keep ours far
    # below, without remove_short_edges
    assert q.face_area_ratio < 100, q.face_area_ratio
    # the sharp crossing of faults 0 and 1 (at about 33 degrees) is a grid node on both
    x = shapely.intersection(shapely.LineString(EX13_LINES[0]),
                             shapely.LineString(EX13_LINES[1]))
    d = np.linalg.norm(G.nodes - np.array(x.coords[0]), axis=1)
    assert d.min() <= REL_TOL * _diameter(G), f"no grid node at the crossing {x}: {d.min():.3g}"


@pytest.mark.parametrize("builder", BUILDERS)
def test_deterministic(builder):
    kw = dict(face_constraints=EX13_LINES, cell_constraints=FIG112_WELLS)
    G1 = _quiet(BUILDERS[builder], 0.06, (1, 1), **kw)
    G2 = _quiet(BUILDERS[builder], 0.06, (1, 1), **kw)
    assert G1.nodes.tobytes() == G2.nodes.tobytes()
    assert G1.sites.tobytes() == G2.sites.tobytes()
    assert np.array_equal(G1.face_nodes.indices, G2.face_nodes.indices)
    assert np.array_equal(G1.neighbors, G2.neighbors)
    assert np.array_equal(G1.face_constraint, G2.face_constraint)
    assert np.array_equal(G1.cell_constraint, G2.cell_constraint)


# --------------------------------------------------------------------------- Figure 1.12
@functools.cache
def figure_112(prot_layer=False):
    return _quiet(pebi_grid_2d, 0.06, (1, 1), face_constraints=EX13_LINES,
                  cell_constraints=FIG112_WELLS, cc_refinement=True, cc_factor=0.2,
                  prot_layer=prot_layer)


def test_figure_1_12():
    G = figure_112()
    off = check_grid(G, EX13_LINES, UNIT, wells=FIG112_WELLS)
    report("Figure 1.12 pebi cc_refinement", G, off)
    # cc_factor = 0.2: well sites every 0.2 * 0.06 along the 0.465-long path (some are
    # dropped inside the circles of fault 2, which the path crosses)
    length = shapely.LineString(FIG112_WELLS[0]).length
    assert 0.7 * length / 0.012 <= off.num_cells[0] <= 1.1 * length / 0.012 + 1


def test_figure_1_12_background_size():
    G = figure_112()
    c = G.geometry.cell_centroids
    pts = shapely.points(c)
    far = np.ones(G.num_cells, bool)
    for w in FIG112_WELLS:
        geom = shapely.LineString(w) if len(w) > 1 else shapely.Point(w[0])
        far &= shapely.distance(geom, pts) > 0.3       # beyond cc_eps = 0.25
    for line in EX13_LINES:
        far &= shapely.distance(shapely.LineString(line), pts) > 0.12
    assert far.sum() >= 3
    size = np.sqrt(G.geometry.cell_volumes[far])
    print(f"Figure 1.12 far-field median cell size {np.median(size) / 0.06:.3g} x cell_size")
    # hexagonal cells of spacing h have sqrt(area) = 0.93 h
    assert np.median(size) <= 1.5 * 0.06


@pytest.mark.parametrize("builder", BUILDERS)
def test_figure_1_12_protection_layer(builder):
    if builder == "pebi":
        G = figure_112(prot_layer=True)
    else:
        G = _quiet(composite_pebi_grid_2d, 0.06, (1, 1), face_constraints=EX13_LINES,
                   cell_constraints=FIG112_WELLS, prot_layer=True)
    off = check_grid(G, EX13_LINES, UNIT, wells=FIG112_WELLS)
    report(f"Figure 1.12 {builder} prot_layer", G, off)
    # the polyline well: centroids on the path (protection sites only exist along line
    # wells; the vertical well at (0.8, 0.8) has none and is only reported)
    assert off.median_ratio[0] < 0.05


# --------------------------------------------------------------------------- datasets
def _branets():
    ex = pebigrid.load_example("branets")
    bd = ex["boundary"]
    # the chapter's max(bdr(:))/50 = 14.4 (max of the signed coordinates; NOTES.md)
    return bd, ex["faults"], float(bd.max()) / 50


@functools.cache
def branets(builder):
    bd, faults, h = _branets()
    return _quiet(BUILDERS[builder], h, boundary=bd, face_constraints=faults,
                  interpolate_fc=True)


@pytest.mark.parametrize("builder", BUILDERS)
def test_branets(builder):
    bd, faults, h = _branets()
    assert h == pytest.approx(14.4, abs=0.05)
    G = branets(builder)
    check_grid(G, faults, bd, interpolated=True)
    report(f"Branets {builder}", G)
    # five faults reach beyond the boundary: they are clipped, not dropped
    outside = [k for k, f in enumerate(faults)
               if not shapely.Polygon(bd).contains(shapely.LineString(f))]
    assert len(outside) >= 5
    r = face_conformity_2d(G, faults, boundary=bd)
    assert np.all(r.length[outside] < [shapely.LineString(faults[k]).length for k in outside])


def _v_junction_angles(lines):
    """Angles (deg, in [0, 90]) between the lines of segments sharing an end point."""
    ends = []
    for k, f in enumerate(lines):
        ends += [(k, f[0], f[1]), (k, f[-1], f[-2])]
    out = []
    for i in range(len(ends)):
        for j in range(i + 1, len(ends)):
            (a, p, q), (b, r, s) = ends[i], ends[j]
            if a != b and np.array_equal(p, r):
                u, v = q - p, s - r
                cos = u @ v / np.linalg.norm(u) / np.linalg.norm(v)
                out.append(np.degrees(np.arccos(np.clip(abs(cos), 0, 1))))
    return np.array(out)


@pytest.mark.slow
def test_statistical_fractures():
    ex = pebigrid.load_example("fractures")
    fr = ex["fractures"]
    angles = _v_junction_angles(fr)
    # the dataset's sharp junctions (NOTES.md): fractures sharing an end whose lines
    # meet at 0.57 and 3.4 degrees (here as near-straight kinks, 179.43 and 176.6 degrees)
    assert np.any(np.abs(angles - 0.57) < 0.05) and np.any(np.abs(angles - 3.4) < 0.1)
    G = _quiet(composite_pebi_grid_2d, 2.0, ex["domain"], face_constraints=fr)
    check_grid(G, fr, ex["boundary"])
    report("statistical fractures composite", G)


@pytest.mark.parametrize("builder", BUILDERS)
def test_geothermal(builder):
    ex = pebigrid.load_example("geothermal")
    bd = ex["boundary"]
    assert np.array_equal(bd[0], bd[-1]) and shapely.LinearRing(bd).is_ccw is False
    G = _quiet(BUILDERS[builder], 20.0, boundary=bd, face_constraints=ex["faults"],
               cell_constraints=ex["wells"])
    off = check_grid(G, ex["faults"], bd, wells=ex["wells"])
    report(f"geothermal {builder}", G, off)
    assert off.num_cells.tolist() == [1] * 8


# --------------------------------------------------------------------------- catalogue
def _rot(p, centre, deg):
    a = np.radians(deg)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return (np.asarray(p, dtype=float) - centre) @ R.T + centre


_C = np.array([0.5, 0.5])


def _x(deg, tilt=17.0):
    """Two lines crossing at (0.5, 0.5) at ``deg``; tilted so nothing is axis-aligned."""
    a = _rot([[0.2, 0.5], [0.8, 0.5]], _C, tilt)
    return [a, _rot(a, _C, deg)]


def _v(deg, tilt=11.0):
    """Two lines sharing their first point at ``deg``."""
    o = np.array([0.25, 0.45])
    a = _rot([o, o + [0.5, 0.0]], o, tilt)
    return [a, _rot(a, o, deg)]


def _parallel(gap_over_h, h=0.05):
    a = np.array([[0.2, 0.5], [0.8, 0.55]])
    n = np.array([-0.05, 0.6]) / np.hypot(0.05, 0.6)
    return [a, a + gap_over_h * h * n]


_P_ON = np.array([0.1, 0.3]) + (np.array([0.9, 0.7]) - [0.1, 0.3]) / 3   # inexact point

# fc: face constraints; cc: wells; kw: builder options; nodes: points that must be grid
# nodes (junctions, where a line meets the boundary); shared: constraints overlap
#: the sharpest angles take seconds each: the quick loop keeps the others (conftest.py)
SLOW_CASES = {"X1", "X5", "V0.57", "V3.4"}

CATALOGUE = {
    **{f"X{d}": dict(fc=_x(d), nodes=[_C]) for d in (90, 45, 20, 5, 1)},
    "T": dict(fc=[np.array([[0.2, 0.5], [0.8, 0.5]]), np.array([[0.5, 0.5], [0.5, 0.85]])],
              nodes=[_C]),
    "star5": dict(fc=[_rot([[0.2, 0.5], [0.8, 0.5]], _C, 7 + 36 * k) for k in range(5)],
                  nodes=[_C]),
    **{f"V{d}": dict(fc=_v(d), nodes=[[0.25, 0.45]]) for d in (30, 3.4, 0.57)},
    "end_on_line": dict(fc=[np.array([[0.1, 0.3], [0.9, 0.7]]),
                            np.array([_P_ON, [0.2, 0.9]])], nodes=[_P_ON]),
    "boundary_end_and_crossing": dict(fc=[np.array([[0.3, 0.0], [0.6, 0.7]]),
                                          np.array([[0.5, 0.45], [1.3, 0.85]])],
                                      nodes=[[0.3, 0.0], [1.0, 0.7]]),
    "well_crossing_fault": dict(fc=[np.array([[0.2, 0.2], [0.8, 0.8]])],
                                cc=[np.array([[0.2, 0.8], [0.8, 0.2]])]),
    "well_crossing_fault_prot": dict(fc=[np.array([[0.2, 0.2], [0.8, 0.8]])],
                                     cc=[np.array([[0.2, 0.8], [0.8, 0.2]])],
                                     kw=dict(prot_layer=True)),
    "collinear_overlap": dict(fc=[np.array([[0.1, 0.5], [0.6, 0.5]]),
                                  np.array([[0.4, 0.5], [0.9, 0.5]])], shared=True,
                              nodes=[[0.6, 0.5]], merged="part"),
    "collinear_overlap_kept": dict(fc=[np.array([[0.1, 0.5], [0.6, 0.5]]),
                                       np.array([[0.4, 0.5], [0.9, 0.5]])], shared=True,
                                   nodes=[[0.4, 0.5], [0.6, 0.5]],
                                   kw=dict(merge_parallel=0)),
    "repeated_vertices": dict(fc=[np.array([[0.2, 0.3], [0.5, 0.3], [0.5, 0.3], [0.8, 0.6],
                                            [0.8, 0.6]]),
                                  np.array([[0.2, 0.7], [0.2, 0.7], [0.7, 0.8]])]),
    "parallel_gap_0.05h": dict(fc=_parallel(0.05), merged="whole"),
    "parallel_gap_0.05h_kept": dict(fc=_parallel(0.05), kw=dict(merge_parallel=0)),
    "parallel_gap_0.5h": dict(fc=_parallel(0.5)),
}

#: cases expected to fail, with the reason (none left: the ill-conditioned V junction at
#: 0.57 degrees and the 1-degree crossing in map coordinates were fixed by placing the
#: nodes of constraint circles at the circle centres, where the clipped diagram computed
#: them only to an amplified round-off, and by thinning DistMesh's fixed points)
# (case, frame) -> reason, for catalogue cases expected to fail
XFAIL: dict = {}
H_CAT = 0.05


def _frame(xy, frame):
    xy = np.asarray(xy, dtype=float)
    return xy if frame == "unit" else MAP_SCALE * xy + MAP_SHIFT


@functools.cache
def catalogue_grid(case, builder, frame):
    c = CATALOGUE[case]
    fc = [_frame(p, frame) for p in c["fc"]]
    cc = [_frame(p, frame) for p in c.get("cc", [])]
    bd = _frame(UNIT, frame)
    h = H_CAT * (1.0 if frame == "unit" else MAP_SCALE)
    G = _quiet(BUILDERS[builder], h, boundary=bd, face_constraints=fc, cell_constraints=cc,
               **c.get("kw", {}))
    return G, fc, cc, bd


def _params(frame):
    out = []
    for case in CATALOGUE:
        for builder in BUILDERS:
            marks = [pytest.mark.xfail(strict=True, reason=XFAIL[case, frame])] \
                if (case, frame) in XFAIL else []
            if case in SLOW_CASES:
                marks.append(pytest.mark.slow)
            out.append(pytest.param(case, builder, marks=marks, id=f"{case}-{builder}"))
    return out


@pytest.mark.parametrize("case, builder", _params("unit"))
def test_catalogue(case, builder):
    G, fc, cc, bd = catalogue_grid(case, builder, "unit")
    off = check_grid(G, fc, bd, wells=cc, shared=CATALOGUE[case].get("shared", False))
    report(f"{case} {builder}", G, off)
    if off is not None and CATALOGUE[case].get("kw", {}).get("prot_layer"):
        assert off.median_ratio[0] < 0.05
    for p in CATALOGUE[case].get("nodes", []):
        d = np.linalg.norm(G.nodes - np.asarray(p), axis=1).min()
        assert d <= REL_TOL * _diameter(G), f"no grid node at the junction {p}: nearest {d:.3g}"
    merges = G.info["merged_face_constraints"]
    if CATALOGUE[case].get("merged"):
        # a trace 0.05 h from a longer one (or on it): merged, not resolved with tiny
        # cells; all of it, or the stretch along the other one
        assert [m["constraint"] for m in merges] == [1] and \
            merges[0]["into"] == ["face_constraints[0]"], merges
        assert (isinstance(G.info["joined_face_constraints"][1], list)) == \
            (CATALOGUE[case]["merged"] == "whole")
    else:
        assert merges == [], merges
    if case == "collinear_overlap_kept":
        # one label per face: the shared stretch 0.4..0.6 goes to the lower-numbered
        # constraint (as split_at_intersections_2d documents); constraint 1 is covered there
        # by faces labelled 0 (checked by assert_shared_conformity)
        fn = G.face_nodes.indices.reshape(-1, 2)
        x = G.nodes[fn]
        on = np.all(np.abs(x[..., 1] - 0.5) <= 1e-12, axis=1) & \
            np.all((x[..., 0] >= 0.4 - 1e-12) & (x[..., 0] <= 0.6 + 1e-12), axis=1)
        assert on.sum() >= 2 and np.all(G.face_constraint[on] == 0)


def _sites_params():
    return [pytest.param(case, id=case) for case in CATALOGUE]


@pytest.mark.parametrize("case", _sites_params())
def test_surface_sites_map_coordinates(case):
    """Face-constraint sites in map coordinates are the map image of the unit ones."""
    fc = CATALOGUE[case]["fc"]
    a = pebigrid.surface_sites_2d(fc, H_CAT, boundary=UNIT)
    b = pebigrid.surface_sites_2d([_frame(p, "map") for p in fc], H_CAT * MAP_SCALE,
                                  boundary=_frame(UNIT, "map"))
    assert a.vertices.shape == b.vertices.shape and a.sites.shape == b.sites.shape
    assert np.array_equal(a.segments, b.segments)
    assert np.array_equal(a.segment_constraint, b.segment_constraint)
    for x, y in ((a.vertices, b.vertices), (a.sites, b.sites)):
        err = np.abs((y - MAP_SHIFT) / MAP_SCALE - x).max()
        assert err <= 1e-10, f"differ by {err:.3g} of the unit domain"
    assert np.abs(b.radii / MAP_SCALE - a.radii).max() <= 1e-10


def test_surface_sites_continuous_in_the_input():
    """A relative change of 1e-15 of the input moves the sites by round-off, not 5e-4 h."""
    fc = CATALOGUE["X45"]["fc"]
    a = pebigrid.surface_sites_2d(fc, H_CAT, boundary=UNIT)
    b = pebigrid.surface_sites_2d([_C + (p - _C) * (1 + 1e-15) for p in fc], H_CAT,
                                  boundary=UNIT)
    assert a.vertices.shape == b.vertices.shape
    assert np.abs(a.vertices - b.vertices).max() <= 1e-12


def _map_params():
    out = []
    for case in CATALOGUE:
        for builder in BUILDERS:
            reason = XFAIL.get((case, "map"))
            marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
            if case in SLOW_CASES:
                marks.append(pytest.mark.slow)
            out.append(pytest.param(case, builder, marks=marks, id=f"{case}-{builder}"))
    return out


@pytest.mark.parametrize("case, builder", _map_params())
def test_catalogue_map_coordinates(case, builder):
    """The same case shifted by 5e5 and scaled by 1e3: valid, conformal, same topology.

    What is compared, and why not everything exactly:

    * the labelled faces per constraint and the numbers of face, well and protection
      sites: exactly (they depend only on the geometry);
    * composite: ``num_cells`` exactly, and the number of faces longer than 1e-6 cell
      sizes exactly.  Shorter faces are round-off splits of one degenerate Voronoi vertex:
      2 x degree sites lie on one circle at every constraint node (and four on every lattice
      square), and in map coordinates the sites carry an absolute rounding of ulp(5e5)/2 =
      3e-11 that the circumcentres of close cocircular sites amplify past clipped_pebi_2d's
      snap tolerance (1e-12 of the diagonal); measured up to 1e-10 cell sizes.
    * the background is moved to its cells' centroids by a few L-BFGS steps (near the
      constraints, on both builders) whose line searches and projections amplify
      round-off, and the grid-level rounds that drop crowding sites then decide a few
      sites differently: ``num_cells`` and ``num_faces`` within 2 % and 3 % (the most on
      the 0.57-degree V, thousands of graded cells).
    """
    G, fc, cc, bd = catalogue_grid(case, builder, "map")
    check_grid(G, fc, bd, wells=cc, shared=CATALOGUE[case].get("shared", False))
    U = catalogue_grid(case, builder, "unit")[0]
    k = len(fc)
    assert np.array_equal(np.bincount(G.face_constraint + 1, minlength=k + 1)[1:],
                          np.bincount(U.face_constraint + 1, minlength=k + 1)[1:])
    assert np.array_equal(np.bincount(G.cell_constraint + 1, minlength=len(cc) + 1)[1:],
                          np.bincount(U.cell_constraint + 1, minlength=len(cc) + 1)[1:])
    for key in ("num_face_sites", "num_cell_sites", "num_protection_sites"):
        assert G.info[key] == U.info[key], key
    short_u = U.geometry.face_areas < 1e-6 * H_CAT
    short_m = G.geometry.face_areas < 1e-6 * H_CAT * MAP_SCALE
    print(f"\n[{case} {builder}] unit {U.num_cells} cells {U.num_faces} faces "
          f"({short_u.sum()} < 1e-6 h); map {G.num_cells} cells {G.num_faces} faces "
          f"({short_m.sum()} < 1e-6 h)")
    assert abs(G.num_cells - U.num_cells) <= 0.02 * U.num_cells + 1
    assert abs(G.num_faces - U.num_faces) <= 0.03 * U.num_faces + 2


# --------------------------------------------------------------------------- bad input
_GOOD = [[0.2, 0.5], [0.8, 0.5]]
BAD = {
    # name: (keyword arguments, regex the message must match)
    "face constraint outside": (dict(face_constraints=[_GOOD, [[2, 2], [3, 3]]]),
                                r"face[_ ]constraints?\W*1\b.*outside"),
    "cell constraint outside": (dict(cell_constraints=[[[0.5, 0.2], [0.6, 0.3]], [[3, 3]]]),
                                r"cell[_ ]constraints?\W*1\b.*outside"),
    "face constraint NaN": (dict(face_constraints=[_GOOD, [[0.1, 0.1], [np.nan, 0.3]]]),
                            r"face[_ ]constraints?\W*1\b.*(finite|nan)"),
    "cell constraint NaN": (dict(cell_constraints=[[[0.5, np.nan], [0.6, 0.3]]]),
                            r"cell[_ ]constraints?\W*0\b.*(finite|nan)"),
    "face constraint one repeated point": (dict(face_constraints=[_GOOD, [[0.3, 0.3]] * 2]),
                                           r"face[_ ]constraints?\W*1\b.*two distinct"),
    "face constraint single vertex": (dict(face_constraints=[_GOOD, [[0.3, 0.3]]]),
                                      r"face[_ ]constraints?\W*1\b.*two distinct"),
    "face constraint a bare point": (dict(face_constraints=[_GOOD, [0.3, 0.3]]),
                                     r"face[_ ]constraints?\W*1\b.*two vertices"),
    "cell_size 0": (dict(cell_size=0.0), r"cell_size.*positive"),
    "cell_size negative": (dict(cell_size=-0.1), r"cell_size.*positive"),
    "cell_size NaN": (dict(cell_size=np.nan), r"cell_size.*(positive|finite)"),
    "cell_size larger than domain": (dict(cell_size=1.5), r"cell_size.*larger than the domain"),
    "circle_factor 0.5": (dict(circle_factor=0.5), r"circle_factor.*0\.5.*1"),
    "circle_factor 1": (dict(circle_factor=1.0), r"circle_factor.*0\.5.*1"),
    "circle_factor 0.3": (dict(circle_factor=0.3), r"circle_factor.*0\.3"),
    "circle_factor 1.2": (dict(circle_factor=1.2), r"circle_factor.*1\.2"),
    "fc_factor 0": (dict(fc_factor=0.0), r"fc_factor.*\b0"),
    "fc_factor negative": (dict(fc_factor=-1.0), r"fc_factor.*-1"),
}
def _bad_params():
    out = []
    for name in BAD:
        for builder in BUILDERS:
            out.append(pytest.param(name, builder, id=f"{name}-{builder}"))
    return out


@pytest.mark.parametrize("name, builder", _bad_params())
def test_bad_input(name, builder):
    kw, pattern = BAD[name]
    kw = dict(kw)
    cell_size = kw.pop("cell_size", 0.1)
    kw.setdefault("face_constraints", [_GOOD])
    with pytest.raises(PebigridError) as info:
        _quiet(BUILDERS[builder], cell_size, (1, 1), **kw)
    assert isinstance(info.value, ValueError)
    assert re.search(pattern, str(info.value), re.IGNORECASE), str(info.value)


def test_bad_cell_size_message_is_readable():
    with pytest.raises(PebigridError) as info:
        composite_pebi_grid_2d(1.5, (1, 1), face_constraints=[_GOOD])
    assert "np.float64" not in str(info.value)


# --------------------------------------------------------------------------- the checks
def test_checks_detect_broken_grids():
    """The checks above fail on grids broken in the ways they are meant to catch."""
    from pebigrid.errors import InvalidGridError

    G, fc, cc, bd = catalogue_grid("well_crossing_fault", "composite", "unit")
    check_grid(G, fc, bd, wells=cc)
    lab = np.flatnonzero(G.face_constraint == 0)
    # a fault face loses its label: not covered
    f = G.face_constraint.copy()
    f[lab[len(lab) // 2]] = -1
    with pytest.raises(InvalidGridError, match="covered to a fraction"):
        check_grid(dataclasses.replace(G, face_constraint=f), fc, bd, wells=cc)
    # a face off the fault is labelled: off its constraint
    f = G.face_constraint.copy()
    f[np.flatnonzero((f < 0) & (G.neighbors >= 0).all(axis=1))[0]] = 0
    with pytest.raises(InvalidGridError, match="does not lie on it"):
        check_grid(dataclasses.replace(G, face_constraint=f), fc, bd, wells=cc)
    # the same face, in the overlap-aware check
    with pytest.raises(AssertionError, match="off their constraint"):
        assert_shared_conformity(dataclasses.replace(G, face_constraint=f), fc, bd)
    # well_cells with a cell missing in the middle, or in reverse order
    wc = np.asarray(G.info["well_cells"][0])
    for broken in (np.delete(wc, len(wc) // 2), wc[::-1]):
        info = {**G.info, "well_cells": [broken]}
        with pytest.raises(AssertionError, match="well 0"):
            check_wells(dataclasses.replace(G, _info=info), cc, bd)
    # a cell far from the well labelled with it
    c = G.cell_constraint.copy()
    c[np.argmax(np.linalg.norm(G.sites - [0.5, 0.5], axis=1))] = 0
    with pytest.raises(AssertionError, match="well 0"):
        check_wells(dataclasses.replace(G, cell_constraint=c), cc, bd)


def test_composite_without_constraints_is_a_valid_grid():
    # no fault, no well: no constraint site to probe around (used to crash in the probe)
    G = pebigrid.composite_pebi_grid_2d(0.25, (1.0, 1.0))
    assert_valid_grid(G, domain_measure=1.0)
    assert G.num_cells == 16
