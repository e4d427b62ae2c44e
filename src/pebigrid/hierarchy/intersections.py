"""Planar fracture polygons and their intersections (hierarchy level 0).

See :mod:`pebigrid.hierarchy` for the method."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ConstraintConflictError, InvalidGeometryError, OptionError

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
        raise OptionError(f"num_points must be an integer >= 3, got {num_points!r}")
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
