"""Gaps below the grid's resolution: fault ends that stop just short of (or just past)
another fault or the domain boundary.

Interpreted fault maps are drawn by hand: a fault meant to end on another one (a T
junction) or on the outline stops a few percent of a cell short of it, or runs a few
percent past it.  Traced literally, each such gap needs cells as small as the gap (a fan
of needles, or a graded cluster of hundreds of tiny cells); at the grid's resolution the
interpreter's intent is a junction.  :func:`join_gaps_2d` makes it one: a free end within
a tolerance (a fraction of the local cell size) of another constraint or of the boundary
is extended along its own direction onto it (or, where that ray misses, continued to the
nearest point ahead of it), and a dangling end that runs past a crossing, or pokes into
the domain, by less than the tolerance is cut back to the crossing or the outline.  The
joint point becomes a vertex of the constraint it lands on, so the junction is exact.
Where the end has to turn to land (onto a nearby junction or corner, or the nearest
point) by far less than the tolerance, its end vertex moves by the gap, so the traced
fault stays within the gap of the user's (a new segment that short would be a corner
needing 1D cells that short); otherwise a segment is added and the user's line is kept.
Every change is reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray

from .polygons import Boundary

__all__ = ["GapJoin", "join_gaps_2d"]


@dataclass(frozen=True)
class GapJoin:
    """One free end moved onto another constraint or the boundary.

    Attributes
    ----------
    constraint : int
        Index of the face constraint whose end moved (the user's numbering).
    end : int
        0 for its first vertex, 1 for its last.
    action : str
        ``"extended"`` (along its own direction), ``"moved"`` (continued by a short
        segment to the nearest point ahead of it), ``"trimmed"`` (cut back to a crossing
        it ran past) or ``"snapped"`` (it ends near a corner of the outline -- beyond
        it, on it, or short of it, not on its own ray to it -- and its end vertex moved
        onto that corner).  Where an extended or moved end's last segment turns by 15
        degrees or less, its end vertex moved instead of a segment being added.
    target : str
        What it now ends on: ``"face_constraints[j]"`` or ``"boundary"``.
    gap : float [m]
        Distance the end moved.
    point : tuple of float [m]
        Where the end is now.
    """

    constraint: int
    end: int
    action: str
    target: str
    gap: float
    point: tuple

    def as_dict(self) -> dict:
        return dict(constraint=self.constraint, end=self.end, action=self.action,
                    target=self.target, gap=self.gap, point=self.point)


def _ray_hits(p, q, a, b):
    """Parameters ``t`` on ``p -> q`` (``p + t (q - p)``) and ``s`` on every ``a -> b`` of
    their intersection points; NaN where the segments are parallel."""
    r = q - p
    d = b - a
    den = r[0] * d[:, 1] - r[1] * d[:, 0]
    w = a - p
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[:, 0] * d[:, 1] - w[:, 1] * d[:, 0]) / den
        s = (w[:, 0] * r[1] - w[:, 1] * r[0]) / den
    bad = np.abs(den) <= 1e-14 * np.linalg.norm(r) * np.linalg.norm(d, axis=1)
    t[bad] = np.nan
    s[bad] = np.nan
    return t, s


def _nearest_on_segments(p, a, b):
    """Nearest point to ``p`` on every segment ``a -> b``, its parameter and distance."""
    d = b - a
    L2 = np.einsum("ij,ij->i", d, d)
    s = np.clip(np.einsum("ij,ij->i", p - a, d) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
    x = a + s[:, None] * d
    return x, s, np.linalg.norm(x - p, axis=1)


class _Segments:
    """Every segment of the constraints and of the boundary, in a spatial index."""

    def __init__(self, lines, bnd):
        self.rebuild(lines, bnd)

    def rebuild(self, lines, bnd):
        a, b, owner, index = [], [], [], []
        for i, ln in enumerate(lines):
            if len(ln) < 2:
                continue
            a.append(ln[:-1])
            b.append(ln[1:])
            owner.append(np.full(len(ln) - 1, i))
            index.append(np.arange(len(ln) - 1))
        if bnd is not None:
            a.append(bnd.seg_start)
            b.append(bnd.seg_end)
            owner.append(np.full(bnd.num_segments, -1))
            index.append(np.arange(bnd.num_segments))
        self.a = np.vstack(a) if a else np.zeros((0, 2))
        self.b = np.vstack(b) if b else np.zeros((0, 2))
        self.owner = np.concatenate(owner) if owner else np.zeros(0, np.int64)
        self.index = np.concatenate(index) if index else np.zeros(0, np.int64)
        self.tree = shapely.STRtree(shapely.linestrings(
            np.stack([self.a, self.b], axis=1))) if len(self.a) else None

    def near(self, p, radius, exclude):
        """Segments within ``radius`` of ``p`` that do not belong to line ``exclude``."""
        if self.tree is None:
            return np.zeros(0, np.int64)
        idx = self.tree.query(shapely.points(p), predicate="dwithin", distance=radius)
        idx = np.sort(idx)
        return idx[self.owner[idx] != exclude]


def join_gaps_2d(lines, boundary: Boundary | None, tolerance, *, owner=None,
                 ) -> tuple[list[NDArray[np.float64]], list[GapJoin]]:
    """Close the gaps between free ends and what they nearly reach.

    Parameters
    ----------
    lines : list of (k, 2) ndarray of float [m]
        Face constraints, validated (:func:`~pebigrid.geometry.polylines.as_polylines`).
    boundary : Boundary or None
        The domain; ends inside it within the tolerance of its outline are joined to it.
        Ends outside it are left to the clipping.
    tolerance : callable or float [m]
        ``tolerance(xy) -> (n,)`` the largest gap closed at each end point (a fraction of
        the local cell size), or one length for all.  Zero closes nothing.
    owner : (n,) array_like of int, optional
        The user's constraint each line is a part of (where
        :func:`~pebigrid.geometry.merge.merge_close_constraints_2d` split some), for the
        report; default the line's own index.

    Returns
    -------
    lines : list of (k, 2) ndarray of float
        New arrays (the input is not modified); a line with nothing joined is returned as
        given.
    joins : list of GapJoin
        What moved, in the order the ends were visited (line by line, first end first).

    Notes
    -----
    For every free end, in order: if the line crosses another constraint within the
    tolerance of its end (an overshoot), the dangling part is cut at the crossing nearest
    the end; otherwise the end is extended along its last segment to the first
    constraint or boundary segment that ray meets within the tolerance, or, where the
    ray meets none, continued to the nearest point of one within the tolerance if that
    lies ahead of it (within 60 degrees of its direction).  An end outside the
    domain that leaves it within the tolerance of a corner of the outline ends at that
    corner; so does an end on the outline within the tolerance (and a quarter of its
    last segment) of a corner.  An end inside the domain whose line leaves it within the tolerance is cut
    back to the outline (the stub inside would need cells as small as itself).  A
    landing point within the tolerance of a vertex of the target, or of a point where a
    third constraint crosses it, moves there unless that turns the end by more than 45
    degrees or halves its angle with the target.  Where the end then no longer lies on
    the ray of its last segment, the end vertex itself moves onto the landing point if
    that is within a quarter of the last segment's length and the tolerance (a turn of
    15 degrees or less; the landing point is chosen as seen from the vertex before the
    end if it is within a tenth of the tolerance, else from the end) and the moved
    segment does not run along a third line, else a segment is added.  A
    point landing on another constraint is inserted into it as a vertex (snapped to an
    existing vertex closer than 1e-9 of the tolerance), so the junction is exact for the
    splitting that follows.  Ends already touching something are left alone.
    """
    lines = [np.asarray(ln, dtype=float) for ln in lines]
    if not lines:
        return lines, []
    tips = np.array([[ln[0], ln[-1]] for ln in lines]).reshape(-1, 2)
    if callable(tolerance):
        tol = np.asarray(tolerance(tips), dtype=float).reshape(-1)
    else:
        tol = np.full(len(tips), float(tolerance))
    tol = np.where(np.isfinite(tol) & (tol > 0), tol, 0.0).reshape(-1, 2)
    if not tol.any():
        return lines, []
    allpts = np.vstack(lines + ([boundary.seg_start] if boundary is not None else []))
    scale = float(np.abs(allpts).max())
    touch = max(1e-10 * float(np.hypot(*np.ptp(allpts, axis=0))),
                16 * np.finfo(float).eps * scale)
    segs = _Segments(lines, boundary)
    segs.report = np.arange(len(lines)) if owner is None else np.asarray(owner, np.int64)
    joins: list[GapJoin] = []
    for i in range(len(lines)):
        for end in (0, 1):
            ln = lines[i]
            if len(ln) < 2 or np.array_equal(ln[0], ln[-1]):
                continue
            t_i = float(tol[i, end])
            if t_i <= touch:
                continue
            done = _join_end(lines, i, end, t_i, touch, segs, boundary)
            if done is not None:
                joins.append(done)
                segs.rebuild(lines, boundary)
    return lines, joins


def _join_end(lines, i, end, tol, touch, segs: _Segments, bnd):
    ln = lines[i] if end == 1 else lines[i][::-1]
    p = ln[-1]
    if bnd is not None and not shapely.intersects_xy(bnd.polygon, p[0], p[1]):
        return _snap_exit(lines, i, end, ln, tol, segs, bnd)
    cand = segs.near(p, tol, exclude=i)
    if cand.size == 0:
        return None
    a, b = segs.a[cand], segs.b[cand]
    _, _, dist = _nearest_on_segments(p, a, b)
    if dist.min() <= touch:
        # already on something: a junction -- unless on the outline a hair from a corner
        return _snap_to_corner(lines, i, end, ln, tol, touch, segs, cand, dist)
    # 1. overshoot: the end's last stretch (arc length <= tol) crosses another line, or
    # the boundary (a stub poking into the domain: cut back to the outline)
    arc = 0.0
    k = len(ln) - 1
    best = None
    while k > 0 and arc < tol:
        q0, q1 = ln[k], ln[k - 1]          # walking back from the end
        t, s = _ray_hits(q0, q1, a, b)
        seglen = float(np.linalg.norm(q1 - q0))
        hit = (t > 0) & (t <= 1) & (s >= 0) & (s <= 1) & (arc + t * seglen <= tol)
        if hit.any():
            j = int(np.flatnonzero(hit)[np.argmin(t[hit])])
            best = (k, t[j], j)
            break
        arc += seglen
        k -= 1
    if best is not None:
        k, t, j = best
        x = ln[k] + t * (ln[k - 1] - ln[k])
        w = ln[k] - ln[k - 1]
        x = _land(lines, segs, cand[j], x, tol, i, w / np.linalg.norm(w),
                  float(np.linalg.norm(x - p)), (ln[k - 1], ln[k - 1], np.inf))
        if x is None:
            return None
        new = ln[:k] if k >= 2 and np.array_equal(ln[k - 1], x) else \
            np.vstack([ln[:k], x[None]])
        return _finish(lines, i, end, new, "trimmed", cand[j], segs, p, x)
    # 2. undershoot: extend along the last segment, else go to the nearest point
    u = ln[-1] - ln[-2]
    u = u / np.linalg.norm(u)
    t, s = _ray_hits(p, p + tol * u, a, b)
    hit = (t > 0) & (t <= 1) & (s >= 0) & (s <= 1)
    if hit.any():
        j = int(np.flatnonzero(hit)[np.argmin(t[hit])])
        x = p + t[j] * tol * u
        action = "extended"
    else:
        x_near, _, dist = _nearest_on_segments(p, a, b)
        j = int(np.argmin(dist))
        if dist[j] > tol:
            return None
        x = x_near[j]
        # only where the nearest point lies ahead (within 60 degrees of the end's own
        # direction): a point beside the end would make a sharp V out of a near-parallel
        # pair, which the grid resolves better as it is
        if np.dot(x - p, u) < 0.5 * np.linalg.norm(x - p):
            return None
        action = "moved"
    # where the end lands is judged from the end itself, or from the vertex before it
    # where the landing point is far closer than the resolution; then the end vertex
    # itself moves there wherever that turns the last segment by 15 degrees or less (a
    # move of at most a quarter of it): a new segment that short, turning, would need
    # 1D cells that short (Branets: fault 1, 1.6 m short of a corner of the outline,
    # cells of 0.007 h^2; random networks: an end 0.19 h from another fault's end,
    # cells of 0.006 h^2 in the V it made)
    seg_len = float(np.linalg.norm(ln[-1] - ln[-2]))
    x = _land(lines, segs, cand[j], x, tol, i, u, float(np.linalg.norm(x - p)),
              (ln[-2], p, min(0.25 * seg_len, 0.1 * tol)))
    if x is None:
        return None
    reach = min(0.25 * seg_len, tol)
    if action == "extended" and abs(_cross(ln[-1] - ln[-2], x - ln[-2])) <= \
            1e-9 * np.linalg.norm(ln[-1] - ln[-2]) * np.linalg.norm(x - ln[-2]):
        new = ln.copy()       # the last segment, lengthened: still on the user's line
        new[-1] = x
    elif np.linalg.norm(x - p) <= reach and not _runs_along(segs, ln[-2], x, i,
                                                            int(segs.owner[cand[j]])):
        new = ln.copy()
        new[-1] = x
        if segs.owner[cand[j]] < 0 and (np.array_equal(x, segs.a[cand[j]]) or
                                        np.array_equal(x, segs.b[cand[j]])):
            action = "snapped"          # onto a corner of the outline
    else:
        new = np.vstack([ln, x[None]])  # a new last segment: the user's line is kept
    return _finish(lines, i, end, new, action, cand[j], segs, p, x)


def _cross(a, b):
    return float(a[0] * b[1] - a[1] * b[0])


def _runs_along(segs: _Segments, a, b, mover, target):
    """Whether the segment ``a b`` would run along a constraint other than ``mover``
    and ``target`` (or the outline): one within 15 degrees of its direction passes
    within 5% of its length of its middle (lines crossing it there do not count)."""
    d = b - a
    length = float(np.linalg.norm(d))
    close = segs.near(0.5 * (a + b), 0.05 * length, exclude=mover)
    close = close[segs.owner[close] != target]
    if close.size == 0:
        return False
    e = segs.b[close] - segs.a[close]
    sin = np.abs(e[:, 0] * d[1] - e[:, 1] * d[0]) / np.maximum(
        np.linalg.norm(e, axis=1) * length, 1e-300)
    return bool(np.any(sin < np.sin(np.radians(15.0))))


def _snap_to_corner(lines, i, end, ln, tol, touch, segs: _Segments, cand, dist):
    """An end on the outline within ``tol`` of a corner of it: moved along the outline
    onto the corner (a node that close to a corner would need cells as small as their
    distance), where that turns its last segment by less than 15 degrees (a move of at
    most a quarter of the segment).  Not an end already on a corner, nor one where
    another constraint meets it (moving one line of a junction would open it)."""
    p = ln[-1]
    on = dist <= touch
    if np.any(on & (segs.owner[cand] >= 0)):
        return None
    on_b = cand[on & (segs.owner[cand] < 0)]
    ends = np.vstack([segs.a[on_b], segs.b[on_b]])
    if len(ends) and np.linalg.norm(ends - p, axis=1).min() <= touch:
        return None
    room = min(tol, 0.25 * float(np.linalg.norm(ln[-1] - ln[-2])))
    best = None
    for j in on_b:
        for v in (segs.a[j], segs.b[j]):
            d = float(np.linalg.norm(v - p))
            if touch < d <= room and (best is None or d < best[0]):
                best = (d, v.copy(), int(j))
    if best is None:
        return None
    _, v, j = best
    new = ln.copy()
    new[-1] = v
    return _finish(lines, i, end, new, "snapped", j, segs, p, v)


def _snap_exit(lines, i, end, ln, tol, segs: _Segments, bnd):
    """An end outside the domain: the clipping will end the line where it leaves the
    domain; where that is within ``tol`` of a corner of the outline, end it at the corner
    (a node that close to a corner would need cells as small as their distance)."""
    on_b = np.flatnonzero(segs.owner < 0)
    a, b = segs.a[on_b], segs.b[on_b]
    for k in range(len(ln) - 1, 0, -1):       # walking back from the end
        t, s = _ray_hits(ln[k], ln[k - 1], a, b)
        hit = (t >= 0) & (t <= 1) & (s >= 0) & (s <= 1)
        if not hit.any():
            continue
        j = int(np.flatnonzero(hit)[np.argmin(t[hit])])
        x = ln[k] + t[j] * (ln[k - 1] - ln[k])
        da, db = np.linalg.norm(x - a[j]), np.linalg.norm(x - b[j])
        if min(da, db) > tol or min(da, db) == 0.0:
            return None
        v = (a[j] if da <= db else b[j]).copy()
        new = np.vstack([ln[:k], v[None]])
        return _finish(lines, i, end, new, "snapped", on_b[j], segs, x, v)
    return None


def _land(lines, segs: _Segments, seg, x, tol, mover, direction, gap, bases):
    """Where an end of line ``mover`` lands near ``x`` on segment ``seg``: the nearest of
    the segment's end vertices and its crossings with other lines if one lies within
    ``tol``, within 45 degrees of the end's unit ``direction`` seen from the vertex the
    new last segment starts from (``bases = (far, near, reach)``: ``far``, the vertex
    before the end, where the end vertex itself moves, i.e. within ``reach`` of
    ``near``; else ``near``) and at no less than half the angle (or 15
    degrees) that landing at ``x`` makes with the target segment (a landing point
    farther aside would lay the new segment along the target: a sliver), and with no
    third constraint or outline segment within 5% of the new segment's length of its
    middle (it would run along that one), else ``x``
    (a crossing only of a line at 30
    degrees or more to ``direction``); a new point is inserted into the target line as
    a vertex.  None where a crossing of a line nearly parallel to the end lies closer
    than ``gap`` to ``x``."""
    owner, k = int(segs.owner[seg]), int(segs.index[seg])
    a, b = segs.a[seg], segs.b[seg]
    # a vertex of the target, or a point where another constraint crosses it, within
    # the tolerance is where the end goes: a junction that close to a corner or to
    # another junction would need cells as small as their distance
    cand = [a, b]
    other = np.flatnonzero((segs.owner != owner) & (segs.owner != mover))
    if other.size:
        t, u = _ray_hits(a, b, segs.a[other], segs.b[other])
        hit = (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
        xs = a + t[hit, None] * (b - a)
        # (not onto a line the end runs along: that junction would have no angle; and
        # if such a crossing lies nearer to the landing point than the gap is wide,
        # joining would only replace the gap by a smaller one)
        dd = segs.b[other[hit]] - segs.a[other[hit]]
        sin = np.abs(dd[:, 0] * direction[1] - dd[:, 1] * direction[0]) / \
            np.maximum(np.linalg.norm(dd, axis=1), 1e-300)
        along = sin < 0.5
        if along.any() and np.linalg.norm(xs[along] - x, axis=1).min() < gap:
            return None
        cand += list(xs[~along])
    cand = np.asarray(cand)
    d = np.linalg.norm(cand - x, axis=1)
    along = (b - a) / max(float(np.linalg.norm(b - a)), 1e-300)

    def sine(v):   # of the angle between the new last segment and the target
        v = np.atleast_2d(v)
        return np.abs(v[:, 0] * along[1] - v[:, 1] * along[0]) / np.maximum(
            np.linalg.norm(v, axis=1), 1e-300)
    far, near, reach = bases
    moves = np.linalg.norm(cand - near, axis=1) <= reach
    ahead = cand - np.where(moves[:, None], far, near)
    size = np.linalg.norm(ahead, axis=1)
    x_from = far if np.linalg.norm(x - near) <= reach else near
    sharp = sine(ahead) < 0.5 * min(0.5, float(sine(x - x_from)[0]))
    # (the landing point itself, where it is a vertex or crossing, always stays)
    d[(sharp | ((ahead @ direction) <= 0.0)) & (d > 0.0)] = np.inf
    # nor onto a point that lays the new segment along a third constraint (or the
    # outline): a line passing within 5% of its length of its middle runs along it
    start = np.where(moves[:, None], far, near)
    for c in np.flatnonzero(np.isfinite(d) & (d > 0.0) & (d <= tol)):
        mid = 0.5 * (start[c] + cand[c])
        close = segs.near(mid, 0.05 * size[c], exclude=mover)
        if np.any(segs.owner[close] != owner):
            d[c] = np.inf
    j = int(np.argmin(d))
    if d[j] <= tol:
        x = cand[j].copy()
        if j < 2:
            return x
    elif owner < 0:
        # onto the outline itself: on an axis-parallel edge exactly (a point 4e-19 inside
        # is a free end, not a junction with the boundary, in local coordinates only)
        x = x.copy()
        for k_ in (0, 1):
            if a[k_] == b[k_]:
                x[k_] = a[k_]
    if owner >= 0:
        ln = lines[owner]
        lines[owner] = np.vstack([ln[:k + 1], x[None], ln[k + 1:]])
    return x


def _finish(lines, i, end, new, action, seg, segs: _Segments, old, x):
    lines[i] = new if end == 1 else new[::-1].copy()
    owner = int(segs.owner[seg])
    target = "boundary" if owner < 0 else f"face_constraints[{segs.report[owner]}]"
    return GapJoin(constraint=int(segs.report[i]), end=end, action=action, target=target,
                   gap=float(np.linalg.norm(x - old)), point=(float(x[0]), float(x[1])))
