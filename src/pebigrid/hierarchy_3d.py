"""The 0D-3D PEBI-conformity hierarchy (chapter 1.4.3, MRST ``upr``'s
``surfaceIntersections3D``, ``lineGrid3D``, ``surfaceGrid3D``, ``volumeGrid3D``).

A 3D PEBI grid whose faces trace intersecting planar fractures is built one dimension at
a time, each level conforming to the one below:

0. :func:`surface_intersections_3d`: the pairwise intersection segments of the convex
   planar polygons (1D *lines*), the points where three surfaces meet (*0D points*), and
   the lines split there so that lines meet only at their end points.
1. :func:`line_grid_3d`: a 1D grid of every line.  The site nearest a 0D point lies at
   exactly ``gamma`` from it on every line through the point; the others are spread
   equidistantly at about ``ds``.  1D cells are the 1D Voronoi cells clipped to the line.
2. :func:`surface_grid_3d`: a 2D PEBI grid of every polygon, in the polygon's plane.  Every
   1D site is duplicated at ``+-gamma`` along the in-plane normal of its line, so the
   bisector of the pair is the line; one site on the circle through the last pair,
   centred at the free end of a line that ends inside the polygon, stops the chain of
   faces there (of the arc beyond the end, the point farthest from the other surface of
   the line).  Background sites come from DistMesh
   (:func:`pebigrid.distmesh_2d`, constraint sites fixed); those inside the *vertex
   circles* (centred at a 1D node ``v``, radius ``sqrt(|v - p|^2 + gamma^2)``, ``p`` its
   1D site) are removed.  Because ``|x - y|^2 - |x - q|^2`` is affine in ``x``, a pair's
   face covers a whole 1D cell exactly when no other site lies in the circles of the
   cell's two end nodes: this is checked, and the 1D cells are checked to be faces.
   Background sites of one surface lying in the circumsphere ``|x - v| < |v - s|`` of a
   2D node of another surface sharing a line with it (sharp angles) would cut that
   surface's faces in 3D at any offset: they are removed and the grid rebuilt (a few
   rounds).
3. :func:`volume_grid_3d`: every 2D site is duplicated at ``+-gamma`` along the surface
   normal; a *tip site* beyond every rim edge of a 2D grid (in the plane, at distance
   ``sqrt(d^2 + gamma^2)`` from the edge, ``d`` the distance of the cell's site) makes the
   rim an edge of the 3D grid; Cartesian background sites inside a *vertex ball* (centred
   at a 2D grid node, radius ``sqrt(|v - s|^2 + gamma^2)``) are removed.  By the same
   affine argument every 2D cell is then exactly a face of the 3D grid; the balls are
   checked against every other site, and a site of another surface inside a ball (two
   surfaces meeting at a sharp angle, or too close) raises
   :class:`~pebigrid.errors.ConstraintConflictError` naming both surfaces and where.

The offsets must decrease with the dimension (the chapter uses ``gamma = ds / [1, 4, 8]``):
along a line where two surfaces meet at an angle ``theta`` the pair sites keep both
surfaces' faces only while ``tan(theta / 2) > gamma_3 / gamma_2`` (53 degrees with the
chapter's offsets).  :func:`volume_grid_3d` therefore computes, exactly, the largest
offset keeping every 2D cell a face (``D / (2 c)`` over the 2D nodes ``v`` and the other
surfaces' sites ``b``, ``D = |v - b|^2 - |v - s|^2``, ``c = |(v - b) . n_b|``) and uses
``1 / 1.25`` of it where that is below ``gamma_3``, on the surfaces joined by lines (one
offset per connected set: the sites around a line are cospherical only with equal
offsets; the offset cannot vary along a surface without making its faces power cells),
never below ``min_gamma`` (default ``gamma_3 / 4``).  Measured with the chapter's offsets
(``ds = 0.25``): two rectangles crossing along a line through both (X) or ending inside
one (T) are conformal from 90 down to 30 degrees (offset 0.0134 at 30, coverage 1,
overshoot <= 0.4 %, TPFA error 1e-12); the symmetric X down to 20.  Sharper angles (or
``min_gamma`` too large) are refused, naming both surfaces, never silently lost.  A line
crossing a rim obliquely (the chapter's vertical rectangle turned by 60 degrees or more
about the vertical) is still refused: the rim cells there are large.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from .errors import ConstraintConflictError, InvalidGeometryError
from .grid import Grid

__all__ = [
    "LineGrid3D",
    "SurfaceGrid3D",
    "SurfaceIntersections3D",
    "elliptic_surface_3d",
    "line_grid_3d",
    "surface_grid_3d",
    "surface_intersections_3d",
    "volume_grid_3d",
]

#: Polygons deviating from their best-fit plane by more than this (relative to their
#: diameter) are not planar.
_PLANAR_TOL = 1e-9
#: Geometric coincidence (points, segment ends, rim contact) relative to the length scale.
_TOL = 1e-9
#: A site is inside a vertex circle/ball when ``d^2 < r^2 (1 - _STRICT)`` (ties, such as
#: the cospherical sites around a line, are not conflicts).
_STRICT = 1e-8
#: Background sites are removed when ``d^2 < r^2 (1 + _CLEAR)`` (no sliver faces from
#: background sites on a ball).
_CLEAR = 1e-3


# ----------------------------------------------------------------------------- surfaces
def elliptic_surface_3d(centre: ArrayLike, a: float, b: float, alpha: float, beta: float,
                        gamma: float, num_points: int = 16) -> NDArray[np.float64]:
    """A planar convex polygon approximating an ellipse (a hydraulic fracture).

    The ellipse ``(a cos t, b sin t, 0)`` in the xy-plane is rotated by ``alpha`` about the
    z axis (the direction of the ``a`` axis), then by ``gamma`` (the dip) about the
    *strike direction*, the x axis rotated by ``beta`` about the z axis, and moved to
    ``centre`` (right-hand rotations, radians).  This is MRST's convention (adapted there
    from PorePy): with the chapter's call ``elliptic_surface_3d([3, 3, 3], 1.5, 1.5, 0, 0,
    pi/2)`` the strike is the x axis and a dip of 90 degrees turns the circle into the
    vertical plane ``y = 3`` (the xz-plane through the centre), which is why it meets the
    chapter's horizontal ``z = 3.3`` and vertical ``x = 3`` rectangles in six lines.

    Parameters
    ----------
    centre : (3,) array_like of float [m]
    a, b : float [m]
        Semi-axes (positive).
    alpha : float [rad]
        Rotation of the ``a`` axis from the x axis, in the xy-plane, before the dip.
    beta : float [rad]
        Strike direction, measured from the x axis in the xy-plane.
    gamma : float [rad]
        Dip: rotation about the strike direction.
    num_points : int, default 16
        Number of polygon vertices (MRST ``numPoints``, default 16), at the angles
        ``2 pi k / num_points``; at least 3.

    Returns
    -------
    (num_points, 3) ndarray of float [m]
        The vertices, counter-clockwise about the rotated z axis.

    Raises
    ------
    InvalidGeometryError
        Non-finite input, non-positive semi-axes, fewer than 3 points.

    See Also
    --------
    surface_intersections_3d
    MRST ``ellipticSurface3D(center, a, b, alpha, beta, gamma)``.

    Examples
    --------
    >>> p = elliptic_surface_3d([3, 3, 3], 1.5, 1.5, 0, 0, np.pi / 2)
    >>> p.shape, bool(np.allclose(p[:, 1], 3)), bool(np.allclose(
    ...     np.linalg.norm(p - [3, 3, 3], axis=1), 1.5))
    ((16, 3), True, True)
    """
    try:
        c = np.asarray(centre, dtype=float).ravel()
        vals = np.array([a, b, alpha, beta, gamma], dtype=float)
    except (TypeError, ValueError):
        raise InvalidGeometryError("elliptic_surface_3d: centre and sizes must be numbers"
                                   ) from None
    if c.shape != (3,) or not np.all(np.isfinite(c)) or not np.all(np.isfinite(vals)):
        raise InvalidGeometryError(
            f"elliptic_surface_3d: centre must be 3 finite numbers and the sizes and angles "
            f"finite, got centre={centre!r}, a={a!r}, b={b!r}")
    if not (vals[0] > 0 and vals[1] > 0):
        raise InvalidGeometryError(
            f"elliptic_surface_3d: semi-axes must be positive, got a={a!r}, b={b!r}")
    n = int(num_points)
    if n != num_points or n < 3:
        raise InvalidGeometryError(f"num_points must be an integer >= 3, got {num_points!r}")
    t = 2 * np.pi * np.arange(n) / n
    ref = np.column_stack([vals[0] * np.cos(t), vals[1] * np.sin(t), np.zeros(n)])
    z = np.array([0.0, 0.0, 1.0])
    strike = _rotation(z, vals[3]) @ np.array([1.0, 0.0, 0.0])
    R = _rotation(strike, vals[4]) @ _rotation(z, vals[2])
    return c + ref @ R.T


def _rotation(axis: NDArray, angle: float) -> NDArray[np.float64]:
    """Right-hand rotation by ``angle`` about the unit vector ``axis`` (Rodrigues)."""
    k = axis / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)


@dataclass(frozen=True, eq=False)
class _Plane:
    """Frame of a planar polygon: ``x = centre + u e1 + v e2``; ``(e1, e2, normal)`` is
    right-handed, ``e1`` horizontal where the plane is not."""

    centre: NDArray[np.float64]
    e1: NDArray[np.float64]
    e2: NDArray[np.float64]
    normal: NDArray[np.float64]

    def to_2d(self, x: ArrayLike) -> NDArray[np.float64]:
        q = np.asarray(x, dtype=float) - self.centre
        return np.column_stack([q @ self.e1, q @ self.e2])

    def to_3d(self, q: ArrayLike) -> NDArray[np.float64]:
        q = np.asarray(q, dtype=float).reshape(-1, 2)
        return self.centre + q[:, :1] * self.e1 + q[:, 1:] * self.e2

    def dir_2d(self, d: ArrayLike) -> NDArray[np.float64]:
        d = np.asarray(d, dtype=float).reshape(-1, 3)
        return np.column_stack([d @ self.e1, d @ self.e2])


def _as_polygon(s, k: int):
    """Validate surface ``k``: a convex planar polygon; returns (vertices (m, 3) ordered
    counter-clockwise about the frame normal, frame, 2D vertices)."""
    import shapely

    what = f"surfaces[{k}]"
    try:
        p = np.asarray(s, dtype=float)
    except (TypeError, ValueError):
        raise InvalidGeometryError(f"{what} must be a (k, 3) array of polygon vertices"
                                   ) from None
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 3:
        raise InvalidGeometryError(
            f"{what}: a planar polygon is a (k, 3) array with k >= 3, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InvalidGeometryError(f"{what}: polygon contains NaN or inf")
    diam = float(np.ptp(p, axis=0).max())
    if diam <= 0:
        raise InvalidGeometryError(f"{what}: polygon has zero area (its vertices coincide)")
    keep = np.linalg.norm(p - np.roll(p, 1, axis=0), axis=1) > 1e-12 * diam
    p = p[keep]
    c = p.mean(axis=0)
    _, sv, vt = np.linalg.svd(p - c)
    if len(p) < 3 or sv[1] <= 1e-10 * diam:
        raise InvalidGeometryError(
            f"{what}: polygon has zero area (its vertices are collinear or coincide)")
    n = vt[2] * np.sign(vt[2][np.argmax(np.abs(vt[2]))])
    dev = float(np.abs((p - c) @ n).max())
    if dev > _PLANAR_TOL * diam:
        raise InvalidGeometryError(
            f"{what}: polygon is not planar (a vertex lies {dev:.3g} off its best-fit plane; "
            f"tolerance {_PLANAR_TOL * diam:.3g})")
    z = np.array([0.0, 0.0, 1.0])
    e1 = np.cross(z, n)
    if np.linalg.norm(e1) < 1e-6:
        e1 = np.array([1.0, 0.0, 0.0]) - n[0] * n
    e1 /= np.linalg.norm(e1)
    frame = _Plane(c, e1, np.cross(n, e1), n)
    q = frame.to_2d(p)
    area = 0.5 * float(np.sum(q[:, 0] * np.roll(q[:, 1], -1) - np.roll(q[:, 0], -1) * q[:, 1]))
    if abs(area) <= 1e-12 * diam * diam:
        raise InvalidGeometryError(f"{what}: polygon has zero area")
    if area < 0:
        p, q = p[::-1].copy(), q[::-1].copy()
    poly = shapely.Polygon(q)
    if not poly.is_valid:
        raise InvalidGeometryError(f"{what}: polygon intersects itself")
    d0 = np.roll(q, -1, axis=0) - q
    d1 = np.roll(d0, -1, axis=0)
    turn = d0[:, 0] * d1[:, 1] - d0[:, 1] * d1[:, 0]
    bad = np.flatnonzero(turn < -1e-9 * np.linalg.norm(d0, axis=1) * np.linalg.norm(d1, axis=1))
    if bad.size:
        x = p[(bad[0] + 1) % len(p)]
        raise InvalidGeometryError(
            f"{what}: polygon is not convex (reflex vertex at ({x[0]:.10g}, {x[1]:.10g}, "
            f"{x[2]:.10g})); split it into convex polygons")
    p.flags.writeable = False
    return p, frame, q


# ----------------------------------------------------------------------------- level 0
@dataclass(frozen=True, eq=False)
class SurfaceIntersections3D:
    """Intersections of convex planar surfaces (see :func:`surface_intersections_3d`).

    Attributes
    ----------
    polygons : tuple of (k, 3) ndarray of float [m]
        The validated surfaces (vertices counter-clockwise about their frame normal).
    lines : (m, 2, 3) ndarray of float [m]
        End points of the intersection lines, split so that two lines meet only at end
        points (the 0D points); an end at a 0D point has exactly its coordinates.
    line_surfaces : (m, 2) ndarray of int64
        The two surfaces (indices into ``polygons``, increasing) each line lies on.
    line_points : (m, 2) ndarray of int64
        For each end of each line, the index of the 0D point it is, -1 for none.
    points : (p, 3) ndarray of float [m]
        The 0D points: where three surfaces meet (and lines cross or touch).
    surface_lines : tuple of (l,) ndarray of int64
        For every surface, the lines lying on it.
    length_scale : float [m]
        Diameter of the bounding box of all surfaces (tolerances are relative to it).
    """

    polygons: tuple
    lines: NDArray[np.float64]
    line_surfaces: NDArray[np.int64]
    line_points: NDArray[np.int64]
    points: NDArray[np.float64]
    surface_lines: tuple
    length_scale: float
    _frames: tuple = field(repr=False, default=())

    @property
    def num_lines(self) -> int:
        return int(self.lines.shape[0])

    @property
    def num_points(self) -> int:
        return int(self.points.shape[0])

    @property
    def num_surfaces(self) -> int:
        return len(self.polygons)


def _clip_line(x0, u, poly, frame, tol):
    """Parameter interval ``[t0, t1]`` of ``x0 + t u`` inside the convex polygon (or
    None)."""
    a = poly
    w = np.cross(frame.normal, np.roll(a, -1, axis=0) - a)      # inward edge normals
    w /= np.linalg.norm(w, axis=1)[:, None]
    den = w @ u
    num = -np.einsum("ij,ij->i", w, x0 - a)                     # den t >= num
    par = np.abs(den) <= 1e-12
    if np.any(par & (num > tol)):
        return None
    lo = num[den > 1e-12] / den[den > 1e-12]
    hi = num[den < -1e-12] / den[den < -1e-12]
    t0 = float(lo.max(initial=-np.inf))
    t1 = float(hi.min(initial=np.inf))
    return (t0, t1) if np.isfinite(t0) and np.isfinite(t1) and t1 >= t0 else None


def _pair_segment(i, j, P, F, Q, tol, scale):
    """The segment where surfaces ``i`` and ``j`` meet, or None."""
    import shapely

    ni, nj = F[i].normal, F[j].normal
    u = np.cross(ni, nj)
    s = float(np.linalg.norm(u))
    if s < 1e-9:
        if abs(float((F[j].centre - F[i].centre) @ ni)) > tol:
            return None
        inter = shapely.Polygon(Q[i]).intersection(shapely.Polygon(F[i].to_2d(P[j])))
        if inter.area > 1e-12 * scale ** 2:
            x = F[i].to_3d(np.asarray(inter.centroid.coords)[0])[0]
            raise ConstraintConflictError(
                f"surfaces[{i}] and surfaces[{j}] are coplanar and overlap near "
                f"({x[0]:.10g}, {x[1]:.10g}, {x[2]:.10g}); merge them into one surface")
        return None
    u /= s
    A = np.vstack([ni, nj, u])
    x0 = np.linalg.solve(A, [ni @ F[i].centre, nj @ F[j].centre, u @ F[i].centre])
    ti = _clip_line(x0, u, P[i], F[i], tol)
    tj = _clip_line(x0, u, P[j], F[j], tol)
    if ti is None or tj is None:
        return None
    t0, t1 = max(ti[0], tj[0]), min(ti[1], tj[1])
    if t1 - t0 <= tol:
        return None
    return np.array([x0 + t0 * u, x0 + t1 * u])


def _segment_crossing(a0, a1, b0, b1, tol):
    """Point where segments ``a`` and ``b`` meet (within ``tol``), ``None``, or
    ``"overlap"`` for collinear overlapping segments."""
    da, db = a1 - a0, b1 - b0
    la, lb = np.linalg.norm(da), np.linalg.norm(db)
    ua, ub = da / la, db / lb
    cr = np.cross(ua, ub)
    if np.linalg.norm(cr) < 1e-9:
        off = np.linalg.norm(np.cross(b0 - a0, ua))
        if off > tol:
            return None
        s0, s1 = sorted([(b0 - a0) @ ua, (b1 - a0) @ ua])
        if min(s1, la) - max(s0, 0.0) > tol:
            return "overlap"
        return None
    # closest points of the two lines
    r = b0 - a0
    m = np.array([[ua @ ua, -(ua @ ub)], [ua @ ub, -(ub @ ub)]])
    s, t = np.linalg.solve(m, [r @ ua, r @ ub])
    if not (-tol <= s <= la + tol and -tol <= t <= lb + tol):
        return None
    pa, pb = a0 + s * ua, b0 + t * ub
    if np.linalg.norm(pa - pb) > tol:
        return None
    return 0.5 * (pa + pb)


def surface_intersections_3d(polygons: Sequence[ArrayLike]) -> SurfaceIntersections3D:
    """Intersection lines and points of convex planar polygons.

    Parameters
    ----------
    polygons : sequence of (k, 3) array_like of float [m]
        Convex planar polygons (either orientation, closed or open ring), in any
        coordinates (map coordinates need no shifting).

    Returns
    -------
    SurfaceIntersections3D
        ``lines`` (split at the 0D points, so that lines meet only at end points), the two
        surfaces of every line, the 0D points, and the lines on every surface.  Surfaces
        that only touch in a point give no line.

    Raises
    ------
    InvalidGeometryError
        A polygon that is malformed, has NaN, zero area, is not planar (to ``1e-9`` of its
        diameter) or not convex, naming it.
    ConstraintConflictError
        Two coplanar surfaces that overlap; three surfaces sharing one line (two
        intersection lines overlapping).

    See Also
    --------
    line_grid_3d, surface_grid_3d, volume_grid_3d
    MRST ``surfaceIntersections3D``.

    Examples
    --------
    >>> surf = [elliptic_surface_3d([3, 3, 3], 1.5, 1.5, 0, 0, np.pi / 2),
    ...         [[2, 2, 3.3], [5, 2, 3.3], [5, 4, 3.3], [2, 4, 3.3]],
    ...         [[3, 1, 1], [3, 5, 1], [3, 5, 5], [3, 1, 5]]]
    >>> I = surface_intersections_3d(surf)
    >>> I.num_lines, I.points.round(12).tolist()
    (6, [[3.0, 3.0, 3.3]])
    """
    try:
        ns = len(polygons)
    except TypeError:
        raise InvalidGeometryError("polygons must be a sequence of (k, 3) arrays") from None
    P, F, Q = [], [], []
    for k in range(ns):
        p, f, q = _as_polygon(polygons[k], k)
        P.append(p)
        F.append(f)
        Q.append(q)
    allp = np.vstack(P) if P else np.zeros((1, 3))
    L = float(np.linalg.norm(np.ptp(allp, axis=0))) or 1.0
    ulp = 64 * np.finfo(float).eps * float(np.abs(allp).max())
    tol = _TOL * L + ulp
    segs, pairs = [], []
    for i in range(ns):
        for j in range(i + 1, ns):
            sg = _pair_segment(i, j, P, F, Q, tol, L)
            if sg is not None:
                segs.append(sg)
                pairs.append((i, j))
    # 0D points: segments sharing a surface that meet
    pts: list[NDArray] = []
    for a in range(len(segs)):
        for b in range(a + 1, len(segs)):
            if not set(pairs[a]) & set(pairs[b]):
                continue
            x = _segment_crossing(segs[a][0], segs[a][1], segs[b][0], segs[b][1], tol)
            if x is None:
                continue
            if isinstance(x, str):
                common = sorted(set(pairs[a]) | set(pairs[b]))
                raise ConstraintConflictError(
                    f"surfaces{common} share one intersection line near "
                    f"{tuple(np.round(segs[a].mean(axis=0), 10).tolist())}: three surfaces "
                    f"through one line are not supported")
            if not any(np.linalg.norm(x - y) <= 10 * tol for y in pts):
                pts.append(x)
    points = np.array(pts, dtype=float).reshape(-1, 3)
    lines, lsurf, lpts = [], [], []
    for sg, pr in zip(segs, pairs):
        a0, a1 = sg
        d = a1 - a0
        ln = float(np.linalg.norm(d))
        u = d / ln
        t = [0.0, ln]
        idx = [-1, -1]
        for k, x in enumerate(points):
            s = float((x - a0) @ u)
            if np.linalg.norm(a0 + s * u - x) > 10 * tol or not (-10 * tol <= s <= ln + 10 * tol):
                continue
            if s <= 10 * tol:
                idx[0] = k
            elif s >= ln - 10 * tol:
                idx[-1] = k
            else:
                t.insert(-1, s)
                idx.insert(-1, k)
        order = np.argsort(t, kind="stable")
        t = [t[o] for o in order]
        idx = [idx[o] for o in order]
        ends = [points[k] if k >= 0 else a0 + tt * u for tt, k in zip(t, idx)]
        ends[0] = points[idx[0]] if idx[0] >= 0 else a0
        ends[-1] = points[idx[-1]] if idx[-1] >= 0 else a1
        for m in range(len(t) - 1):
            lines.append([ends[m], ends[m + 1]])
            lsurf.append(pr)
            lpts.append((idx[m], idx[m + 1]))
    lines_a = np.array(lines, dtype=float).reshape(-1, 2, 3)
    lsurf_a = np.array(lsurf, dtype=np.int64).reshape(-1, 2)
    lpts_a = np.array(lpts, dtype=np.int64).reshape(-1, 2)
    surface_lines = tuple(np.flatnonzero((lsurf_a == k).any(axis=1)) for k in range(ns))
    for a in (lines_a, lsurf_a, lpts_a, points, *surface_lines):
        a.flags.writeable = False
    return SurfaceIntersections3D(tuple(P), lines_a, lsurf_a, lpts_a, points, surface_lines,
                                  L, tuple(F))


# ----------------------------------------------------------------------------- level 1
@dataclass(frozen=True, eq=False)
class LineGrid3D:
    """The 1D grid of one intersection line (see :func:`line_grid_3d`).

    Attributes
    ----------
    line : int
        Index of the line in :attr:`SurfaceIntersections3D.lines`.
    surfaces : (2,) ndarray of int64
        The two surfaces the line lies on.
    sites : (k, 3) ndarray of float [m]
        The 1D sites, ordered from the line's first end point to its second.
    nodes : (k + 1, 3) ndarray of float [m]
        Cell boundaries: the first end point, the midpoints of consecutive sites, the
        second end point (cell ``i`` runs from ``nodes[i]`` to ``nodes[i + 1]``).
    end_points : (2,) ndarray of int64
        The 0D point at each end, -1 for none.
    """

    line: int
    surfaces: NDArray[np.int64]
    sites: NDArray[np.float64]
    nodes: NDArray[np.float64]
    end_points: NDArray[np.int64]

    @property
    def num_cells(self) -> int:
        return int(self.sites.shape[0])

    @property
    def direction(self) -> NDArray[np.float64]:
        """Unit vector from the first end point to the second."""
        d = self.nodes[-1] - self.nodes[0]
        return d / np.linalg.norm(d)


def _positive(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidGeometryError(f"{name} must be a positive number, got {value!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise InvalidGeometryError(f"{name} must be a positive number, got {value!r}")
    return v


def _line_params(length: float, at_a: bool, at_b: bool, gamma: float, ds: float,
                 tol: float, what: str):
    """Site parameters along a line of ``length`` (0D points at the flagged ends)."""
    if at_a and at_b:
        inner = length - 2 * gamma
        if inner < -tol:
            raise ConstraintConflictError(
                f"{what} joins two 0D points {length:.6g} apart, less than 2 gamma = "
                f"{2 * gamma:.6g}: decrease gamma")
        if inner <= tol:
            return np.array([0.5 * length])
        m = max(1, int(round(inner / ds)))
        t = gamma + inner * np.arange(m + 1) / m
        t[-1] = length - gamma
        return t
    if at_a or at_b:
        inner = length - gamma
        if inner <= tol:
            raise ConstraintConflictError(
                f"{what} is {length:.6g} long, not longer than gamma = {gamma:.6g} from its "
                f"0D point: decrease gamma")
        k = max(1, int(round(inner / ds + 0.5)))
        h = inner / (k - 0.5)
        t = gamma + h * np.arange(k)
        return t if at_a else (length - t)[::-1]
    k = max(1, int(round(length / ds)))
    return (np.arange(k) + 0.5) * (length / k)


def line_grid_3d(intersections: SurfaceIntersections3D, gamma: float,
                 ds: float | None = None) -> list[LineGrid3D]:
    """1D PEBI grids of all intersection lines.

    Parameters
    ----------
    intersections : SurfaceIntersections3D
        From :func:`surface_intersections_3d`.
    gamma : float [m]
        Distance of the site nearest to a 0D point from it, the same on every line through
        the point (exactly, to round-off): the 2D grids rely on it.
    ds : float [m], optional
        Target distance between the other sites, spread equidistantly between the sites
        fixed by ``gamma`` (a free line end gets a half cell).  Default ``gamma`` (the
        chapter calls ``lineGrid3D(intersections, gamma(1))`` with ``gamma(1) = ds``).

    Returns
    -------
    list of LineGrid3D
        One per line, in the order of ``intersections.lines``.

    Raises
    ------
    InvalidGeometryError
        Non-positive ``gamma`` or ``ds``.
    ConstraintConflictError
        A line not longer than ``gamma`` from its 0D point (``2 gamma`` between two).

    See Also
    --------
    surface_intersections_3d, surface_grid_3d
    MRST ``lineGrid3D``.

    Examples
    --------
    >>> I = surface_intersections_3d([[[0, 0, 0], [2, 0, 0], [2, 0, 2], [0, 0, 2]],
    ...                               [[1, -1, 0], [1, 1, 0], [1, 1, 2], [1, -1, 2]],
    ...                               [[0, -1, 1], [2, -1, 1], [2, 1, 1], [0, 1, 1]]])
    >>> g = line_grid_3d(I, 0.25)
    >>> len(g), {round(float(np.linalg.norm(x.sites - I.points[0], axis=1).min()), 12)
    ...          for x in g}
    (6, {0.25})
    """
    if not isinstance(intersections, SurfaceIntersections3D):
        raise InvalidGeometryError("intersections must come from surface_intersections_3d")
    g = _positive("gamma", gamma)
    h = g if ds is None else _positive("ds", ds)
    tol = _TOL * intersections.length_scale
    out = []
    for k in range(intersections.num_lines):
        a, b = intersections.lines[k]
        ln = float(np.linalg.norm(b - a))
        u = (b - a) / ln
        ends = intersections.line_points[k]
        what = (f"line {k} (surfaces[{intersections.line_surfaces[k, 0]}] and "
                f"surfaces[{intersections.line_surfaces[k, 1]}])")
        t = _line_params(ln, ends[0] >= 0, ends[1] >= 0, g, h, tol, what)
        sites = a + t[:, None] * u
        # the sites next to 0D points at exactly gamma from the point
        if ends[0] >= 0:
            sites[0] = a + g * u
        if ends[1] >= 0:
            sites[-1] = b - g * u
        nodes = np.vstack([a, 0.5 * (sites[1:] + sites[:-1]), b])
        for arr in (sites, nodes):
            arr.flags.writeable = False
        surf = intersections.line_surfaces[k].copy()
        ep = ends.copy()
        surf.flags.writeable = False
        ep.flags.writeable = False
        out.append(LineGrid3D(k, surf, sites, nodes, ep))
    return out


# ----------------------------------------------------------------------------- level 2
@dataclass(frozen=True, eq=False)
class SurfaceGrid3D:
    """The 2D PEBI grid of one surface, in its plane (see :func:`surface_grid_3d`).

    A 2D point ``(u, v)`` is the 3D point ``centre + u e1 + v e2``.

    Attributes
    ----------
    surface : int
        Index of the surface.
    grid : Grid
        2D clipped PEBI grid of the polygon in plane coordinates; ``face_constraint`` of a
        face along an intersection line is the line's index.
    centre, e1, e2, normal : (3,) ndarray of float
        The plane's frame (``e1``, ``e2``, ``normal`` orthonormal, right-handed).
    polygon : (k, 2) ndarray of float [m]
        The polygon in plane coordinates (counter-clockwise).
    lines : (l,) ndarray of int64
        The intersection lines on the surface.
    line_faces : tuple of (k,) ndarray of int64
        Per line in ``lines``, the face of ``grid`` along each of its 1D cells, in order.
    num_fixed_sites : int
        Constraint sites (pairs and line-end sites): ``grid`` cells ``0 ..`` come first.
    """

    surface: int
    grid: Grid
    centre: NDArray[np.float64]
    e1: NDArray[np.float64]
    e2: NDArray[np.float64]
    normal: NDArray[np.float64]
    polygon: NDArray[np.float64]
    lines: NDArray[np.int64]
    line_faces: tuple
    num_fixed_sites: int
    info: dict = field(default_factory=dict, repr=False)

    def to_3d(self, points: ArrayLike) -> NDArray[np.float64]:
        """3D coordinates of plane points ``(n, 2)``."""
        q = np.asarray(points, dtype=float).reshape(-1, 2)
        return self.centre + q[:, :1] * self.e1 + q[:, 1:] * self.e2

    @property
    def nodes_3d(self) -> NDArray[np.float64]:
        """The grid's nodes in 3D."""
        return self.to_3d(self.grid.nodes)

    @property
    def sites_3d(self) -> NDArray[np.float64]:
        """The grid's sites in 3D."""
        return self.to_3d(self.grid.sites)


