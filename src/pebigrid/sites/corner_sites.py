"""Sites that keep the cells at reflex corners of the domain convex.

A PEBI cell clipped by a non-convex outline is non-convex wherever a reflex corner of the
outline lies on its boundary with the cell on the corner's inner (reflex) side: MRST's 2D
``computeGeometry`` gets its area wrong, VTK's polyhedron volume too, and a two-point flux
over it is inconsistent.  :func:`reflex_corner_sites` puts ``k`` sites on a small circle
around every reflex corner, at equal angles inside the interior wedge; with no other site
in that circle the corner is a Voronoi vertex shared by exactly those ``k`` cells, their
separating faces are bisectors through the corner, and each cell is one convex piece of
the wedge (at most 150 degrees) clipped by one boundary edge.  Beside a fault, whose
circles no site may enter, the sites take other angles that still split the wedge into
convex cells, or the corner is paired with the fault's nearest site.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from ..geometry.polygons import Boundary

__all__ = ["CornerSites", "reflex_corners", "reflex_corner_sites"]

#: The largest interior angle [rad] one corner cell may span.
MAX_CORNER_WEDGE = np.deg2rad(150.0)


@dataclass(frozen=True, eq=False)
class CornerSites:
    """Sites of :func:`reflex_corner_sites`.

    Attributes
    ----------
    sites : (n, 2) float [m]
    corner : (n,) int
        Index (into :func:`reflex_corners`' result) of the corner of every site.
    centres, radii : (m, 2), (m,) float [m]
        The circle of every protected corner (no other site may enter it).
    skipped : (k,) int
        Reflex corners left unprotected (a constraint too close to fit a circle).
    """

    sites: NDArray[np.float64]
    corner: NDArray[np.int64]
    centres: NDArray[np.float64]
    radii: NDArray[np.float64]
    skipped: NDArray[np.int64]


def reflex_corners(bnd: Boundary):
    """``(points, first_direction, interior_angle)`` of the reflex corners of every ring:
    the corner, the unit direction of the edge leaving it (from which the interior angle
    is measured counter-clockwise into the domain), and that angle [rad] (> pi)."""
    pts, dirs, ang = [], [], []
    rings = [bnd.polygon.exterior] + list(bnd.polygon.interiors)
    for ring in rings:
        xy = np.asarray(ring.coords)[:-1]
        if len(xy) < 3:
            continue
        prev = xy - np.roll(xy, 1, axis=0)       # edge arriving at each vertex
        nxt = np.roll(xy, -1, axis=0) - xy       # edge leaving it
        # shapely orients the exterior counter-clockwise and holes clockwise: the domain
        # is on the left of every edge
        a_out = np.arctan2(nxt[:, 1], nxt[:, 0])
        a_back = np.arctan2(-prev[:, 1], -prev[:, 0])   # towards the previous vertex
        interior = (a_back - a_out) % (2 * np.pi)       # CCW from the leaving edge
        reflex = interior > np.pi * (1 + 1e-9)
        pts.append(xy[reflex])
        dirs.append(nxt[reflex] / np.linalg.norm(nxt[reflex], axis=1)[:, None])
        ang.append(interior[reflex])
    if not pts:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0)
    return np.vstack(pts), np.vstack(dirs), np.concatenate(ang)


def reflex_corner_sites(bnd: Boundary, size, *, avoid=None, avoid_radii=None,
                        radius_factor: float = 0.5) -> CornerSites:
    """Sites around the reflex corners of ``bnd`` (see the module docstring).

    Parameters
    ----------
    bnd : Boundary
    size : float or callable [m]
        The local cell size at the corners (``size(points) -> (n,)``).
    avoid : (k, 2) array_like of float [m], optional
        Points (other sites, constraint vertices) no corner circle may contain; a corner
        with one within twice its radius gets a smaller circle, down to a tenth of the
        size.  Where the equal split of a two-site corner falls in an avoided circle,
        the two sites take any angles that still give two convex cells; where no circle
        fits at all, the corner is paired with the nearest avoided site (radius 0): one
        new site as far from the corner, so the corner lies on the face between them
        (its circle, of that radius, is then in ``centres``/``radii``).  Otherwise the
        corner is skipped.
    avoid_radii : (k,) array_like of float [m], optional
        Circles (the faults' conformity circles, centred on ``avoid``) the corner sites
        must stay out of.
    radius_factor : float, default 0.5
        Corner circle radius over the local size.

    Returns
    -------
    CornerSites
    """
    P, D, A = reflex_corners(bnd)
    empty = CornerSites(np.zeros((0, 2)), np.zeros(0, np.int64), np.zeros((0, 2)),
                        np.zeros(0), np.zeros(0, np.int64))
    if len(P) == 0:
        return empty
    h = np.asarray(size(P), float).reshape(-1) if callable(size) else np.full(len(P), size)
    r = radius_factor * h
    # the circle must fit between the corner's neighbours on the outline
    ring = shapely.boundary(bnd.polygon)
    seg_a, seg_b = bnd.seg_start, bnd.seg_end
    for i, p in enumerate(P):
        d = _distance_to_other_edges(p, seg_a, seg_b)
        r[i] = min(r[i], 0.4 * d)
    del ring
    tree = cKDTree(avoid) if avoid is not None and len(avoid) else None
    sites, owner, cen, rad, skipped = [], [], [], [], []
    for i, (p, d, phi) in enumerate(zip(P, D, A)):
        k = int(np.ceil(phi / MAX_CORNER_WEDGE - 1e-9))
        ri = r[i]
        ok = False
        for _ in range(4):   # shrink the circle until nothing foreign is in it
            th = np.arctan2(d[1], d[0]) + phi * (2 * np.arange(k) + 1) / (2 * k)
            s = p + ri * np.column_stack([np.cos(th), np.sin(th)])
            if tree is None:
                ok = True
                break
            near = tree.query_ball_point(p, 2.0 * ri)
            clear = not near
            if clear and avoid_radii is not None:
                clear = bool(_outside_circles(s, tree, avoid_radii).all())
                if not clear and k == 2:
                    # the equal split meets a fault's circle: any two angles whose
                    # bisector splits the wedge into pieces of at most the largest
                    # corner wedge keep both cells convex
                    s2 = _two_clear_sites(p, d, phi, ri, tree, avoid_radii)
                    if s2 is not None:
                        s, clear = s2, True
            if clear:
                ok = True
                break
            ri *= 0.5
            if ri < 0.1 * h[i]:
                break
        if not ok and k == 2 and tree is not None and avoid_radii is not None:
            # no room for a circle of its own: pair the corner with the site nearest
            # to it (a fault's site), one new site as far from the corner
            s_pair = _partner_site(p, d, phi, tree, np.asarray(avoid_radii))
            if s_pair is not None:
                s, ri, ok = s_pair[0][None], s_pair[1], True
        if not ok or not shapely.contains_xy(bnd.polygon, s[:, 0], s[:, 1]).all():
            skipped.append(i)
            continue
        sites.append(s)
        owner.append(np.full(len(s), i))
        cen.append(p)
        rad.append(ri)
    if not sites:
        return CornerSites(empty.sites, empty.corner, empty.centres, empty.radii,
                           np.asarray(skipped, np.int64))
    return CornerSites(np.vstack(sites), np.concatenate(owner), np.vstack(cen),
                       np.asarray(rad), np.asarray(skipped, np.int64))


def _outside_circles(s, tree, avoid_radii):
    """Mask of the points ``s`` outside every circle of ``avoid_radii`` around the
    points of ``tree`` (the eight nearest centres are looked at)."""
    dd, j = tree.query(s, k=min(8, tree.n))
    dd = dd.reshape(len(s), -1)
    j = j.reshape(len(s), -1)
    return np.all(dd > np.asarray(avoid_radii)[np.minimum(j, tree.n - 1)], axis=1)


def _candidates(p, d, phi, r, num_angles=181):
    """``(angles, points)``: ``num_angles`` points at distance ``r`` from the corner
    ``p``, at angles spread over the interior wedge (counter-clockwise from the leaving
    edge ``d``, interior angle ``phi``)."""
    t = phi * (np.arange(num_angles) + 0.5) / num_angles
    a0 = np.arctan2(d[1], d[0])
    return t, p + r * np.column_stack([np.cos(a0 + t), np.sin(a0 + t)])


def _convex_split(t1, t2, phi):
    """Whether two sites equidistant from a corner, at angles ``t1`` and ``t2`` of its
    interior wedge ``phi``, split it into two cells of at most ``MAX_CORNER_WEDGE``
    each (their face runs through the corner at ``(t1 + t2) / 2``), a quarter of the
    wedge apart at least."""
    mid = 0.5 * (t1 + t2)
    return (mid >= phi - MAX_CORNER_WEDGE) & (mid <= MAX_CORNER_WEDGE) \
        & (np.abs(t2 - t1) >= 0.25 * phi)


def _two_clear_sites(p, d, phi, r, tree, avoid_radii):
    """Two sites at distance ``r`` from the corner ``p``, outside the avoided circles,
    splitting the wedge into two convex cells (:func:`_convex_split`); the pair nearest
    the equal split, or None."""
    t, cand = _candidates(p, d, phi, r)
    i = np.flatnonzero(_outside_circles(cand, tree, avoid_radii))
    if i.size < 2:
        return None
    t1, t2 = np.meshgrid(t[i], t[i], indexing="ij")
    good = (t1 < t2) & _convex_split(t1, t2, phi)
    if not good.any():
        return None
    cost = np.abs(t1 - 0.25 * phi) + np.abs(t2 - 0.75 * phi)
    a, b = np.unravel_index(np.argmin(np.where(good, cost, np.inf)), cost.shape)
    return cand[[i[a], i[b]]]


def _partner_site(p, d, phi, tree, avoid_radii):
    """One site that, with the existing site ``a`` nearest to the corner ``p``, makes
    the corner a Voronoi vertex of two convex cells: at ``|a - p|`` from the corner, at
    an angle that splits the wedge convexly with ``a`` (:func:`_convex_split`), outside
    every avoided circle, with no other avoided point nearly as close to the corner.
    Returns ``(site, radius)`` or None."""
    dd, j = tree.query(p, k=min(8, tree.n))
    dd, j = np.atleast_1d(dd), np.atleast_1d(j)
    sites = np.flatnonzero(avoid_radii[j] == 0)
    if sites.size == 0:
        return None
    first = sites[0]
    r = float(dd[first])
    # every other point (sites and constraint vertices alike) clearly farther away
    if r <= 0 or np.any(np.delete(dd, first) < 1.05 * r):
        return None
    a = tree.data[j[first]]
    t_a = (np.arctan2(a[1] - p[1], a[0] - p[0]) - np.arctan2(d[1], d[0])) % (2 * np.pi)
    if not 0 < t_a < phi:
        return None
    t, cand = _candidates(p, d, phi, r)
    good = _convex_split(t_a, t, phi) & _outside_circles(cand, tree, avoid_radii)
    if not good.any():
        return None
    # nearest the mirror image of a about the corner's bisector
    b = int(np.argmin(np.where(good, np.abs(t - (phi - t_a)), np.inf)))
    return cand[b], r


def _distance_to_other_edges(p, a, b):
    """Distance from corner ``p`` to the boundary edges that do not end at it."""
    d = b - a
    L2 = np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
    t = np.clip(np.einsum("ij,ij->i", p - a, d) / L2, 0.0, 1.0)
    dist = np.linalg.norm(a + t[:, None] * d - p, axis=1)
    at = (np.linalg.norm(a - p, axis=1) == 0) | (np.linalg.norm(b - p, axis=1) == 0)
    # the two edges at the corner: their far end vertices still count
    far = np.concatenate([b[np.linalg.norm(a - p, axis=1) == 0],
                          a[np.linalg.norm(b - p, axis=1) == 0]])
    cand = np.concatenate([dist[~at], np.linalg.norm(far - p, axis=1)])
    return float(cand.min()) if cand.size else np.inf
