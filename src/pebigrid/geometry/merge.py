"""Face constraints closer than the grid's resolution: near-parallel duplicates.

Fault and fracture maps often hold two traces of one feature a fraction of a cell apart
(digitised twice, or two strands of one zone), or a trace running just inside the outline.
Traced literally, a strip a thousandth of a cell wide needs cells that small along all of
it, graded out to the background: tens of thousands of cells and minutes of work for a
feature the grid cannot resolve anyway.  :func:`merge_close_constraints_2d` merges them:
where a constraint runs within a tolerance (a fraction of the local cell size) of a longer
one, or of the boundary, over a stretch more than ``min_run`` times as long as it is far
from it on average, the stretch is dropped -- the longer constraint's faces stand for both
-- and what is left of the shorter one is re-attached where it leaves.  Crossings and
T-junctions are short for their distance and stay as they are; so do junctions and
crossings at small angles, however long their stretch within the tolerance: their
distance grows steadily from the point where they meet, where a second trace keeps its
distance.  Every merge is reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
import shapely.ops
from numpy.typing import NDArray

from .polygons import Boundary

__all__ = ["ConstraintMerge", "merge_close_constraints_2d"]


@dataclass(frozen=True)
class ConstraintMerge:
    """One stretch of a face constraint merged into another constraint or the boundary.

    Attributes
    ----------
    constraint : int
        Index of the face constraint whose stretch was dropped (the user's numbering).
    into : tuple of str
        What now stands for it: ``"face_constraints[j]"`` and/or ``"boundary"``.
    length : float [m]
        Length of the dropped stretch.
    distance : float [m]
        Largest distance of the stretch from what it was merged into.
    point : tuple of float [m]
        The middle of the stretch.
    """

    constraint: int
    into: tuple
    length: float
    distance: float
    point: tuple

    def as_dict(self) -> dict:
        return dict(constraint=self.constraint, into=list(self.into), length=self.length,
                    distance=self.distance, point=self.point)


def merge_close_constraints_2d(lines, boundary: Boundary | None, tolerance, *,
                               min_run: float = 16.0,
                               ) -> tuple[list[list[NDArray[np.float64]]], list[ConstraintMerge]]:
    """Merge the stretches of face constraints that run closer than ``tolerance`` to others.

    Parameters
    ----------
    lines : list of (k, 2) ndarray of float [m]
        Face constraints, validated (:func:`~pebigrid.geometry.polylines.as_polylines`).
    boundary : Boundary or None
        The domain: stretches running along its outline within the tolerance merge into
        it.
    tolerance : callable or float [m]
        ``tolerance(xy) -> (n,)``, the largest distance merged (a fraction of the local
        cell size), or one length for all.  A constraint's tolerance is the smallest over
        its vertices.  Zero merges nothing.
    min_run : float, default 16
        A stretch within the tolerance is merged only if it is longer than ``min_run``
        times its mean distance from what it would merge into: a crossing at an angle
        ``a`` is ``2 t / sin(a)`` long at a mean distance ``t / 2``, so crossings steeper
        than about 14 degrees, and T-junctions, are kept by length; a strand ``d`` apart
        merges if it is longer than ``min_run * d``.  A stretch that touches what it is
        near and moves away from it in proportion to the distance from that point (a V
        junction or a crossing at any small angle, a wedge) is kept however long: its
        junction stays where it is, graded down to by the size field.

    Returns
    -------
    parts : list of list of (k, 2) ndarray of float
        Per constraint, the polylines left of it: ``[line]`` (the input array itself) where
        nothing merged, several where a middle stretch merged, none where all of it did
        (or what is left is shorter than the tolerance at an end, or than 8 tolerances
        between two merged stretches).
        A part ending where a stretch was dropped ends exactly on the constraint (or
        boundary) that it was merged into.
    merges : list of ConstraintMerge
        The dropped stretches, constraint by constraint in the order they were visited.

    Notes
    -----
    Constraints are visited from the longest to the shortest (ties by index), and each is
    compared with the parts kept of those visited before and with the boundary, so of two
    near-parallel traces the longer one is kept whole.  The result depends only on the
    geometry relative to the tolerance: shifting and scaling every coordinate and the
    tolerance together gives the same merges.

    Examples
    --------
    >>> import numpy as np
    >>> a = np.array([[0.0, 0.0], [1.0, 0.0]])
    >>> b = np.array([[0.1, 1e-4], [0.9, 1e-4]])     # a second trace 1e-4 off
    >>> parts, merges = merge_close_constraints_2d([a, b], None, 0.005)
    >>> [len(p) for p in parts], merges[0].into, round(merges[0].length, 6)
    ([1, 0], ('face_constraints[0]',), 0.8)
    """
    lines = [np.asarray(ln, dtype=float) for ln in lines]
    n = len(lines)
    parts: list[list[NDArray[np.float64]]] = [[ln] for ln in lines]
    if n == 0:
        return parts, []
    if callable(tolerance):
        tol = np.array([float(np.min(np.asarray(tolerance(ln), dtype=float).reshape(-1)))
                        for ln in lines])
    else:
        tol = np.full(n, float(tolerance))
    tol = np.where(np.isfinite(tol) & (tol > 0), tol, 0.0)
    if not tol.any():
        return parts, []
    geoms = [shapely.LineString(ln) for ln in lines]
    length = np.array([g.length for g in geoms])
    # longest first; lengths equal to rounding (parallel copies) in input order, so the
    # same map in local and in UTM coordinates merges the same lines
    rank = np.round(length / max(float(length.max()), 1e-300), 9)
    order = sorted(range(n), key=lambda k: (-rank[k], k))
    kept_geom: list = []      # kept parts (and the boundary rings), visited so far
    kept_name: list[str] = []
    if boundary is not None:
        for ring in (boundary.polygon.exterior, *boundary.polygon.interiors):
            kept_geom.append(shapely.LineString(ring.coords))
            kept_name.append("boundary")
    merges: list[ConstraintMerge] = []
    for j in order:
        t = float(tol[j])
        if t > 0 and kept_geom and length[j] > 0:
            parts[j], found = _merge_one(lines[j], geoms[j], j, t, min_run, kept_geom,
                                         kept_name)
            merges.extend(found)
        for p in parts[j]:
            kept_geom.append(shapely.LineString(p))
            kept_name.append(f"face_constraints[{j}]")
    return parts, merges


def _merge_one(line, geom, j, t, min_run, kept_geom, kept_name):
    """The parts of one constraint left after dropping its long stretches within ``t``
    of ``kept_geom``, and what was dropped."""
    dist = shapely.distance(np.array(kept_geom, dtype=object), geom)
    near = np.flatnonzero(dist < t)
    if near.size == 0:
        return [line], []
    # the zone within t of the near geometry: the stretches of the constraint inside it
    zone = shapely.union_all([kept_geom[k].buffer(t) for k in near])
    inside = geom.intersection(zone)
    near_geom = [kept_geom[k] for k in near]
    near_union = shapely.union_all(near_geom)
    runs = []
    for g in shapely.get_parts(shapely.line_merge(inside)):
        if g.geom_type != "LineString" or not g.length > 0:
            continue
        s, d = _profile(g, near_union, t)
        if g.length > min_run * float(np.mean(d)) and not _is_wedge(s, d):
            runs.append(g)
    if not runs:
        return [line], []
    total = geom.length
    spans = []
    for r in runs:
        s = shapely.line_locate_point(geom, shapely.points(np.asarray(r.coords)[[0, -1]]))
        spans.append((float(s.min()), float(s.max())))
    spans.sort()
    # the arc-length intervals kept: the complement of the runs
    keep, at = [], 0.0
    for s0, s1 in spans:
        if s0 > at:
            keep.append((at, s0))
        at = max(at, s1)
    if at < total:
        keep.append((at, total))
    found = []
    for r in runs:
        probe = shapely.segmentize(r, t)
        d = shapely.distance(near_union, shapely.points(shapely.get_coordinates(probe)))
        into = tuple(sorted({kept_name[k] for k in near
                             if kept_geom[k].distance(r) < t},
                            key=lambda s: (s == "boundary", s)))
        mid = r.interpolate(0.5, normalized=True)
        found.append(ConstraintMerge(constraint=j, into=into, length=float(r.length),
                                     distance=float(d.max()),
                                     point=(float(mid.x), float(mid.y))))
    out = []
    for s0, s1 in keep:
        if s1 - s0 < (8.0 * t if 0 < s0 and s1 < total else t):
            # a fragment below the resolution: an end shorter than t, or a short
            # excursion between two merged stretches (both its ends re-attached)
            continue
        piece = np.asarray(shapely.ops.substring(geom, s0, s1).coords, dtype=float)
        if s0 > 0:
            piece = _attach(piece[::-1], near_union, t)[::-1]
        if s1 < total:
            piece = _attach(piece, near_union, t)
        if len(piece) < 2 or np.hypot(*(piece[-1] - piece[0])) == 0:
            continue
        mids = shapely.points(0.5 * (piece[1:] + piece[:-1]))
        if np.all(shapely.distance(near_union, mids) <= 1e-9 * total):
            continue        # re-attached at both ends onto a line it now runs along
        out.append(piece)
    return out, found


def _profile(run, target, t):
    """Arc length ``s`` along ``run`` and distance ``d`` from ``target`` of its points,
    sampled every ``t / 4`` (at least 33, at most 4097 samples)."""
    n = int(min(4096, max(32, np.ceil(4.0 * run.length / t)))) + 1
    s = np.linspace(0.0, run.length, n)
    return s, shapely.distance(target, shapely.line_interpolate_point(run, s))


def _is_wedge(s, d, *, contact=0.05, linear=0.25):
    """Whether a distance profile ``d(s)`` is that of a junction or a crossing at a
    small angle, not of a second trace: it touches its target (at a shared node or a
    crossing: ``d`` below ``contact`` times its largest value) and on each side of
    that point grows in proportion to the distance from it (within ``linear`` of its
    end value), as two straight lines at an angle do.  A trace beside another keeps its
    distance along most of its length, even where it crosses the other at a bend: a
    plateau, not a ramp."""
    top = float(d.max())
    k = int(np.argmin(d))
    if not top > 0 or d[k] > contact * top:
        return False
    for side in (slice(k, None), slice(k, None, -1) if k else slice(0, 0)):
        ds, dd = np.abs(s[side] - s[k]), d[side] - d[k]
        if len(ds) < 5:              # the contact is at (or next to) this end
            continue
        ramp = ds / ds[-1] * dd[-1]
        if np.max(np.abs(dd - ramp)) > linear * max(float(dd[-1]), 1e-300):
            return False
    return True


def _attach(piece, target, t):
    """``piece`` with its last point moved onto the nearest point of ``target`` (it is
    within ``t`` of it), or onto a vertex of ``target`` within ``3 t`` of that (a
    junction that close to a corner would need cells as small as their distance), dropping
    vertices that the move leaves closer than ``t``."""
    end = np.asarray(shapely.get_coordinates(
        shapely.ops.nearest_points(target, shapely.Point(piece[-1]))[0])[0], dtype=float)
    corners = shapely.get_coordinates(target)
    d = np.hypot(*(corners - end).T)
    if d.size and d.min() <= 3.0 * t:
        end = corners[int(np.argmin(d))].copy()
    body = piece[:-1]
    while len(body) > 1 and np.hypot(*(body[-1] - end)) < t:
        body = body[:-1]
    return np.vstack([body, end[None]])