def _empty_pairs(centres, radii2, pts, exclude, strict):
    """Pairs ``(circle, point)`` with the point strictly inside the circle/ball, skipping
    points listed in ``exclude[circle]`` (a set per circle or None)."""
    if not len(centres) or not len(pts):
        return []
    tree = cKDTree(pts)
    hits = tree.query_ball_point(centres, np.sqrt(radii2))
    out = []
    for c, lst in enumerate(hits):
        for p in lst:
            if exclude is not None and p in exclude[c]:
                continue
            d2 = float(np.sum((pts[p] - centres[c]) ** 2))
            if d2 < radii2[c] * (1 - strict):
                out.append((c, p))
    return out


def _polygon_distance(poly2, x):
    """Signed distance of 2D points to a convex polygon (negative inside)."""
    from .optimize.distmesh import polygon_signed_distance

    return polygon_signed_distance(poly2)(np.asarray(x, float).reshape(-1, 2))


def _surface_constraints(k, plane, poly2, grids_1d, I, gamma, tol):
    """Fixed sites of surface ``k`` (pairs per 1D site, then line-end sites), vertex
    circles of the 1D nodes, and bookkeeping."""
    lines = I.surface_lines[k]
    pairs, ends, cen, rad2, owner, cells_of = [], [], [], [], [], []
    npair = 0
    for li in lines:
        g = grids_1d[li]
        q = plane.to_2d(g.sites)
        nd = plane.to_2d(g.nodes)
        u = nd[-1] - nd[0]
        u /= np.linalg.norm(u)
        m = np.array([-u[1], u[0]])
        nc = len(q)
        plus = q + gamma * m
        minus = q - gamma * m
        pairs.append(np.vstack([plus, minus]))
        cells_of.append(np.column_stack([npair + np.arange(nc), npair + nc + np.arange(nc)]))
        npair += 2 * nc
        # vertex circles at every 1D node: radius^2 = |v - p|^2 + gamma^2
        d_lo = np.sum((nd[:-1] - q) ** 2, axis=1)
        d_hi = np.sum((nd[1:] - q) ** 2, axis=1)
        r2 = np.maximum(np.r_[d_lo, 0.0], np.r_[0.0, d_hi]) + gamma ** 2
        cen.append(nd)
        rad2.append(r2)
        owner.append(np.full(len(nd), li))
        # a free end inside the polygon: a site on the extension stops the faces there
        for side, e, p in ((0, nd[0], q[0]), (1, nd[-1], q[-1])):
            if g.end_points[side] >= 0:
                continue
            if _polygon_distance(poly2, e)[0] >= -tol:
                continue       # on the rim: the clipping stops the faces
            # one site beyond ``e`` on the circle through the pair sites centred at
            # ``e``: ``e`` is the Voronoi vertex of the pair and that site.  Of the points
            # of the arc, the one farthest from the surface the line ends on (whose rim
            # it crosses there: its rim balls, in 3D), inside this polygon
            rho = np.sqrt(float(np.sum((e - p) ** 2)) + gamma ** 2)
            ends.append(_end_site(e, p, rho, m, plane, poly2, I, g, k, tol))
    fixed = np.vstack(pairs + [np.asarray(ends).reshape(-1, 2)]) if pairs else np.zeros((0, 2))
    return (fixed, npair, np.vstack(cen) if cen else np.zeros((0, 2)),
            np.concatenate(rad2) if rad2 else np.zeros(0),
            np.concatenate(owner) if owner else np.zeros(0, np.int64), cells_of, lines)


