"""Ladders: one row of cells spanning a narrow wedge between two faults.

Where two faults leave a junction at an acute angle, the wedge between them is narrower
than a cell for some distance.  One site per fault side there gives two rows of cells
each half the wedge wide -- slivers, and very small cells.  A *ladder* fills the narrow
part with one row of cells instead, each touching both faults:

* the rung sites ``p_0, p_1, ...`` run along the middle of the wedge; ``p_0`` is the
  wedge's shared site on the junction's circle (the merged wedge of
  :func:`pebigrid.sites.face_sites.surface_sites_2d`);
* a fault meeting the domain's boundary at an acute angle gets a ladder too, in the
  wedge between them: there the rung lines need only reach the boundary, which clips
  the cells;
* the faces between consecutive rung sites are their perpendicular bisectors; where a
  bisector crosses the two faults it gives one 1D vertex on each, ``a_k`` and ``b_k``;
* each vertex's circle passes through the two rung sites it lies between
  (``|a_k - p_(k-1)| = |a_k - p_k|`` by construction), so every rung site lies on four
  vertex circles (two per fault) and its mirror images across the faults are the sites
  on the faults' other sides: the faults are still traced exactly, for any choice of the
  rung sites.

Given ``a_k`` and ``b_k``, the next rung site is fixed: the mirror image of ``p_(k-1)``
across the line ``a_k b_k`` (the one point on both circles besides ``p_(k-1)``).  The free
choice is where the next bisector goes; it follows the cell size, at most
``LADDER_ASPECT`` times the wedge's width and growing by at most ``LADDER_GROWTH`` from
rung to rung, and the ladder ends where the wedge is ``LADDER_END_WIDTH`` local cell sizes
wide (two rows of cells fit there).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["Arm", "Ladder", "ladder", "LADDER_ASPECT", "LADDER_END_WIDTH", "LADDER_GROWTH"]

#: Largest length of a rung's cell (along the wedge) over the wedge's width there.
LADDER_ASPECT = 2.5
#: The ladder ends where the wedge is this many local cell sizes wide.
LADDER_END_WIDTH = 1.25
#: Largest ratio of the spacings of consecutive rung sites.
LADDER_GROWTH = 1.5
#: Most rungs of one ladder (a wedge of 1 degree from 0.01 to 1 cell sizes needs ~60).
MAX_RUNGS = 256


class Arm(NamedTuple):
    """A fault leaving the junction: its curve from the junction, the arc length at every
    curve point, the largest arc length a ladder vertex may take, and the arc lengths of
    the arm's mandatory vertices (corners of an exact polyline, where it meets other
    constraints): a rung line passes through each one it reaches."""

    curve: NDArray[np.float64]
    cum: NDArray[np.float64]
    limit: float
    stops: NDArray[np.float64] = np.zeros(0)


def _next_stop(arm: Arm, d: float):
    st = arm.stops[arm.stops > d * (1 + 1e-12)]
    return float(st[0]) if st.size else None


#: A stop less than this fraction of the rung spacing beyond a rung line (or before it)
#: takes the line (the rung cell grows by at most that much; a stop just past the next
#: rung site would squeeze its cell).
_SNAP = 0.75


class Ladder(NamedTuple):
    """A wedge's ladder: arc lengths (from the junction) of the 1D vertices on both arms
    (``a_1 .. a_(K+1)``, ``b_1 .. b_(K+1)``; the last pair closes the ladder, the arms'
    ordinary 1D cells start there), their circle radii, and the rung sites
    ``p_0 .. p_K`` (``p_k`` lies on the circles of vertices ``k`` and ``k + 1`` of both
    arms, vertex 0 being the junction)."""

    dist_a: NDArray[np.float64]
    dist_b: NDArray[np.float64]
    radius_a: NDArray[np.float64]
    radius_b: NDArray[np.float64]
    sites: NDArray[np.float64]


def _unit(v):
    return v / np.linalg.norm(v)


def _point(arm: Arm, d: float) -> NDArray[np.float64]:
    cv, cum = arm.curve, arm.cum
    k = int(np.clip(np.searchsorted(cum, d, side="right") - 1, 0, len(cv) - 2))
    ln = cum[k + 1] - cum[k]
    t = (d - cum[k]) / ln if ln > 0 else 0.0
    return cv[k] + t * (cv[k + 1] - cv[k])


def _crossing(arm: Arm, d_from: float, point, direction):
    """The smallest arc length beyond ``d_from`` (and within the arm's limit) where the
    arm crosses the line through ``point`` along ``direction``; None if it does not."""
    cv, cum = arm.curve, arm.cum
    nrm = np.array([-direction[1], direction[0]])
    f = (cv - point) @ nrm
    lo = f[:-1]
    hi = f[1:]
    cross = ((lo <= 0) & (hi > 0)) | ((lo >= 0) & (hi < 0))
    if not cross.any():
        return None
    i = np.flatnonzero(cross)
    t = lo[i] / (lo[i] - hi[i])
    d = cum[i] + t * (cum[i + 1] - cum[i])
    d = d[(d > d_from * (1 + 1e-12) + 1e-12 * cum[-1]) & (d <= arm.limit)]
    return float(d.min()) if d.size else None


def _cross(u, v) -> float:
    return float(u[0] * v[1] - u[1] * v[0])


def _line_distance(p, a, b) -> float:
    """Distance of ``p`` from the line through ``a`` and ``b``."""
    return abs(_cross(b - a, p - a)) / float(np.linalg.norm(b - a))


def _reflect(p, a, b):
    """Mirror image of ``p`` across the line through ``a`` and ``b``."""
    u = _unit(b - a)
    q = p - a
    return a + 2.0 * (q @ u) * u - q


def ladder(node, arm_a: Arm, arm_b: Arm, first_a: float, first_b: float, node_radius: float,
           size: Callable[[NDArray[np.float64]], float], first_site=None) -> Ladder | None:
    """The ladder of the wedge between ``arm_a`` and ``arm_b`` at the junction ``node``.

    Parameters
    ----------
    node : (2,) float [m]
        The junction.
    arm_a, arm_b : Arm
        The two faults bounding the wedge, as curves from the junction.
    first_a, first_b : float [m]
        Arc lengths of the merged wedge's first vertices (``a_1``, ``b_1``).
    node_radius : float [m]
        The junction circle's radius: ``p_0`` lies on it, on the bisector of the first
        vertices' directions.
    size : callable
        ``size(xy) -> float``: the cell size wanted at a point [m].
    first_site : (2,) float [m], optional
        ``p_0`` itself (on the junction's circle).  Where ``arm_b`` is the domain's
        boundary (a fault meeting it at an acute angle) the rung lines only need to
        reach it: ``dist_b`` and ``radius_b`` are then where they do, not 1D vertices.

    Returns
    -------
    Ladder, or None where the wedge is not narrower than ``LADDER_END_WIDTH`` cell sizes
    at its first vertices (the merged wedge's one shared site is all it needs).
    """
    node = np.asarray(node, float)
    a, b = _point(arm_a, first_a), _point(arm_b, first_b)
    p0 = node + node_radius * _unit(_unit(a - node) + _unit(b - node)) \
        if first_site is None else np.asarray(first_site, float)
    sites = [p0]
    da, db = [first_a], [first_b]
    va, vb = [a], [b]
    spacing_prev = None
    while len(sites) <= MAX_RUNGS:
        a, b = va[-1], vb[-1]
        width = float(np.linalg.norm(a - b))
        q = _reflect(sites[-1], a, b)       # the next rung site, fixed by a and b
        h = float(size(q))
        if not width < LADDER_END_WIDTH * h:
            break
        step = float(np.linalg.norm(q - sites[-1]))
        spacing = min(LADDER_ASPECT * width, h,
                      LADDER_GROWTH * (spacing_prev if spacing_prev else step))
        # the site after q: ``spacing`` ahead, midway between the arms
        ahead = _unit(_unit(_point(arm_a, da[-1] + spacing) - a) +
                      _unit(_point(arm_b, db[-1] + spacing) - b))
        c = q + spacing * ahead
        across = np.array([-ahead[1], ahead[0]])
        xa = _crossing(arm_a, da[-1], c, across)
        xb = _crossing(arm_b, db[-1], c, across)
        if xa is None or xb is None:
            break
        nxt = 0.5 * (_point(arm_a, xa) + _point(arm_b, xb))
        # the face between q and nxt: their perpendicular bisector, crossing both arms
        mid = 0.5 * (q + nxt)
        along = nxt - q
        bis = np.array([-along[1], along[0]])
        ya = _crossing(arm_a, da[-1], mid, bis)
        yb = _crossing(arm_b, db[-1], mid, bis)
        if ya is None or yb is None:
            break
        # a mandatory vertex reached (or nearly): the rung line goes through it, along
        # the bisector's direction
        sa, sb = _next_stop(arm_a, da[-1]), _next_stop(arm_b, db[-1])
        if sa is not None and sa <= ya + _SNAP * spacing:
            ya = sa
            yb = _crossing(arm_b, db[-1], _point(arm_a, sa), bis)
            if yb is None or (sb is not None and yb > sb * (1 + 1e-12)):
                break
        elif sb is not None and sb <= yb + _SNAP * spacing:
            yb = sb
            ya = _crossing(arm_a, da[-1], _point(arm_b, sb), bis)
            if ya is None or (sa is not None and ya > sa * (1 + 1e-12)):
                break
        # (a crossing a rounding error from a stop is on it)
        if sa is not None and abs(ya - sa) <= 1e-12 * arm_a.cum[-1]:
            ya = sa
        if sb is not None and abs(yb - sb) <= 1e-12 * arm_b.cum[-1]:
            yb = sb
        pa, pb = _point(arm_a, ya), _point(arm_b, yb)
        nxt = _reflect(q, pa, pb)
        # q must lie between its two faces (the rung lines a-b and pa-pb), inside the
        # wedge, and not much nearer to the next than to the last
        side_prev = _cross(b - a, q - a) * _cross(b - a, sites[-1] - a)
        side_next = _cross(pb - pa, q - pa) * _cross(pb - pa, nxt - pa)
        if not (side_prev < 0 and side_next < 0):
            break
        if _line_distance(q, pa, pb) < 0.3 * _line_distance(q, a, b):
            break
        sites.append(q)
        va.append(pa)
        vb.append(pb)
        da.append(ya)
        db.append(yb)
        spacing_prev = float(np.linalg.norm(nxt - q))
    if len(sites) == 1:
        return None
    # the closing vertices: half a step past the last rung site (their circles, which
    # reach across the wedge, stay clear of the arms' ordinary sites beyond)
    q, a, b = sites[-1], va[-2], vb[-2]
    ahead = _unit(q - _reflect(q, a, b))
    mid = q + 0.25 * spacing_prev * ahead
    bis = np.array([-ahead[1], ahead[0]])
    ya = _crossing(arm_a, da[-2], mid, bis)
    yb = _crossing(arm_b, db[-2], mid, bis)
    sa, sb = _next_stop(arm_a, da[-2]), _next_stop(arm_b, db[-2])
    if ya is not None and yb is not None and (sa is None or ya < sa) and \
            (sb is None or yb < sb) and ya < da[-1] and yb < db[-1]:
        va[-1], vb[-1] = _point(arm_a, ya), _point(arm_b, yb)
        da[-1], db[-1] = ya, yb
    P = np.array(sites)
    Va, Vb = np.array(va), np.array(vb)
    # vertex k (1-based) lies between sites k-1 and k: its circle passes through site k-1
    ra = np.linalg.norm(Va - P, axis=1)
    rb = np.linalg.norm(Vb - P, axis=1)
    return Ladder(np.array(da), np.array(db), ra, rb, P)
