"""Sites whose 3D PEBI faces trace surfaces (faults): :func:`surface_sites_3d`, and the
removal of background sites that would break them: :func:`surface_conflict_removal_3d`.

The method (simplex conformity in 3D, chapter 1.6.4, MRST ``surfaceSites3D``)
---------------------------------------------------------------------------------
Every surface is a triangulation.  A sphere is drawn around every vertex ``v`` (radius
``R_v``); the three spheres of a triangle meet in two points, one on each side of the
triangle's plane, on the normal through the triangle's *power centre* (its circumcentre
when the three radii are equal) at distance ``d = sqrt(R^2 - r^2)``.  These two points are
the triangle's *pair sites*.  Their bisector is the triangle's plane and, if **no site
lies strictly inside any vertex sphere** (the empty-sphere condition), every point ``x`` of
the triangle is the centre of an empty ball through both pair sites (the ball is a convex
combination of the three vertex balls, so it lies in their union), i.e. the whole triangle
is a face of the Voronoi diagram.  For a planar surface with equal radii the empty-sphere
condition is exactly the Delaunay property of the triangulation.

Data flow of :func:`surface_sites_3d`
-------------------------------------
1. Every surface becomes a triangulation: a planar polygon ``(k, 3)`` is clipped to the
   domain box (if given) in its own plane and triangulated with a lattice of equilateral
   triangles of side ``cell_size`` (the rim subdivided; over every rim segment on the
   box a point at 0.9 times its length inside; lattice points closer than
   ``1.4 cell_size`` to the rim on the box, ``0.6 cell_size`` to the free rim, dropped;
   Delaunay): the rim triangles on the box are tall, so their sites stay inside the box
   where the surface meets a box face at 60 degrees or more (sharper angles raise
   :class:`~pebigrid.errors.ConstraintConflictError` naming the face and the angle); a
   triangulated surface ``(points, triangles)`` loses the triangles with a vertex outside
   the box.
2. Radii: ``R_v = sqrt(r_max^2 + (offset_factor * l_v)^2)`` with ``r_max`` the largest
   circumradius over the triangles around ``v``'s one-ring and ``l_v`` the mean edge
   length of the triangles at ``v``; pair sites from the three-sphere intersection.
3. *Tip sites* close the rim: for a rim edge not on the box, a site on the circle where the
   two vertex spheres meet, in the triangle's plane, outside the surface.  The edge is then
   a Voronoi edge and the labelled faces stop at the rim instead of running on.
4. The empty-sphere condition is checked against every site, tip and (with a box) the
   mirror images of the sites across the box planes, which :func:`pebigrid.mirrored_pebi_3d`
   adds.  Where it fails (curvature, a surface close to another or to the box) the offset
   of the vertices involved is reduced and the sites recomputed; tips that still conflict
   are dropped; any remaining conflict raises
   :class:`~pebigrid.errors.ConstraintConflictError` naming where.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import Delaunay, cKDTree

from .._deprecation import renamed
from ..errors import ConstraintConflictError, InvalidGeometryError, OptionError

__all__ = ["SurfaceSites3D", "surface_sites_3d", "surface_conflict_removal_3d",
           "triangulate_polygon_3d"]

#: Lattice points of a polygon's triangulation keep this many cell sizes from its rim on
#: the box (which has a row of tall triangles) and from its free rim, so no rim triangle
#: is obtuse at the vertex opposite the rim edge.
_RIM_CLEAR = 1.4
_RIM_CLEAR_FREE = 0.6
#: Height of the rim triangles over their rim segment, relative to the segment's length.
_APEX_HEIGHT = 0.9
#: A site closer than this fraction of the radius inside a sphere is a conflict (ties from
#: cocircular vertices are not).
_STRICT = 1e-9
#: Sites keep this fraction of their triangle's size from the box planes.
_BOX_MARGIN = 0.02
_MAX_ADJUST = 12
#: Laplacian smoothing steps of a polygon's triangulation.
_SMOOTH = 6
#: Planar polygons deviating from their best-fit plane by more than this (relative to
#: their diameter) are rejected.
_PLANAR_TOL = 1e-9


@dataclass(frozen=True, eq=False)
class SurfaceSites3D:
    """Sites generated for 3D face constraints (see :func:`surface_sites_3d`).

    Attributes
    ----------
    sites : (n, 3) ndarray of float [m]
        The pair sites (``pairs``) followed by the tip sites.
    pairs : (t, 2) ndarray of int64
        Per surface triangle, the indices into ``sites`` of its two mirror sites; their
        shared Voronoi face is the triangle.
    points : (m, 3) ndarray of float [m]
        Vertices of all surface triangulations (after clipping to the domain).
    triangles : (t, 3) ndarray of int64
        The surface triangles (indices into ``points``).
    radii : (m,) ndarray of float [m]
        Sphere radius of every vertex (MRST ``F.c.R``); background sites must keep out.
    triangle_surface : (t,) ndarray of int64
        Index, in the user's list, of the surface every triangle belongs to.
    site_surface, site_triangle : (n,) ndarray of int64
        Surface and triangle of every site (``site_triangle`` is -1 for tip sites).
    num_tips_dropped : int
        Rim edges left without a tip site (outside the box, or conflicting); the faces
        there may run past the rim by up to about a cell size.
    """

    sites: NDArray[np.float64]
    pairs: NDArray[np.int64]
    points: NDArray[np.float64]
    triangles: NDArray[np.int64]
    radii: NDArray[np.float64]
    triangle_surface: NDArray[np.int64]
    site_surface: NDArray[np.int64]
    site_triangle: NDArray[np.int64]
    num_tips_dropped: int = 0

    @property
    def num_sites(self) -> int:
        return int(self.sites.shape[0])

    @property
    def centres(self) -> NDArray[np.float64]:
        """Sphere centres (the surface vertices), MRST ``F.c.CC``."""
        return self.points


# ----------------------------------------------------------------------------- input
def _as_surface(s, k: int):
    """``("polygon", (p, 3))`` or ``("mesh", points, triangles)``."""
    try:
        two = np.asarray(s, dtype=float).shape == (2, 3)
    except (TypeError, ValueError):
        two = False
    if two:  # two points, not (points, triangles)
        raise InvalidGeometryError(
            f"face_constraints[{k}] has 2 vertices: a fault is a planar polygon of at "
            f"least 3 vertices (k, 3), or a triangulated surface (points (m, 3), "
            f"triangles (t, 3))")
    if isinstance(s, (tuple, list)) and len(s) == 2:
        try:
            pts = np.asarray(s[0], dtype=float)
            tri = np.asarray(s[1])
        except (TypeError, ValueError):
            raise InvalidGeometryError(
                f"face_constraints[{k}]: a triangulated surface is (points (m, 3), "
                f"triangles (t, 3)); got something else") from None
        if pts.ndim != 2 or pts.shape[1] != 3 or tri.ndim != 2 or tri.shape[1] != 3 \
                or not len(tri):
            raise InvalidGeometryError(
                f"face_constraints[{k}]: a triangulated surface is (points (m, 3), "
                f"triangles (t, 3)); got shapes {pts.shape} and {tri.shape}")
        if not np.all(np.isfinite(pts)):
            raise InvalidGeometryError(f"face_constraints[{k}]: points contain NaN or inf")
        if not np.issubdtype(tri.dtype, np.integer):
            if not np.all(np.isfinite(tri.astype(float))) or np.any(tri != np.round(tri)):
                raise InvalidGeometryError(
                    f"face_constraints[{k}]: triangles must be integer vertex indices")
        tri = tri.astype(np.int64)
        if tri.min() < 0 or tri.max() >= len(pts):
            raise InvalidGeometryError(
                f"face_constraints[{k}]: triangle indices must lie in [0, {len(pts)})")
        return ("mesh", pts, tri)
    try:
        p = np.asarray(s, dtype=float)
    except (TypeError, ValueError):
        raise InvalidGeometryError(
            f"face_constraints[{k}] must be a planar polygon (k, 3) or (points, triangles)"
        ) from None
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 3:
        raise InvalidGeometryError(
            f"face_constraints[{k}]: a planar polygon is a (k, 3) array with k >= 3, got "
            f"shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InvalidGeometryError(f"face_constraints[{k}]: polygon contains NaN or inf")
    if np.allclose(p[0], p[-1]) and len(p) > 3:
        p = p[:-1]
    return ("polygon", p)


def _plane_frame(p: NDArray, k: int):
    c = p.mean(axis=0)
    _, sv, vt = np.linalg.svd(p - c)
    diam = float(np.ptp(p, axis=0).max())
    if diam <= 0 or sv[1] <= 1e-12 * diam * np.sqrt(len(p)):
        raise InvalidGeometryError(f"face_constraints[{k}]: polygon is degenerate "
                                   f"(its vertices are collinear or coincide)")
    n = vt[2]
    # the SVD's sign is round-off's choice (the same polygon in map coordinates may get
    # the other one, and so a mirrored lattice): the largest component is positive,
    # equal ones (to 1e-9) by the lower axis
    big = np.abs(n)
    n = n if n[int(np.flatnonzero(big >= big.max() * (1 - 1e-9))[0])] > 0 else -n
    dev = np.abs((p - c) @ n).max()
    # in-plane axes aligned with the box where possible: e1 horizontal (strike), e2 dip
    e1 = np.cross(n, [0.0, 0.0, 1.0])
    if np.linalg.norm(e1) < 1e-6:
        e1 = np.cross(n, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    if dev > _PLANAR_TOL * diam:
        raise InvalidGeometryError(
            f"face_constraints[{k}]: polygon is not planar (a vertex lies {dev:.3g} off its "
            f"best-fit plane; tolerance {_PLANAR_TOL * diam:.3g}); give non-planar surfaces "
            f"as (points, triangles)")
    return c, e1, e2, n


def _box_section(c, e1, e2, n, lo, hi):
    """The polygon (2D plane coordinates) where the plane cuts the box, or None."""
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    sd = (corners - c) @ n
    pts = []
    for a in range(8):
        for b in range(a + 1, 8):
            if bin(a ^ b).count("1") != 1:
                continue
            if sd[a] == 0:
                pts.append(corners[a])
            if sd[a] * sd[b] < 0:
                t = sd[a] / (sd[a] - sd[b])
                pts.append(corners[a] + t * (corners[b] - corners[a]))
    if sd[7] == 0:
        pts.append(corners[7])
    if len(pts) < 3:
        return None
    import shapely

    q = np.asarray(pts) - c
    return shapely.MultiPoint(np.column_stack([q @ e1, q @ e2])).convex_hull


def triangulate_polygon_3d(polygon: ArrayLike, cell_size: float, *,
                           domain: tuple | None = None):
    """Well-shaped triangulation of a planar polygon (clipped to a box), for fault sites.

    Parameters
    ----------
    polygon : (k, 3) array_like of float [m]
        A planar simple polygon (either orientation, closed or not).
    cell_size : float [m]
        Side of the equilateral lattice triangles; the rim is subdivided at most this long.
    domain : ((3,), (3,)) array_like, optional
        ``(lower, upper)`` corners of a box the polygon is first clipped to.

    Returns
    -------
    points : (m, 3) ndarray of float
    triangles : (t, 3) ndarray of int64
    rim_on_box : (r, 2) ndarray of int64
        Rim edges lying on the box (they need no tip sites).

    Examples
    --------
    >>> p, t, _ = triangulate_polygon_3d([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]], 0.25)
    >>> bool(np.isclose(np.abs(np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])
    ...      ).sum() / 2, 1.0)), bool(np.allclose(p[:, 1], 0))
    (True, True)
    """
    import shapely

    k = 0
    kind = _as_surface(polygon, k)
    if kind[0] != "polygon":
        raise InvalidGeometryError("triangulate_polygon_3d needs a (k, 3) polygon")
    p = kind[1]
    h = float(cell_size)
    if not (np.isfinite(h) and h > 0):
        raise OptionError(f"cell_size must be positive, got {cell_size!r}")
    c, e1, e2, n = _plane_frame(p, k)
    q = p - c
    poly = shapely.Polygon(np.column_stack([q @ e1, q @ e2]))
    if not poly.is_valid:
        raise InvalidGeometryError("face constraint polygon intersects itself")
    box2 = None
    if domain is not None:
        lo, hi = (np.asarray(x, dtype=float) for x in domain)
        box2 = _box_section(c, e1, e2, n, lo, hi)
        if box2 is None or box2.area <= 0:
            return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros((0, 2), np.int64)
        poly = shapely.intersection(poly, box2)
        if poly.geom_type == "MultiPolygon":
            poly = max(poly.geoms, key=lambda g: g.area)
        if poly.geom_type != "Polygon" or poly.area <= 1e-12 * h * h:
            return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros((0, 2), np.int64)
        poly = shapely.set_precision(poly, 0.0).normalize()
        poly = shapely.simplify(poly, 1e-12 * h)
    ring = np.asarray(poly.exterior.coords)[:-1]
    if len(poly.interiors):
        raise InvalidGeometryError("face constraint polygon has holes after clipping")
    # subdivided rim
    nxt = np.roll(ring, -1, axis=0)
    seg = np.linalg.norm(nxt - ring, axis=1)
    rim = []
    for a, b, s in zip(ring, nxt, seg):
        m = max(1, int(np.ceil(s / h - 1e-9)))
        t = np.arange(m)[:, None] / m
        rim.append(a + t * (b - a))
    rim = np.vstack(rim)
    # rim segments on the box get a tall triangle each (their sites must stay inside
    # the box where the surface meets it at an angle); the free rim keeps the lattice
    nxt_r = np.roll(rim, -1, axis=0)
    on_box_seg = np.zeros(len(rim), bool)
    if box2 is not None:
        mid_r = 0.5 * (rim + nxt_r)
        on_box_seg = shapely.distance(shapely.points(mid_r), box2.exterior) <= \
            1e-9 * max(h, float(np.ptp(ring, axis=0).max()))
    apex = _rim_apexes(rim, poly, h, on_box_seg)
    # equilateral lattice
    x0, y0, x1, y1 = poly.bounds
    dy = h * np.sqrt(3) / 2
    ys = np.arange(y0, y1 + dy, dy)
    pts = []
    for j, y in enumerate(ys):
        xs = np.arange(x0 - h + (0.5 * h if j % 2 else 0.0), x1 + h, h)
        pts.append(np.column_stack([xs, np.full_like(xs, y)]))
    lat = np.vstack(pts)
    # centre the lattice in the polygon's bounding box (deterministic, symmetric margins)
    inside = shapely.contains_xy(poly, lat[:, 0], lat[:, 1])
    lat = lat[inside]
    if len(lat):
        dist = shapely.distance(shapely.points(lat), poly.exterior)
        lat = lat[dist >= _RIM_CLEAR_FREE * h]
    if len(lat) and on_box_seg.any():
        box_rim = shapely.multilinestrings(
            [np.stack([rim[i], nxt_r[i]]) for i in np.flatnonzero(on_box_seg)])
        lat = lat[shapely.distance(shapely.points(lat), box_rim) >= _RIM_CLEAR * h]
    if len(lat) and len(apex):
        lat = lat[cKDTree(apex).query(lat)[0] >= 0.6 * h]
    xy = np.vstack([rim, apex, lat])
    nr = len(rim) + len(apex)       # fixed while smoothing
    tri = _delaunay_inside(xy, poly, h)
    # a few Laplacian smoothing steps of the interior points (rim fixed): no obtuse
    # triangles between the rim and the lattice
    for _ in range(_SMOOTH):
        if len(xy) == nr:
            break
        e = np.vstack([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
        e = np.vstack([e, e[:, ::-1]])
        acc = np.zeros_like(xy)
        np.add.at(acc, e[:, 0], xy[e[:, 1]])
        deg = np.bincount(e[:, 0], minlength=len(xy))
        new = acc[nr:] / np.maximum(deg[nr:], 1)[:, None]
        ok = shapely.contains_xy(poly, new[:, 0], new[:, 1])
        xy[nr:][ok] = new[ok]
        tri = _delaunay_inside(xy, poly, h)
    # every rim segment must be a triangle edge
    nr = len(rim)
    rim_edges = np.column_stack([np.arange(nr), (np.arange(nr) + 1) % nr])
    edges = np.sort(np.vstack([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
    have = set(map(tuple, edges.tolist()))
    missing = [e for e in np.sort(rim_edges, axis=1).tolist() if tuple(e) not in have]
    if missing:
        x = rim[missing[0][0]]
        X = c + x[0] * e1 + x[1] * e2
        raise ConstraintConflictError(
            f"could not triangulate the face constraint polygon conformingly near "
            f"({X[0]:.6g}, {X[1]:.6g}, {X[2]:.6g}); try a smaller cell size")
    on_box = np.zeros((0, 2), np.int64)
    if box2 is not None:
        mid = 0.5 * (rim[rim_edges[:, 0]] + rim[rim_edges[:, 1]])
        d = shapely.distance(shapely.points(mid), box2.exterior)
        on_box = rim_edges[d <= 1e-9 * max(h, float(np.ptp(ring, axis=0).max()))]
    used, inv = np.unique(tri, return_inverse=True)
    tri = inv.reshape(-1, 3).astype(np.int64)
    remap = np.full(len(xy), -1, np.int64)
    remap[used] = np.arange(used.size)
    on_box = remap[on_box]
    on_box = on_box[(on_box >= 0).all(axis=1)]
    P = c + xy[used, :1] * e1 + xy[used, 1:2] * e2
    return P, tri, on_box


def _rim_apexes(rim, poly, h, which):
    """A point over every rim segment ``which`` (those on the box), on its perpendicular
    bisector at height :data:`_APEX_HEIGHT` times its length inside the polygon (where
    no other side is near): the rim triangles are then tall isosceles ones, whose
    circumcentres (the fault sites' feet) lie well inside -- sites stay inside the
    domain and off the box planes even where the surface meets the box at a sharp
    angle."""
    import shapely

    nxt = np.roll(rim, -1, axis=0)
    d = nxt - rim
    s = np.linalg.norm(d, axis=1)
    inward = np.column_stack([-d[:, 1], d[:, 0]]) / s[:, None]
    ring = np.asarray(poly.exterior.coords)[:-1]
    area2 = np.sum(ring[:, 0] * np.roll(ring[:, 1], -1) - np.roll(ring[:, 0], -1) * ring[:, 1])
    if area2 < 0:
        inward = -inward
    height = _APEX_HEIGHT * s
    apex = 0.5 * (rim + nxt) + height[:, None] * inward
    ok = which & shapely.contains_xy(poly, apex[:, 0], apex[:, 1])
    ok[ok] = shapely.distance(shapely.points(apex[ok]), poly.exterior) >= 0.9 * height[ok]
    apex = apex[ok]
    # apexes of neighbouring sides closer than half a cell: keep the first
    if len(apex) > 1:
        keep = np.ones(len(apex), bool)
        for i, j in sorted(cKDTree(apex).query_pairs(0.5 * h)):
            if keep[i] and keep[j]:
                keep[j] = False
        apex = apex[keep]
    return apex


def _delaunay_inside(xy, poly, h):
    import shapely

    tri = Delaunay(xy).simplices.astype(np.int64)
    a, b, cc = xy[tri[:, 0]], xy[tri[:, 1]], xy[tri[:, 2]]
    area = 0.5 * ((b[:, 0] - a[:, 0]) * (cc[:, 1] - a[:, 1])
                  - (b[:, 1] - a[:, 1]) * (cc[:, 0] - a[:, 0]))
    cen = (a + b + cc) / 3
    keep = (np.abs(area) > 1e-10 * h * h) & shapely.contains_xy(poly, cen[:, 0], cen[:, 1])
    tri = tri[keep]
    flip = area[keep] < 0
    tri[flip] = tri[flip][:, [0, 2, 1]]
    return tri


def _clip_mesh(pts, tri, lo, hi, tol):
    """Triangles with every vertex in the box; unused vertices removed."""
    inside = np.all((pts >= lo - tol) & (pts <= hi + tol), axis=1)
    tri = tri[inside[tri].all(axis=1)]
    used, inv = np.unique(tri, return_inverse=True)
    p = np.clip(pts[used], lo, hi)
    return p, inv.reshape(-1, 3).astype(np.int64)


# ----------------------------------------------------------------------------- geometry
def _triangle_data(P, T):
    a, b, c = P[T[:, 0]], P[T[:, 1]], P[T[:, 2]]
    ab, ac = b - a, c - a
    nrm = np.cross(ab, ac)
    dbl = np.linalg.norm(nrm, axis=1)
    la, lb, lc = (np.linalg.norm(b - c, axis=1), np.linalg.norm(ac, axis=1),
                  np.linalg.norm(ab, axis=1))
    with np.errstate(divide="ignore", invalid="ignore"):
        rc = la * lb * lc / (2 * dbl)
    return nrm, dbl, rc, (la + lb + lc) / 3


def _pair_sites(P, T, R, unit_n):
    """The two points where the three vertex spheres of every triangle meet."""
    v1, v2, v3 = P[T[:, 0]], P[T[:, 1]], P[T[:, 2]]
    e1, e2 = v2 - v1, v3 - v1
    r1, r2, r3 = R[T[:, 0]], R[T[:, 1]], R[T[:, 2]]
    g11 = np.einsum("ij,ij->i", e1, e1)
    g12 = np.einsum("ij,ij->i", e1, e2)
    g22 = np.einsum("ij,ij->i", e2, e2)
    b1 = 0.5 * (g11 - r2 ** 2 + r1 ** 2)
    b2 = 0.5 * (g22 - r3 ** 2 + r1 ** 2)
    det = g11 * g22 - g12 ** 2
    al = (b1 * g22 - b2 * g12) / det
    be = (b2 * g11 - b1 * g12) / det
    pc = v1 + al[:, None] * e1 + be[:, None] * e2
    d2 = r1 ** 2 - np.einsum("ij,ij->i", pc - v1, pc - v1)
    d = np.sqrt(np.maximum(d2, 0.0))
    return pc + d[:, None] * unit_n, pc - d[:, None] * unit_n, d2


def _rim_edges(T):
    e = np.vstack([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]])
    owner = np.tile(np.arange(len(T)), 3)
    opp = np.concatenate([T[:, 2], T[:, 0], T[:, 1]])
    key = np.sort(e, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    if np.any(cnt > 2):
        raise InvalidGeometryError("a surface edge is shared by more than two triangles "
                                   "(the surface is not a manifold)")
    one = cnt[inv] == 1
    return e[one], owner[one], opp[one]


def _tip_sites(P, R, edges, opp):
    """Point of the circle where the two edge spheres meet, in the plane, outward."""
    a, b = P[edges[:, 0]], P[edges[:, 1]]
    e = b - a
    L2 = np.einsum("ij,ij->i", e, e)
    lam = (L2 + R[edges[:, 0]] ** 2 - R[edges[:, 1]] ** 2) / (2 * L2)
    foot = a + lam[:, None] * e
    rho = np.sqrt(np.maximum(R[edges[:, 0]] ** 2 - lam ** 2 * L2, 0.0))
    w = foot - P[opp]
    w = w - (np.einsum("ij,ij->i", w, e) / L2)[:, None] * e
    w /= np.linalg.norm(w, axis=1)[:, None]
    return foot + rho[:, None] * w


def _inside_spheres(P, R, X, exclude, strict=_STRICT):
    """For every point of X, the first vertex whose sphere strictly contains it (-1 if
    none), ignoring the vertices listed in ``exclude`` (per point, (n, k) with -1 pad)."""
    hit = np.full(len(X), -1, np.int64)
    if not len(X) or not len(P):
        return hit
    tree = cKDTree(X)
    lists = tree.query_ball_point(P, R * (1 - strict))
    for v, lst in enumerate(lists):
        if not lst:
            continue
        idx = np.asarray(lst, np.int64)
        idx = idx[~np.any(exclude[idx] == v, axis=1)]
        idx = idx[hit[idx] < 0]
        hit[idx] = v
    return hit


def _mirrors(X, lo, hi, reach):
    """Images of the points across the six box planes within ``reach`` of them."""
    out, src = [], []
    for ax in range(3):
        for side, val in ((0, lo[ax]), (1, hi[ax])):
            d = np.abs(X[:, ax] - val)
            m = np.flatnonzero(d < reach)
            if m.size:
                Y = X[m].copy()
                Y[:, ax] = 2 * val - Y[:, ax]
                out.append(Y)
                src.append(m)
    if not out:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    return np.vstack(out), np.concatenate(src)


def _triangulated(face_constraints, h, fc_rho, bbox, lo, hi):
    """Every surface as triangles: a planar polygon triangulated here at ``h`` (times the
    smallest ``fc_rho`` at its vertices), clipped to the box; a given triangulation
    checked (no zero-area triangle) and clipped.  Returns per surface its points,
    triangles (global vertex numbers), rim edges on the box, and triangles' surface."""
    Ps, Ts, box_edges, tsurf = [], [], [], []
    nv = 0
    for k in range(len(face_constraints)):
        s = _as_surface(face_constraints[k], k)
        if s[0] == "polygon":
            hk = h
            if fc_rho is not None:
                v = np.asarray(fc_rho(s[1]), dtype=float).ravel()
                if v.size == 0 or not np.all(np.isfinite(v) & (v > 0)):
                    raise OptionError(
                        f"fc_rho must return positive factors (face_constraints[{k}])")
                hk = h * float(v.min())
            P, T, onb = triangulate_polygon_3d(s[1], hk, domain=bbox)
        else:
            P, T = s[1], s[2]
            _, dbl, _, ell = _triangle_data(P, T)
            bad = np.flatnonzero(~(dbl > 1e-10 * np.maximum(ell, 1e-300) ** 2))
            if bad.size:
                raise InvalidGeometryError(
                    f"face_constraints[{k}]: triangle {int(bad[0])} has zero area "
                    f"(vertices {T[bad[0]].tolist()})")
            onb = np.zeros((0, 2), np.int64)
            if bbox is not None:
                tol = 1e-9 * float(np.linalg.norm(hi - lo))
                P, T = _clip_mesh(P, T, lo, hi, tol)
        if not len(T):
            raise InvalidGeometryError(
                f"face_constraints[{k}] lies entirely outside the domain (or covers no "
                f"triangle inside it)")
        Ps.append(P)
        Ts.append(T + nv)
        box_edges.append(onb + nv)
        tsurf.append(np.full(len(T), k, np.int64))
        nv += len(P)
    return Ps, Ts, box_edges, tsurf


def _tip_edges(P, T, box_edges, bbox, lo, hi):
    """The rim edges that get a tip site: all but those on the box (the polygon's
    edges the clip made, and a triangulated surface's edges lying on a box plane); with
    the triangle owning each and its opposite vertex."""
    redges, rowner, ropp = _rim_edges(T)
    if len(redges):
        onb = np.vstack(box_edges)
        if len(onb):
            onset = set(map(tuple, np.sort(onb, axis=1).tolist()))
            keep = np.array([tuple(e) not in onset for e in np.sort(redges, axis=1).tolist()])
            redges, rowner, ropp = redges[keep], rowner[keep], ropp[keep]
        if bbox is not None and len(redges):
            # a triangulated surface's rim edges on a box plane need no tip either
            tolb = 1e-9 * float(np.linalg.norm(hi - lo))
            a, b = P[redges[:, 0]], P[redges[:, 1]]
            same = np.zeros(len(redges), bool)
            for ax in range(3):
                for val in (lo[ax], hi[ax]):
                    same |= (np.abs(a[:, ax] - val) <= tolb) & (np.abs(b[:, ax] - val) <= tolb)
            redges, rowner, ropp = redges[~same], rowner[~same], ropp[~same]
    return redges, rowner, ropp


def _kept_tips(P, R, redges, ropp, rowner, excl_tip, ell, bbox, lo, hi, Lbox):
    """The tip sites beyond the rim edges and which to keep: not outside the box (with a
    margin), not inside a vertex sphere (nor their mirror images across the box planes),
    one of two that nearly coincide."""
    tips = _tip_sites(P, R, redges, ropp) if len(redges) else np.zeros((0, 3))
    keep = np.ones(len(tips), bool)
    if len(tips):
        if bbox is not None:
            marg = _BOX_MARGIN * ell[rowner]
            keep &= np.all((tips > lo + marg[:, None]) & (tips < hi - marg[:, None]), axis=1)
        keep &= _inside_spheres(P, R, tips, excl_tip) < 0
        if bbox is not None and keep.any():
            Y, src = _mirrors(tips, lo, hi, float(R.max()))
            mh = _inside_spheres(P, R, Y, np.full((len(Y), 1), -1))
            keep[src[mh >= 0]] = False
        # two tips closer than a small fraction of the size: keep one
        if keep.sum() > 1:
            idx = np.flatnonzero(keep)
            pr = cKDTree(tips[idx]).query_pairs(1e-6 * Lbox, output_type="ndarray")
            if len(pr):
                keep[idx[pr[:, 1]]] = False
    return tips, keep


def _size_function_in_metres(func):
    """The old ``size_function=`` of :func:`surface_sites_3d` (sizes in metres), passed on
    as ``fc_rho`` (factors of ``cell_size``), with a warning."""

    @functools.wraps(func)
    def wrapper(*args, size_function=None, **kwargs):
        if size_function is not None:
            if "fc_rho" in kwargs:
                raise OptionError("surface_sites_3d: give fc_rho= only (size_function= is its "
                                  "old name, in metres)")
            warnings.warn("surface_sites_3d(size_function=...) in metres is deprecated: give "
                          "fc_rho=, a factor of cell_size", DeprecationWarning, stacklevel=3)
            h = float(args[1] if len(args) > 1 else kwargs["cell_size"])
            kwargs["fc_rho"] = lambda x: np.asarray(size_function(x), dtype=float) / h
        return func(*args, **kwargs)

    wrapper.__renamed__ = {"size_function": "fc_rho"}
    return wrapper


@renamed(surfaces="face_constraints", domain="bbox")
@_size_function_in_metres
def surface_sites_3d(face_constraints: Sequence, cell_size: float, *,
                     fc_rho: Callable | None = None,
                     offset_factor: float = 0.3,
                     bbox: tuple | None = None) -> SurfaceSites3D:
    """Mirror sites whose Voronoi faces are the triangles of the given surfaces.

    Parameters
    ----------
    face_constraints : sequence
        Each a planar polygon ``(k, 3)`` array_like of float [m], triangulated here with
        triangles of side ``cell_size``, or a triangulated surface ``(points (m, 3),
        triangles (t, 3))`` used as given (MRST's input; it is not refined, so its
        triangles set the fault cell size).
    cell_size : float [m]
        Triangle size for planar polygons.
    fc_rho : callable, optional
        ``f(xyz) -> factor`` of ``cell_size`` (MRST's ``FCRho``); a polygon is triangulated
        with ``cell_size`` times the smallest value at its vertices (uniform triangles per
        polygon).  (Before 0.2 this was ``size_function``, in metres; that keyword still
        works, with a warning.)
    offset_factor : float, default 0.3
        Target distance of the pair sites from their triangle, relative to the local edge
        length (it sets the sphere radii; MRST takes radii ``R`` directly).  Reduced locally
        where the empty-sphere condition needs it.
    bbox : ((3,), (3,)) array_like, optional
        ``(lower, upper)`` corners of the box: polygons are clipped to it, triangles with a
        vertex outside it dropped (a surface that ends outside the box therefore stops up
        to one triangle short of the box), sites kept strictly inside, rim edges on the
        box get no tip site, and mirror images across the box planes are checked.

    Returns
    -------
    SurfaceSites3D

    Raises
    ------
    InvalidGeometryError
        Malformed surfaces, NaNs, a degenerate (zero-area) triangle, a surface entirely
        outside the domain (naming it).
    ConstraintConflictError
        The empty-sphere condition cannot be met (surfaces intersecting or closer than
        about their triangle size to each other: intersecting surfaces are not supported
        yet).

    See Also
    --------
    surface_conflict_removal_3d, pebigrid.composite_pebi_grid_3d
    MRST ``surfaceSites3D`` (no tip sites, no box, fixed radii).

    Examples
    --------
    >>> F = surface_sites_3d([[[0.5, 0, 0], [0.5, 1, 0], [0.5, 1, 1], [0.5, 0, 1]]], 0.25,
    ...                      bbox=([0, 0, 0], [1, 1, 1]))
    >>> F.pairs.shape[0] == F.triangles.shape[0], bool(np.allclose(
    ...     F.sites[F.pairs[:, 0], 0] + F.sites[F.pairs[:, 1], 0], 1.0))
    (True, True)
    """
    try:
        ns = len(face_constraints)
    except TypeError:
        raise InvalidGeometryError("face_constraints must be a sequence of surfaces") from None
    h = float(cell_size)
    if not (np.isfinite(h) and h > 0):
        raise OptionError(f"cell_size must be positive, got {cell_size!r}")
    of = float(offset_factor)
    if not (np.isfinite(of) and 0 < of < 2):
        raise OptionError(f"offset_factor must lie in (0, 2), got {offset_factor!r}")
    lo = hi = None
    if bbox is not None:
        lo, hi = (np.asarray(x, dtype=float).ravel() for x in bbox)
    Ps, Ts, box_edges, tsurf = _triangulated(face_constraints, h, fc_rho, bbox, lo, hi)
    if not ns:
        z = np.zeros(0, np.int64)
        return SurfaceSites3D(np.zeros((0, 3)), np.zeros((0, 2), np.int64), np.zeros((0, 3)),
                              np.zeros((0, 3), np.int64), np.zeros(0), z, z, z)
    P = np.vstack(Ps)
    T = np.vstack(Ts)
    tsurf = np.concatenate(tsurf)
    vsurf = np.repeat(np.arange(ns), [len(p) for p in Ps])
    nrm, dbl, rc, ell = _triangle_data(P, T)
    bad = np.flatnonzero(~(dbl > 1e-10 * ell ** 2))
    if bad.size:
        raise InvalidGeometryError(
            f"face_constraints[{int(tsurf[bad[0]])}]: a triangle has zero area after "
            f"clipping near {tuple(P[T[bad[0], 0]].round(9).tolist())}")
    un = nrm / dbl[:, None]
    nvt = len(P)
    rc_max = np.zeros(nvt)
    np.maximum.at(rc_max, T.ravel(), np.repeat(rc, 3))
    ell_v = np.bincount(T.ravel(), np.repeat(ell, 3), nvt) / np.maximum(
        np.bincount(T.ravel(), minlength=nvt), 1)
    # per vertex, the largest circumradius over its one-ring (smooth radii; unequal
    # radii also break the exact ties of cocircular rim/apex quadruples)
    ring = np.zeros(nvt)
    np.maximum.at(ring, T.ravel(), np.repeat(rc_max[T].max(axis=1), 3))
    rc_max = ring
    delta = np.full(nvt, of)
    redges, rowner, ropp = _tip_edges(P, T, box_edges, bbox, lo, hi)
    nt = len(T)
    excl_pair = np.column_stack([T, np.full(nt, -1)])
    excl_tip = np.column_stack([redges, np.full((len(redges), 2), -1)])
    Lbox = float(np.linalg.norm(hi - lo)) if bbox is not None else float(
        np.linalg.norm(np.ptp(P, axis=0)))
    cross: set = set()      # pairs of surfaces whose sites and spheres conflicted
    box_trouble = None      # (surface, site, triangle normal) kept from the box planes
    for it in range(_MAX_ADJUST + 1):
        R = np.sqrt(rc_max ** 2 + (delta * ell_v) ** 2)
        up, dn, d2 = _pair_sites(P, T, R, un)
        if np.any(d2 <= (0.01 * ell) ** 2) and cross:
            a, b = sorted(cross)[0]
            raise ConstraintConflictError(
                f"face_constraints[{a}] and face_constraints[{b}] intersect or come closer "
                f"than their triangle size: intersecting surfaces are not supported yet "
                f"here; pebigrid.fracture_grid_3d traces intersecting planar fractures "
                f"that lie inside the box (without wells)")
        if np.any(d2 <= (0.01 * ell) ** 2):
            t = int(np.argmin(d2 / ell ** 2))
            x = P[T[t]].mean(axis=0)
            if box_trouble is not None:
                raise ConstraintConflictError(_sharp_box_message(*box_trouble, lo, hi))
            raise ConstraintConflictError(
                f"face_constraints[{int(tsurf[t])}]: the vertex spheres of a triangle near "
                f"({x[0]:.6g}, {x[1]:.6g}, {x[2]:.6g}) do not intersect (an obtuse triangle "
                f"next to much smaller ones); give a better-shaped triangulation")
        X = np.vstack([up, dn])
        tri_of = np.concatenate([np.arange(nt), np.arange(nt)])
        excl = np.vstack([excl_pair, excl_pair])
        hit = _inside_spheres(P, R, X, excl)
        bad_box = np.zeros(len(X), bool)
        if bbox is not None:
            marg = _BOX_MARGIN * ell[tri_of]
            bad_box = np.any((X < lo + marg[:, None]) | (X > hi - marg[:, None]), axis=1)
            Y, src = _mirrors(X, lo, hi, float(R.max()))
            mh = _inside_spheres(P, R, Y, np.full((len(Y), 1), -1))
            m = mh >= 0
            mirror_hit = np.zeros(len(X), bool)
            mirror_hit[src[m]] = hit[src[m]] < 0
            hit[src[m]] = np.where(hit[src[m]] >= 0, hit[src[m]], mh[m])
        bad = np.flatnonzero((hit >= 0) | bad_box)
        if bbox is not None:
            near_box = np.flatnonzero(bad_box | mirror_hit)
            box_trouble = None if not near_box.size else (
                int(tsurf[tri_of[near_box[0]]]), X[near_box[0]], un[tri_of[near_box[0]]])
        hh = bad[hit[bad] >= 0]
        sa, sb = tsurf[tri_of[hh]], vsurf[hit[hh]]
        cross.update((int(min(x, y)), int(max(x, y))) for x, y in zip(sa, sb) if x != y)
        if not bad.size:
            break
        if it == _MAX_ADJUST:
            s = int(bad[0])
            t = int(tri_of[s])
            x = X[s]
            if cross:
                a, b = sorted(cross)[0]
                raise ConstraintConflictError(
                    f"face_constraints[{a}] and face_constraints[{b}] intersect or come "
                    f"closer than their triangle size: intersecting surfaces are not "
                    f"supported yet")
            if bbox is not None and mirror_hit[s]:
                what = ("its mirror image across a box plane lies inside a vertex sphere "
                        "(the surface meets the box at a sharp angle; use smaller "
                        "triangles there)")
            elif hit[s] >= 0:
                other = int(vsurf[hit[s]])
                what = (f"it lies inside the sphere of a vertex of face_constraints[{other}]"
                        + (" (intersecting or too close surfaces are not supported yet)"
                           if other != tsurf[t] else
                           " (the surface is too curved or not Delaunay for its triangle "
                           "size; refine it)"))
            else:
                what = "it cannot be kept inside the domain"
            raise ConstraintConflictError(
                f"face_constraints[{int(tsurf[t])}]: a fault site at ({x[0]:.6g}, "
                f"{x[1]:.6g}, {x[2]:.6g}) breaks the empty-sphere condition: {what}")
        vs = np.unique(np.concatenate([T[tri_of[bad]].ravel(), hit[bad][hit[bad] >= 0]]))
        delta[vs] *= 0.75
        # graded: no vertex of a triangle keeps more than 1.25 times its smallest offset
        for _ in range(8):
            lim = np.full(nvt, np.inf)
            np.minimum.at(lim, T.ravel(), np.repeat(1.25 * delta[T].min(axis=1), 3))
            if np.all(delta <= lim):
                break
            delta = np.minimum(delta, lim)
    R = np.sqrt(rc_max ** 2 + (delta * ell_v) ** 2)
    tips, keep = _kept_tips(P, R, redges, ropp, rowner, excl_tip, ell, bbox, lo, hi, Lbox)
    tips, towner = tips[keep], rowner[keep]
    sites = np.vstack([up, dn, tips])
    pairs = np.column_stack([np.arange(nt), nt + np.arange(nt)]).astype(np.int64)
    site_tri = np.concatenate([np.arange(nt), np.arange(nt), np.full(len(tips), -1)])
    site_surf = np.concatenate([tsurf, tsurf, tsurf[towner]]).astype(np.int64)
    arrays = [sites, pairs, P, T, R, tsurf, site_surf, site_tri]
    for a in arrays:
        a.flags.writeable = False
    return SurfaceSites3D(*arrays, num_tips_dropped=int((~keep).sum()))


def _sharp_box_message(k, x, normal, lo, hi):
    """Why the sites of face_constraints[k] near ``x`` cannot stay in the box."""
    gap = np.concatenate([x - lo, hi - x])
    j = int(np.argmin(np.abs(gap)))
    axis, value = j % 3, (lo if j < 3 else hi)[j % 3]
    angle = float(np.degrees(np.arcsin(min(1.0, np.sqrt(max(0.0, 1 - normal[axis] ** 2))))))
    where = (f"face_constraints[{k}] meets the box face {'xyz'[axis]} = {value:.6g} at "
             f"{angle:.0f} degrees near ({x[0]:.6g}, {x[1]:.6g}, {x[2]:.6g}): its fault "
             f"sites cannot be kept inside the domain (or their mirror images out of the "
             f"vertex spheres)")
    if angle < 60.0:
        return (f"{where} at so sharp an angle (60 degrees and more work) -- end the fault "
                f"inside the domain or extend the domain")
    return (f"{where} so close to another box face or an edge of the box -- end the fault "
            f"farther from the box's edges, or extend the domain")


def surface_conflict_removal_3d(points: ArrayLike, centres: ArrayLike,
                                radii: float | ArrayLike) -> NDArray[np.float64]:
    """The points lying outside every sphere (centre ``centres[i]``, radius ``radii[i]``).

    Parameters
    ----------
    points : (n, 3) array_like of float [m]
        Background sites.
    centres : (m, 3) array_like of float [m]
        Sphere centres (the surface vertices, :attr:`SurfaceSites3D.points`).
    radii : float or (m,) array_like of float [m]
        Sphere radii (:attr:`SurfaceSites3D.radii`).  A point on a sphere, to a relative
        ``1e-9``, counts as inside (it would tie with the fault sites).

    Returns
    -------
    (k, 3) ndarray of float
        The points kept, in their order.

    See Also
    --------
    surface_sites_3d
    MRST ``surfaceSufCond3D``.

    Examples
    --------
    >>> surface_conflict_removal_3d([[0, 0, 0], [1, 0, 0]], [[0, 0, 0.1]], 0.5).tolist()
    [[1.0, 0.0, 0.0]]
    """
    from ..geometry.polygons import as_points
    from .conflicts import conflict_mask

    pts = as_points(points, "points", dim=3)
    cen = as_points(centres, "centres", dim=3)
    return pts[~conflict_mask(pts, cen, radii)]