#: Directions tried for a line-end site (angles from the line's extension).
_END_ANGLES = np.radians(np.arange(0, 181, 2.5))


def _end_site(e, p, rho, m, plane, poly2, I, g, k, tol):
    """The line-end site of surface ``k`` at the free end ``e`` of line grid ``g`` (``p``
    its nearest 1D site, ``m`` the in-plane normal): on the circle of radius ``rho``
    about ``e``, beyond the pair sites, inside the polygon, as far as possible from the
    other surface of the line (a tie goes to the smaller angle, the line's extension
    first, then its left)."""
    u = (e - p) / np.linalg.norm(e - p)
    alpha = np.arctan2(np.sqrt(max(rho * rho - float(np.sum((e - p) ** 2)), 0.0)),
                       float(np.linalg.norm(e - p)))
    phi = _END_ANGLES[_END_ANGLES < np.pi - alpha - np.radians(5)]
    phi = np.concatenate([[0.0], np.ravel(np.column_stack([phi[1:], -phi[1:]]))])
    cand = e + rho * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * m)
    q = int(g.surfaces[0] if g.surfaces[1] == k else g.surfaces[1])
    fq = I._frames[q]
    x3 = plane.to_3d(cand)
    height = (x3 - fq.centre) @ fq.normal
    out = np.maximum(_polygon_distance(fq.to_2d(I.polygons[q]), fq.to_2d(x3)), 0.0)
    score = np.sqrt(out ** 2 + height ** 2)
    score[_polygon_distance(poly2, cand) > -tol] = -np.inf
    best = int(np.argmax(np.round(score / rho, 9)))
    return cand[best]


def _background_2d(poly2, fixed, ds, seed):
    """DistMesh points of the polygon with the constraint sites fixed (free points)."""
    from .optimize.distmesh import ConvergenceWarning, distmesh_2d, polygon_signed_distance

    lo, hi = poly2.min(axis=0), poly2.max(axis=0)
    fd = polygon_signed_distance(poly2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        res = distmesh_2d(fd, lambda p: np.ones(len(p)), ds, np.r_[lo, hi],
                          fixed_points=fixed if len(fixed) else None, seed=seed,
                          max_iter=200)
    return res.points[res.num_fixed:], bool(res.converged)


def _face_between(G: Grid, ca: NDArray, cb: NDArray) -> NDArray[np.int64]:
    """Face shared by cells ``ca[i]`` and ``cb[i]`` (-1 where there is none)."""
    nb = G.neighbors
    inner = np.flatnonzero((nb >= 0).all(axis=1))
    n = np.int64(max(G.num_cells, 1))
    key = np.minimum(nb[inner, 0], nb[inner, 1]) * n + np.maximum(nb[inner, 0], nb[inner, 1])
    order = np.argsort(key, kind="stable")
    ks = key[order]
    ca = np.asarray(ca, np.int64)
    cb = np.asarray(cb, np.int64)
    want = np.minimum(ca, cb) * n + np.maximum(ca, cb)
    if not len(ks):
        return np.full(len(want), -1, np.int64)
    pos = np.clip(np.searchsorted(ks, want), 0, len(ks) - 1)
    ok = (ks[pos] == want) & (ca >= 0) & (cb >= 0)
    return np.where(ok, inner[order[pos]], -1)


def _one_surface_sites(k, I, grids_1d, ds, gamma, seed):
    """Constraint and background sites of surface ``k`` (checked against the lines)."""
    plane = I._frames[k]
    poly2 = plane.to_2d(I.polygons[k])
    L = I.length_scale
    tol = _TOL * L
    fixed, npair, cen, rad2, owner, cells_of, lines = _surface_constraints(
        k, plane, poly2, grids_1d, I, gamma, tol)
    # constraint sites must lie in the polygon
    if len(fixed):
        out = np.flatnonzero(_polygon_distance(poly2, fixed) > tol)
        if out.size:
            x = plane.to_3d(fixed[out[0]])[0]
            raise ConstraintConflictError(
                f"surfaces[{k}]: a constraint site of an intersection line lies outside the "
                f"polygon near ({x[0]:.6g}, {x[1]:.6g}, {x[2]:.6g}) (a line within gamma of "
                f"the rim, or meeting it at a sharp angle): decrease gamma")
    # fixed sites inside a vertex circle of a line: lines meeting at a sharp angle
    own = [set() for _ in range(len(cen))]
    base = 0
    for j, li in enumerate(lines):
        nn = grids_1d[li].num_cells + 1
        cj = cells_of[j]
        for v in range(nn):
            for c in (v - 1, v):
                if 0 <= c < nn - 1:
                    own[base + v].update(cj[c].tolist())
        base += nn
    bad = _empty_pairs(cen, rad2, fixed, own, _STRICT)
    if bad:
        c, p = bad[0]
        other = _site_line(p, cells_of, lines, npair)
        x = plane.to_3d(cen[c])[0]
        raise ConstraintConflictError(
            f"surfaces[{k}]: lines {int(owner[c])} and {other} meet at too sharp an angle "
            f"near ({x[0]:.6g}, {x[1]:.6g}, {x[2]:.6g}): the sites of one break the faces "
            f"of the other")
    free, converged = _background_2d(poly2, fixed, ds, seed)
    if len(free) and len(cen):
        tree = cKDTree(free)
        hits = tree.query_ball_point(cen, np.sqrt(rad2 * (1 + _CLEAR)))
        drop = np.zeros(len(free), bool)
        for lst in hits:
            drop[lst] = True
        free = free[~drop]
    return (plane, poly2, fixed, free, cells_of, lines, converged)


def _assemble_surface_grid(k, grids_1d, tol, gamma, plane, poly2, fixed, free, cells_of,
                           lines, converged):
    """The clipped 2D grid of the sites, its faces along the lines checked."""
    from .voronoi.clipped_2d import clipped_pebi_2d

    sites = np.vstack([fixed, free])
    G = clipped_pebi_2d(sites, poly2)
    cell_of = np.full(len(sites), -1, np.int64)
    cell_of[G.site_index] = np.arange(G.num_cells)
    label = np.full(G.num_faces, -1, np.int64)
    line_faces = []
    for j, li in enumerate(lines):
        g = grids_1d[li]
        cj = cells_of[j]
        f = _face_between(G, cell_of[cj[:, 0]], cell_of[cj[:, 1]])
        nd = plane.to_2d(g.nodes)
        ok = f >= 0
        if ok.all():
            fn = G.face_nodes.indices.reshape(-1, 2)[f]
            a, b = G.nodes[fn[:, 0]], G.nodes[fn[:, 1]]
            dist = np.linalg.norm
            fwd = np.maximum(dist(a - nd[:-1], axis=1), dist(b - nd[1:], axis=1))
            rev = np.maximum(dist(b - nd[:-1], axis=1), dist(a - nd[1:], axis=1))
            ok = np.minimum(fwd, rev) <= tol
        if not ok.all():
            i = int(np.flatnonzero(~ok)[0])
            x = g.sites[i]
            raise ConstraintConflictError(
                f"surfaces[{k}]: 1D cell {i} of line {li} did not become a face of the 2D "
                f"grid near ({x[0]:.6g}, {x[1]:.6g}, {x[2]:.6g})")
        label[f] = li
        f.flags.writeable = False
        line_faces.append(f)
    import dataclasses

    G = dataclasses.replace(G, face_constraint=label, kind="surfaceGrid3D")
    poly2.flags.writeable = False
    info = dict(distmesh_converged=converged, num_background_sites=int(len(free)),
                gamma=float(gamma))
    return SurfaceGrid3D(k, G, plane.centre, plane.e1, plane.e2, plane.normal, poly2,
                         np.asarray(lines), tuple(line_faces), int(len(fixed)), info)


def _site_line(p, cells_of, lines, npair):
    if p >= npair:
        return "(a line-end site)"
    for j, cj in enumerate(cells_of):
        if p in set(cj.ravel().tolist()):
            return int(lines[j])
    return "?"


def surface_grid_3d(surfaces: Sequence[ArrayLike], grids_1d: Sequence[LineGrid3D],
                    intersections: SurfaceIntersections3D, ds: float, gamma: float, *,
                    seed: int = 0) -> list[SurfaceGrid3D]:
    """2D PEBI grids of the surfaces, conforming to the 1D grids of their lines.

    Parameters
    ----------
    surfaces : sequence of (k, 3) array_like of float [m]
        The surfaces given to :func:`surface_intersections_3d` (checked to be the same
        number; the validated polygons of ``intersections`` are used).
    grids_1d : sequence of LineGrid3D
        From :func:`line_grid_3d`.
    intersections : SurfaceIntersections3D
    ds : float [m]
        Background cell size (DistMesh edge length).
    gamma : float [m]
        Offset of the pair sites from their line (the chapter's ``gamma(2) = ds / 4``);
        must be smaller than the ``gamma`` of :func:`line_grid_3d`.

    Returns
    -------
    list of SurfaceGrid3D
        One per surface: the 2D grid in plane coordinates, the transform to 3D, and the
        faces along every line (every 1D cell of a line on the surface is one face, with
        its two nodes within ``1e-9`` of the length scale of the 1D nodes: checked).

    Raises
    ------
    InvalidGeometryError
        Mismatched inputs, non-positive sizes.
    ConstraintConflictError
        Lines on a surface meeting at too sharp an angle (the sites of one inside the
        vertex circles of the other), a line within ``gamma`` of the rim, a 1D cell that
        did not become a face; the message names the surface, lines and where.

    Notes
    -----
    Background sites: DistMesh (edge ``ds``, at most 200 steps, seeded: deterministic)
    with the constraint sites fixed; the free points inside a vertex circle (enlarged by
    ``1e-3`` relative, against sliver faces) are removed, and so are, in up to 8 rounds,
    those closer to a 2D node of another surface sharing a line than that node's sites
    (``|v - b|^2 - |v - s|^2 <= gamma |(v - b) . n|``: they would cut its faces in 3D
    unless ``gamma_3 < gamma / 2``); ``info`` counts them
    (``num_background_sites_removed_near_other_surfaces``) and holds ``gamma``.  Lines meeting at a 0D point at
    90 degrees are fine at the chapter's offsets; at angles below about
    ``2 atan(gamma / gamma_1)`` the pair sites of one line fall inside the circles of the
    other and the grid is refused.

    See Also
    --------
    line_grid_3d, volume_grid_3d, pebigrid.clipped_pebi_2d, pebigrid.distmesh_2d
    MRST ``surfaceGrid3D``.

    Examples
    --------
    >>> surf = [[[0, 0, 0], [2, 0, 0], [2, 0, 2], [0, 0, 2]],
    ...         [[1, -1, 0], [1, 1, 0], [1, 1, 2], [1, -1, 2]]]
    >>> I = surface_intersections_3d(surf)
    >>> g1 = line_grid_3d(I, 0.25)
    >>> g2 = surface_grid_3d(surf, g1, I, 0.25, 0.0625)
    >>> [len(g.line_faces[0]) for g in g2] == [g1[0].num_cells] * 2
    True
    """
    if not isinstance(intersections, SurfaceIntersections3D):
        raise InvalidGeometryError("intersections must come from surface_intersections_3d")
    try:
        ns = len(surfaces)
    except TypeError:
        raise InvalidGeometryError("surfaces must be a sequence of polygons") from None
    if ns != intersections.num_surfaces:
        raise InvalidGeometryError(
            f"surfaces has {ns} polygons, intersections was made from "
            f"{intersections.num_surfaces}")
    if len(grids_1d) != intersections.num_lines:
        raise InvalidGeometryError(
            f"grids_1d has {len(grids_1d)} grids, intersections has "
            f"{intersections.num_lines} lines")
    h = _positive("ds", ds)
    g = _positive("gamma", gamma)
    tol = _TOL * intersections.length_scale
    st = [list(_one_surface_sites(k, intersections, grids_1d, h, g, seed)) for k in range(ns)]
    out = [_assemble_surface_grid(k, grids_1d, tol, g, *st[k]) for k in range(ns)]
    # background sites of one surface inside the circumspheres of another's 2D nodes
    # (surfaces meeting at a sharp angle) would cut its faces in 3D: drop them, rebuild
    removed = [0] * ns
    for _ in range(_REPAIR_ROUNDS):
        drops = _crossing_background(out, g, [x[3] for x in st])
        if not any(len(d) for d in drops):
            break
        for j, d in enumerate(drops):
            if len(d):
                keep = np.ones(len(st[j][3]), bool)
                keep[d] = False
                st[j][3] = st[j][3][keep]
                removed[j] += len(d)
                out[j] = _assemble_surface_grid(j, grids_1d, tol, g, *st[j])
    for j in range(ns):
        out[j].info["num_background_sites_removed_near_other_surfaces"] = removed[j]
    return out


#: Rounds of removing background sites that cross another surface's 2D grid.
_REPAIR_ROUNDS = 8


def _crossing_background(grids, gamma, frees):
    """Per surface, its background sites ``b`` (indices into ``frees[j]``) too close to
    a 2D node ``v`` of another surface sharing a line with it: ``|v - b|^2 - |v - s|^2 <=
    gamma |(v - b) . n|`` (``s`` the node's farthest site, ``n`` the normal of ``b``'s
    surface): with them, the 3D offset would have to fall below ``gamma / 2``
    (see :func:`_component_gammas`)."""
    ns = len(grids)
    share = [[set(np.asarray(a.lines).tolist()) & set(np.asarray(b.lines).tolist())
              for b in grids] for a in grids]
    o = np.zeros(3)
    data = []
    for g2 in grids:
        _, _, _, v, r2, _ = _surface_sites_3d(g2, 0.0, o)
        data.append((v, r2))
    drops = []
    for j in range(ns):
        gj = grids[j]
        b = gj.to_3d(frees[j]) if len(frees[j]) else np.zeros((0, 3))
        bad = np.zeros(len(b), bool)
        for k in range(ns):
            if k == j or not share[k][j] or not len(b):
                continue
            v, r2 = data[k]
            hits = cKDTree(b).query_ball_point(v, np.sqrt(r2) + gamma)
            ci = np.repeat(np.arange(len(v)), [len(x) for x in hits])
            if not len(ci):
                continue
            bi = np.concatenate([np.asarray(x, np.int64) for x in hits])
            w = v[ci] - b[bi]
            D = np.sum(w * w, axis=1) - r2[ci]
            bad[bi[D <= gamma * np.abs(w @ gj.normal)]] = True
        drops.append(np.flatnonzero(bad))
    return drops


# ----------------------------------------------------------------------------- level 3
def _box(domain_size, origin):
    from .build_3d import _box as box

    return box(domain_size, origin)


def _lattice(o, size, h):
    n = np.maximum(1, np.round(size / h)).astype(int)
    axes = [o[i] + (np.arange(n[i]) + 0.5) * (size[i] / n[i]) for i in range(3)]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    return np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])


def _surface_sites_3d(g2: SurfaceGrid3D, gamma: float, o: NDArray):
    """Pair sites (``+normal`` then ``-normal``, per 2D cell), tip sites, and vertex
    balls of one surface, in the box frame (origin ``o`` subtracted)."""
    G = g2.grid
    c = g2.centre - o
    s2 = G.sites
    S = c + s2[:, :1] * g2.e1 + s2[:, 1:] * g2.e2
    up, dn = S + gamma * g2.normal, S - gamma * g2.normal
    # tips beyond every rim edge
    bf = G.boundary_faces
    cell = np.where(G.neighbors[bf, 0] >= 0, G.neighbors[bf, 0], G.neighbors[bf, 1])
    fn = G.face_nodes.indices.reshape(-1, 2)[bf]
    a, b = G.nodes[fn[:, 0]], G.nodes[fn[:, 1]]
    t = b - a
    t /= np.linalg.norm(t, axis=1)[:, None]
    s = s2[cell]
    foot = a + np.einsum("ij,ij->i", s - a, t)[:, None] * t
    nrm = np.column_stack([t[:, 1], -t[:, 0]])
    cen_f = 0.5 * (a + b)
    nrm *= np.where(np.einsum("ij,ij->i", cen_f - g2.polygon.mean(axis=0), nrm) < 0, -1, 1)[
        :, None]
    d2 = np.sum((foot - s) ** 2, axis=1)
    tip2 = foot + np.sqrt(d2 + gamma ** 2)[:, None] * nrm
    tips = c + tip2[:, :1] * g2.e1 + tip2[:, 1:] * g2.e2
    # vertex balls: radius^2 = |v - s|^2 + gamma^2 (the largest over the node's cells)
    cn = G.cell_nodes
    ci = cn.row_of_entry
    d = np.sum((G.nodes[cn.indices] - s2[ci]) ** 2, axis=1)
    r2 = np.zeros(G.num_nodes)
    np.maximum.at(r2, cn.indices, d)
    V = c + G.nodes[:, :1] * g2.e1 + G.nodes[:, 1:] * g2.e2
    return up, dn, tips, V, r2 + gamma ** 2, cell


def volume_grid_3d(domain_size: ArrayLike, surfaces: Sequence[ArrayLike],
                   grids_2d: Sequence[SurfaceGrid3D], ds: float, gamma: float, *,
                   origin: ArrayLike = (0.0, 0.0, 0.0),
                   min_gamma: float | None = None) -> Grid:
    """3D PEBI grid of a box whose faces trace the surfaces' 2D grids.

    Parameters
    ----------
    domain_size : (width, height, depth) [m]
        The box ``origin + [0, width] x [0, height] x [0, depth]``.
    surfaces : sequence of (k, 3) array_like of float [m]
        The surfaces (as given to :func:`surface_intersections_3d`); each must lie in the
        closed box.
    grids_2d : sequence of SurfaceGrid3D
        From :func:`surface_grid_3d`, one per surface.
    ds : float [m]
        Spacing of the Cartesian background sites (cell centres, ``round(size / ds)`` per
        axis).
    gamma : float [m]
        Offset of the 2D sites from their plane (the chapter's ``gamma(3) = ds / 8``);
        must be smaller than the ``gamma`` of :func:`surface_grid_3d`.  Where surfaces
        meet at a sharp angle it is lowered, on the surfaces joined by lines, to ``0.8``
        of the largest offset keeping every 2D cell a face (about
        ``gamma_2 tan(theta / 2)``), see ``G.info["surface_gamma"]``.
    origin : (3,) array_like of float [m], default (0, 0, 0)
        Lower corner of the box (map coordinates need no shifting).
    min_gamma : float [m], optional
        Smallest offset allowed near sharp angles; default ``gamma / 4`` (with the
        chapter's offsets: angles down to about 18 degrees).  ``min_gamma = gamma`` keeps
        the offset fixed.

    Returns
    -------
    Grid
        ``kind="volumeGrid3D"``, built by :func:`pebigrid.mirrored_pebi_3d` (the
        many cospherical sites along the lines and at the 0D points, on a Cartesian
        background, defeat :func:`pebigrid.clipped_pebi_3d`'s clipping kernel today).
        ``face_constraint`` is the index of the surface a face lies on, -1 otherwise; every
        2D cell of every surface is exactly one face (its two sites are the 2D site moved
        ``+-gamma`` along the normal), lying on the plane to ``1e-9`` of the domain size.
        ``G.info`` adds ``surface_gamma`` (per surface, the offset used),
        ``surface_faces`` (per surface, the face of each 2D cell),
        ``surface_area_ratio`` (per surface, labelled face area over 2D grid area: above 1
        where a rim corner face runs past the rim), ``num_surface_sites``,
        ``num_tip_sites``, ``num_tip_sites_dropped`` and ``num_background_sites``.

    Raises
    ------
    InvalidGeometryError
        Bad sizes, a surface leaving the box, mismatched inputs.
    ConstraintConflictError
        A site of one surface inside a vertex ball of another: the surfaces meet at too
        sharp an angle (with the chapter's offsets ``ds / [1, 4, 8]``: measured fine
        down to 30 degrees for X and T crossings, refused at 10) or come too close; also a 2D cell that did not
        become a 3D face.  The message names the two
        surfaces and where.

    Notes
    -----
    Tip sites that fall outside the box or inside a vertex ball (a surface ending on
    another) are dropped; there the labelled faces may run past the rim by a fraction of
    a cell, which ``surface_area_ratio`` shows.

    See Also
    --------
    surface_grid_3d, pebigrid.mirrored_pebi_3d
    MRST ``volumeGrid3D``.

    Examples
    --------
    >>> surf = [[[0.5, 0.2, 0.2], [0.5, 0.8, 0.2], [0.5, 0.8, 0.8], [0.5, 0.2, 0.8]]]
    >>> I = surface_intersections_3d(surf)
    >>> g2 = surface_grid_3d(surf, line_grid_3d(I, 0.1), I, 0.1, 0.025)
    >>> G = volume_grid_3d([1, 1, 1], surf, g2, 0.1, 0.0125)
    >>> bool(np.isclose(G.geometry.cell_volumes.sum(), 1.0))
    True
    >>> bool(np.isclose(G.geometry.face_areas[G.face_constraint == 0].sum(), 0.36))
    True
    """
    import dataclasses

    from .voronoi.mirrored_3d import mirrored_pebi_3d

    o, size = _box(domain_size, origin)
    h = _positive("ds", ds)
    g = _positive("gamma", gamma)
    g_min = g / 4 if min_gamma is None else _positive("min_gamma", min_gamma)
    if g_min > g:
        raise InvalidGeometryError(f"min_gamma = {g_min!r} exceeds gamma = {g!r}")
    try:
        ns = len(surfaces)
    except TypeError:
        raise InvalidGeometryError("surfaces must be a sequence of polygons") from None
    if len(grids_2d) != ns:
        raise InvalidGeometryError(
            f"grids_2d has {len(grids_2d)} grids, surfaces has {ns} polygons")
    L = float(np.linalg.norm(size))
    tol = _TOL * L
    for k in range(ns):
        p, _, _ = _as_polygon(surfaces[k], k)
        out = np.maximum(o - p, p - (o + size)).max()
        if out > tol:
            raise InvalidGeometryError(
                f"surfaces[{k}] leaves the domain (a vertex lies {out:.3g} outside the box)")
        if not isinstance(grids_2d[k], SurfaceGrid3D) or grids_2d[k].surface != k:
            raise InvalidGeometryError(f"grids_2d[{k}] is not the surface grid of surfaces[{k}]")
    gam, g_need = _component_gammas(grids_2d, g, g_min, o, tol)
    ups, dns, tips, tip_s, V, R2, V_s = [], [], [], [], [], [], []
    for k in range(ns):
        up, dn, tp, v, r2, _ = _surface_sites_3d(grids_2d[k], float(gam[k]), o)
        ups.append(up)
        dns.append(dn)
        tips.append(tp)
        tip_s.append(np.full(len(tp), k))
        V.append(v)
        R2.append(r2)
        V_s.append(np.full(len(v), k))
    npairs = [len(u) for u in ups]
    pair_surf = np.repeat(np.arange(ns), npairs)
    P = np.vstack(ups + dns) if ns else np.zeros((0, 3))
    psurf = np.concatenate([pair_surf, pair_surf]) if ns else np.zeros(0, np.int64)
    T = np.vstack(tips) if ns else np.zeros((0, 3))
    tsurf = np.concatenate(tip_s) if ns else np.zeros(0, np.int64)
    V = np.vstack(V) if ns else np.zeros((0, 3))
    R2 = np.concatenate(R2) if ns else np.zeros(0)
    vsurf = np.concatenate(V_s) if ns else np.zeros(0, np.int64)
    # pair sites of another surface inside a vertex ball: refused
    bad = _empty_pairs(V, R2, P, None, _STRICT)
    bad = [(c, p) for c, p in bad if vsurf[c] != psurf[p]] or bad
    if bad:
        c, p = max(bad, key=lambda cp: R2[cp[0]] - np.sum((P[cp[1]] - V[cp[0]]) ** 2))
        a, b = sorted((int(vsurf[c]), int(psurf[p])))
        x = V[c] + o
        ga = float(gam[int(vsurf[c])])
        need = float(min(g_need[a], g_need[b]))
        hint = (f"the faces need gamma <= {need:.3g}, below min_gamma = {g_min:.3g}"
                if 0 < need < g_min else "the 2D grids cross each other")
        raise ConstraintConflictError(
            f"surfaces[{a}] and surfaces[{b}] meet at too sharp an angle or come too close "
            f"near ({x[0]:.6g}, {x[1]:.6g}, {x[2]:.6g}): the 3D sites of one break the faces "
            f"of the other at gamma = {ga:.3g} ({hint}; pass a smaller min_gamma, or a "
            f"larger gamma to surface_grid_3d)")
    # tips: inside the box, outside every ball
    keep = np.all((T > tol) & (T < size - tol), axis=1)
    for c, p in _empty_pairs(V, R2, T, None, _STRICT):
        keep[p] = False
    T, tsurf = T[keep], tsurf[keep]
    # background lattice outside every (slightly enlarged) ball
    bg = _lattice(np.zeros(3), size, h)
    drop = np.zeros(len(bg), bool)
    if len(V):
        for lst in cKDTree(bg).query_ball_point(V, np.sqrt(R2 * (1 + _CLEAR))):
            drop[lst] = True
    bg = bg[~drop]
    sites = np.vstack([P, T, bg]) + o
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)]) * size + o
    G = mirrored_pebi_3d(sites, corners)
    cell_of = np.full(len(sites), -1, np.int64)
    cell_of[G.site_index] = np.arange(G.num_cells)
    label = np.full(G.num_faces, -1, np.int64)
    surface_faces, ratio = [], []
    start = 0
    half = len(P) // 2
    fa = G.geometry.face_areas
    for k in range(ns):
        idx = start + np.arange(npairs[k])
        start += npairs[k]
        f = _face_between(G, cell_of[idx], cell_of[idx + half])
        _check_surface_faces(G, grids_2d[k], f, k, o, tol)
        label[f] = k
        f.flags.writeable = False
        surface_faces.append(f)
        ratio.append(float(fa[f].sum() / grids_2d[k].grid.geometry.cell_volumes.sum()))
    info = dict(G.info)
    info.update(surface_gamma=tuple(float(x) for x in gam),
                surface_faces=tuple(surface_faces), surface_area_ratio=tuple(ratio),
                num_surface_sites=int(len(P)), num_tip_sites=int(len(T)),
                num_tip_sites_dropped=int((~keep).sum()), num_background_sites=int(len(bg)),
                num_background_sites_removed=int(drop.sum()))
    return dataclasses.replace(G, face_constraint=label, kind="volumeGrid3D", _info=info)


#: The offset chosen near a sharp line keeps this factor below the largest that keeps
#: every 2D cell a face (``2 |v - b| c > ...``, see :func:`_component_gammas`).
_GAMMA_MARGIN = 1.25


def _component_gammas(grids_2d, gamma, gamma_min, o, tol):
    """The 3D offset of every surface: ``gamma``, reduced on the surfaces joined by
    intersection lines (one offset per connected set: the sites around a line are
    cospherical only with equal offsets) to ``1 / _GAMMA_MARGIN`` of the largest offset
    that keeps every 2D cell of the set a face, never below ``gamma_min``.

    For a vertex ``v`` of a 2D cell of surface ``k`` (site ``s``) and a 2D site ``b`` of
    surface ``j`` with normal ``n``, the 3D sites ``b +- g n`` stay out of the ball
    ``|x - v|^2 < |v - s|^2 + g^2`` exactly when ``D = |v - b|^2 - |v - s|^2 > 2 g c``,
    ``c = |(v - b) . n|``: the bound is ``D / (2 c)``.  Near a line where the surfaces
    meet at ``theta``, the pair sites give ``g < gamma_2 tan(theta / 2)``.  Also returns
    the bound per surface (0 where none applies or a 2D site already lies in a ball:
    the exact check that follows refuses those)."""
    ns = len(grids_2d)
    parent = list(range(ns))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    owner: dict[int, int] = {}
    for k, g2 in enumerate(grids_2d):
        for li in np.asarray(g2.lines).tolist():
            if li in owner:
                parent[find(k)] = find(owner[li])
            else:
                owner[li] = k
    comp = np.array([find(k) for k in range(ns)], np.int64)
    need = np.full(ns, np.inf)
    data = []
    for g2 in grids_2d:
        _, _, _, v, r2, _ = _surface_sites_3d(g2, 0.0, o)
        data.append((v, r2, g2.to_3d(g2.grid.sites) - o, g2.normal))
    for k in range(ns):
        v, r2, _, _ = data[k]
        for j in range(ns):
            if j == k or comp[j] != comp[k] or not len(v):
                continue
            b, n = data[j][2], data[j][3]
            hits = cKDTree(b).query_ball_point(v, np.sqrt(r2) + 2 * gamma)
            ci = np.repeat(np.arange(len(v)), [len(x) for x in hits])
            if not len(ci):
                continue
            bi = np.concatenate([np.asarray(x, np.int64) for x in hits])
            w = v[ci] - b[bi]
            D = np.sum(w * w, axis=1) - r2[ci]
            c = np.abs(w @ n)
            lim = np.where(c > tol, D / (2 * np.maximum(c, tol)), np.inf)
            lim = np.where(D < -r2[ci] * _STRICT - tol * tol, 0.0, lim)
            lo = float(lim.min())
            need[k] = min(need[k], lo)
            need[j] = min(need[j], lo)
    gam = np.full(ns, float(gamma))
    for r in np.unique(comp):
        m = comp == r
        lo = float(need[m].min())
        if lo < gamma * _GAMMA_MARGIN:
            gam[m] = max(gamma_min, lo / _GAMMA_MARGIN) if lo > 0 else gamma
    return gam, np.where(np.isfinite(need), need, 0.0)


def _check_surface_faces(G: Grid, g2: SurfaceGrid3D, f, k, o, tol):
    """Every 2D cell is a face whose nodes lie on the plane and whose area is at least the
    cell's (never less: a site of something else cut it)."""
    if np.any(f < 0):
        i = int(np.flatnonzero(f < 0)[0])
        x = g2.to_3d(g2.grid.sites[i])[0]
        raise ConstraintConflictError(
            f"surfaces[{k}]: 2D cell {i} near ({x[0]:.6g}, {x[1]:.6g}, {x[2]:.6g}) did not "
            f"become a face of the 3D grid")
    fn = G.face_nodes
    cnt = fn.counts[f]
    start = np.repeat(fn.indptr[f], cnt)
    within = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    nodes = G.nodes[fn.indices[start + within]]
    off = np.abs((nodes - g2.centre) @ g2.normal)
    if off.max(initial=0.0) > tol:
        raise ConstraintConflictError(
            f"surfaces[{k}]: a labelled face leaves the plane by {off.max():.3g} "
            f"(tolerance {tol:.3g})")
    a3 = G.geometry.face_areas[f]
    a2 = g2.grid.geometry.cell_volumes
    short = np.flatnonzero(a3 < a2 * (1 - 1e-7) - tol * tol)
    if short.size:
        i = int(short[0])
        x = g2.to_3d(g2.grid.sites[i])[0]
        raise ConstraintConflictError(
            f"surfaces[{k}]: the face of 2D cell {i} near ({x[0]:.6g}, {x[1]:.6g}, "
            f"{x[2]:.6g}) is smaller than the cell ({a3[i]:.6g} < {a2[i]:.6g}): another "
            f"site cut it")
