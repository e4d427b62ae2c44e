"""Sites whose cells trace 3D cell constraints (well paths): :func:`line_sites_3d`, and the
removal of background sites that would cut the well cells apart:
:func:`line_conflict_removal_3d`.

Data flow of :func:`line_sites_3d`
----------------------------------
1. Validate every path (a ``(k, 3)`` polyline, or a single point).
2. Find the *junctions*: a vertex of one path lying on another path (a branch of a
   multilateral well starting on the main bore), and the crossing points of segments of
   different paths.  Every path gets a vertex there, so both paths hold the point.
3. Subdivide every segment of every path by the local size (corners and junctions are
   sites), then merge the sites that coincide across paths: a junction is one site, shared.
4. Per site, the conflict radius is the largest distance to a site next to it along any
   path (MRST ``lineSites3D``'s ``R``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from .._deprecation import renamed
from ..errors import InvalidGeometryError, OptionError
from ..geometry.graph import lowest_in_component
from .conflicts import conflict_mask

__all__ = ["LineSites3D", "line_sites_3d", "line_conflict_removal_3d"]

#: Points of two paths closer than this (relative to the diagonal of the paths' bounding
#: box, or the cell size if larger) are the same point: a junction.
_JUNCTION_TOL = 1e-9


@dataclass(frozen=True, eq=False)
class LineSites3D:
    """Sites generated for 3D cell constraints (see :func:`line_sites_3d`).

    Attributes
    ----------
    sites : (n, 3) ndarray of float [m]
        The well sites; a junction (branching or crossing point) appears once.
    spacing : (n,) ndarray of float [m]
        Largest distance from each site to a site next to it along a path (MRST ``R``):
        the radius of the sphere that background sites must stay out of.
    site_constraint : (n,) ndarray of int64
        Index, in the user's list, of the path each site belongs to; a site shared by
        several paths belongs to the lowest-numbered one.
    path_sites : tuple of (k_i,) ndarray of int64
        Per user path, the indices into ``sites`` of its sites in order along it
        (junctions included; a point well has one).
    junctions : (m,) ndarray of int64
        Indices of the sites shared by two or more paths.
    protection : (p, 3) ndarray of float [m]
        Protection sites (``prot_layer=True``): a ring of six around every well site in
        the plane normal to the path, at distance ``prot_d`` (rings staggered), and one beyond each end of
        a path; empty otherwise.
    protection_spacing : (p,) ndarray of float [m]
        The protection distance of every protection site.
    protection_site : (p,) ndarray of int64
        The well site each protection site protects.
    """

    sites: NDArray[np.float64]
    spacing: NDArray[np.float64]
    site_constraint: NDArray[np.int64]
    path_sites: tuple
    junctions: NDArray[np.int64]
    protection: NDArray[np.float64] = dataclasses.field(
        default_factory=lambda: np.zeros((0, 3)))
    protection_spacing: NDArray[np.float64] = dataclasses.field(
        default_factory=lambda: np.zeros(0))
    protection_site: NDArray[np.int64] = dataclasses.field(
        default_factory=lambda: np.zeros(0, np.int64))

    @property
    def num_sites(self) -> int:
        return int(self.sites.shape[0])


def _as_paths(paths) -> list[NDArray[np.float64]]:
    from ..geometry.polylines import as_polylines

    out = as_polylines(paths, "cell_constraints", allow_points=True, dim=3)
    raw = list(paths)
    for k, (p, r) in enumerate(zip(out, raw)):
        shape = np.shape(r)
        if p.shape[0] == 1 and not (shape == (3,) or shape == (1, 3)):
            raise InvalidGeometryError(
                f"cell_constraints[{k}] needs at least two distinct vertices (or a single "
                f"point of shape (3,)), got {shape[0]} vertices, all at "
                f"({', '.join(f'{v:.6g}' for v in p[0])})")
    return out


def _size_functions(size_function, n: int) -> list:
    if size_function is None or callable(size_function):
        return [size_function] * n
    try:
        fs = list(size_function)
    except TypeError:
        raise OptionError(
            f"size_function must be a callable or a sequence of {n} callables, got "
            f"{type(size_function).__name__}") from None
    if len(fs) != n or not all(f is None or callable(f) for f in fs):
        raise OptionError(
            f"size_function must be a callable or a sequence of {n} callables (one per "
            f"path), got {len(fs)} entries")
    return fs


def _eval_size(f, xyz: NDArray, h0: float, k: int) -> NDArray[np.float64]:
    if f is None:
        return np.full(len(xyz), h0)
    try:
        v = np.asarray(f(xyz), dtype=np.float64).ravel()
    except (TypeError, ValueError) as exc:
        raise OptionError(f"size_function of cell_constraints[{k}] failed: {exc}") \
            from None
    if v.size == 1:
        v = np.repeat(v, len(xyz))
    if v.size != len(xyz) or not np.all(np.isfinite(v) & (v > 0)):
        raise OptionError(
            f"size_function of cell_constraints[{k}] must return {len(xyz)} finite positive "
            f"factors, got {v[:5]!r}{' ...' if v.size > 5 else ''}")
    return h0 * v


def _segment_closest(p0, p1, q0, q1):
    """Parameters ``(s, t)`` in [0, 1] of the closest points of segments ``p0 p1`` and
    ``q0 q1`` (arrays of shape (m, 3)), and the distance between them."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = np.einsum("ij,ij->i", d1, r)
    b = np.einsum("ij,ij->i", d1, d2)
    den = a * e - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(den > 1e-14 * a * e, np.clip((b * f - c * e) / den, 0, 1), 0.0)
        t = (b * s + f) / e
        # clamp t and recompute s
        t_c = np.clip(t, 0, 1)
        s = np.where(t < 0, np.clip(-c / a, 0, 1), np.where(t > 1, np.clip((b - c) / a, 0, 1),
                                                            s))
        t = t_c
    x = p0 + s[:, None] * d1
    y = q0 + t[:, None] * d2
    return s, t, np.linalg.norm(x - y, axis=1), 0.5 * (x + y)


def _junctions(paths: list[NDArray], tol: float) -> list[list[tuple[int, float, NDArray]]]:
    """Per path, the points ``(segment, parameter, xyz)`` where it meets another path."""
    segs = [(k, j) for k, p in enumerate(paths) for j in range(len(p) - 1)]
    out: list[list] = [[] for _ in paths]
    # point wells and vertices of every path lying on segments of others
    verts = np.vstack(paths)
    owner = np.repeat(np.arange(len(paths)), [len(p) for p in paths])
    if not segs:
        return out
    sk = np.array([s[0] for s in segs])
    sj = np.array([s[1] for s in segs])
    A = np.array([paths[k][j] for k, j in segs])
    B = np.array([paths[k][j + 1] for k, j in segs])
    # vertex on segment
    vi, si = np.meshgrid(np.arange(len(verts)), np.arange(len(segs)), indexing="ij")
    vi, si = vi.ravel(), si.ravel()
    m = owner[vi] != sk[si]
    vi, si = vi[m], si[m]
    d = B[si] - A[si]
    dd = np.einsum("ij,ij->i", d, d)
    t = np.clip(np.einsum("ij,ij->i", verts[vi] - A[si], d) / dd, 0, 1)
    dist = np.linalg.norm(A[si] + t[:, None] * d - verts[vi], axis=1)
    hit = dist <= tol
    for v, s, tt in zip(vi[hit], si[hit], t[hit]):
        out[sk[s]].append((int(sj[s]), float(tt), verts[v]))
    # segment crossing segment (interiors)
    ia, ib = np.triu_indices(len(segs), 1)
    m = sk[ia] != sk[ib]
    ia, ib = ia[m], ib[m]
    if ia.size:
        s, t, dist, x = _segment_closest(A[ia], B[ia], A[ib], B[ib])
        hit = dist <= tol
        for a, b, ss, tt, xx in zip(ia[hit], ib[hit], s[hit], t[hit], x[hit]):
            out[sk[a]].append((int(sj[a]), float(ss), xx))
            out[sk[b]].append((int(sj[b]), float(tt), xx))
    return out


def _insert(path: NDArray, points: list, tol: float) -> tuple[NDArray, NDArray[np.bool_]]:
    """``path`` with the junction ``points`` inserted as vertices; and which vertices are
    fixed sites (end points and junctions)."""
    fixed = np.zeros(len(path), bool)
    fixed[[0, -1]] = True
    if not points:
        return path, fixed
    key = [(j + t, x) for j, t, x in points]
    key.sort(key=lambda kx: kx[0])
    new_pts, new_fix, pos = [], [], []
    for s, x in key:
        j = min(int(np.floor(s)), len(path) - 2)
        # a junction at a vertex: that vertex is fixed
        dv = np.linalg.norm(path[[j, j + 1]] - x, axis=1)
        if dv[0] <= tol:
            fixed[j] = True
            continue
        if dv[1] <= tol:
            fixed[j + 1] = True
            continue
        new_pts.append(x)
        new_fix.append(True)
        pos.append(s)
    if not new_pts:
        return path, fixed
    allpos = np.concatenate([np.arange(len(path), dtype=float), pos])
    pts = np.vstack([path, np.array(new_pts)])
    fx = np.concatenate([fixed, new_fix])
    o = np.argsort(allpos, kind="stable")
    pts, fx = pts[o], fx[o]
    keep = np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > tol]
    # merged duplicates keep the fixed flag
    grp = np.cumsum(keep) - 1
    fx = np.bincount(grp, weights=fx.astype(float)) > 0
    return pts[keep], fx


def _subdivide(a: NDArray, b: NDArray, f, h0: float, k: int) -> NDArray[np.float64]:
    """Points from ``a`` to ``b`` (``a`` included, ``b`` not) spaced by the size field."""
    n = 65
    t = np.linspace(0.0, 1.0, n)
    x = a + t[:, None] * (b - a)
    h = _eval_size(f, x, h0, k)
    L = float(np.linalg.norm(b - a))
    w = np.concatenate([[0], np.cumsum(np.diff(t) * L * 0.5 * (1 / h[1:] + 1 / h[:-1]))])
    m = max(1, int(np.round(w[-1])))
    tt = np.interp(np.arange(m) * w[-1] / m, w, t)
    return a + tt[:, None] * (b - a)


@renamed(paths="cell_constraints", size_function="cc_rho")
def line_sites_3d(cell_constraints: Sequence[ArrayLike], cell_size: float, *,
                  cc_rho: Callable | Sequence[Callable | None] | None = None,
                  junction_tol: float = _JUNCTION_TOL, prot_layer: bool = False,
                  prot_d: float | None = None) -> LineSites3D:
    """Sites spaced by the local cell size along 3D well paths, whose cells trace them.

    Parameters
    ----------
    cell_constraints : sequence of (k, 3) array_like of float [m]
        The well paths, each a polyline (or a single point ``(3,)``).  A multilateral
        well is given as several polylines: a branch starts (or ends) on a vertex or a
        segment of another path, and that branching point becomes one site shared by
        both.  Paths that cross are split at the crossing point, also one shared site.
    cell_size : float [m]
        Target distance between consecutive sites.
    cc_rho : callable or sequence of callables, optional
        ``size_function(xyz) -> (m,) factor`` multiplying ``cell_size`` along the paths
        (one callable for all paths, or one per path, ``None`` for uniform).  MRST passes
        absolute sizes; here, as in :func:`pebigrid.line_sites_2d`, a factor.
    junction_tol : float, default 1e-9
        Points of different paths closer than ``junction_tol`` times the size of the
        problem (the larger of the paths' bounding-box diagonal and ``cell_size``) meet.
    prot_layer : bool, default False
        Also place protection sites: around every well site a ring of six at distance
        ``prot_d`` in the plane normal to the path (rings carried along the path by
        parallel transport, every other ring rotated by 30 degrees), and one site
        ``prot_d`` beyond each end of a path.  On straight stretches the well cells are
        then symmetric about the path, their centroids on it.  (Staggered rings avoid the
        six-fold cospherical points of aligned rings, whose Voronoi vertices split
        differently in map coordinates.)  Protection sites closer than ``0.9 prot_d`` to another well
        site, or than ``0.5 prot_d`` to an earlier protection site, are dropped (at
        junctions and sharp corners).  The 3D analogue of MRST's ``protLayer``.
    prot_d : float [m], optional
        Protection distance (default: each site's spacing).

    Returns
    -------
    LineSites3D
        Sites (corners of the paths and junctions included, the sites of every segment
        equally spaced), their conflict radii, owning paths, and per path its sites in
        order.  Interior corner sites closer than half the local size to a neighbouring
        end point or junction are dropped (they would make a needle cell).

    Raises
    ------
    InvalidGeometryError
        Naming the path: not a ``(k, 3)`` array, NaN or infinite coordinates, fewer than
        two distinct vertices (other than a single point), ``cell_size <= 0``, or a size
        function returning non-positive values.

    Notes
    -----
    Paths that come close without touching (closer than the cell size, farther than
    ``junction_tol``) are not merged: their sites may crowd each other, giving thin well
    cells.  Split them, or join them at a common point, yourself.

    See Also
    --------
    line_conflict_removal_3d : drop the background sites that would cut the well cells.
    pebigrid.composite_pebi_grid_3d : the builder that uses both.
    MRST ``lineSites3D``.

    Examples
    --------
    >>> main = [[0.5, 0.5, 0.1], [0.5, 0.5, 0.9]]
    >>> branch = [[0.5, 0.5, 0.5], [0.9, 0.5, 0.7]]       # starts on the main bore
    >>> ws = line_sites_3d([main, branch], 0.1)
    >>> ws.num_sites, ws.junctions.tolist(), [len(p) for p in ws.path_sites]
    (13, [4], [9, 5])
    >>> ws.sites[ws.path_sites[1][0]].tolist()          # the branch starts on the shared site
    [0.5, 0.5, 0.5]
    """
    try:
        h0 = float(cell_size)
    except (TypeError, ValueError):
        raise OptionError(f"cell_size must be a positive number, got {cell_size!r}") \
            from None
    if not (np.isfinite(h0) and h0 > 0):
        raise OptionError(f"cell_size must be a positive number, got {cell_size!r}")
    plist = _as_paths(cell_constraints)
    n = len(plist)
    fs = _size_functions(cc_rho, n)
    if n == 0:
        z = np.zeros(0, np.int64)
        return LineSites3D(np.zeros((0, 3)), np.zeros(0), z, (), z)
    allv = np.vstack(plist)
    scale = max(float(np.linalg.norm(np.ptp(allv, axis=0))), h0)
    jt = float(junction_tol)
    if not (np.isfinite(jt) and 0 <= jt < 1e-2):
        raise OptionError(f"junction_tol must lie in [0, 0.01), got {junction_tol!r}")
    tol = jt * scale
    junc = _junctions(plist, tol)
    pts_all, fixed_all, path_of = [], [], []
    for k, p in enumerate(plist):
        if len(p) == 1:
            pts_all.append(p)
            fixed_all.append(np.array([True]))
            path_of.append(np.array([k]))
            continue
        q, fx = _insert(p, junc[k], tol)
        sub = [_subdivide(q[j], q[j + 1], fs[k], h0, k) for j in range(len(q) - 1)]
        counts = [len(s) for s in sub]
        pts = np.vstack(sub + [q[-1:]])
        isfix = np.zeros(len(pts), bool)
        starts = np.r_[0, np.cumsum(counts)]  # index of vertex j of q in pts
        isfix[starts] = fx
        # drop non-fixed vertices (corners) too close to a fixed neighbour
        hloc = _eval_size(fs[k], pts, h0, k)
        keep = np.ones(len(pts), bool)
        corner = np.zeros(len(pts), bool)
        corner[starts[1:-1]] = True
        corner &= ~isfix
        for i in np.flatnonzero(corner):
            for jn in (i - 1, i + 1):
                if isfix[jn] and np.linalg.norm(pts[i] - pts[jn]) < 0.5 * hloc[i]:
                    keep[i] = False
        pts_all.append(pts[keep])
        fixed_all.append(isfix[keep])
        path_of.append(np.full(int(keep.sum()), k))
    P = np.vstack(pts_all)
    owner = np.concatenate(path_of)
    ptr = np.r_[0, np.cumsum([len(x) for x in pts_all])]
    # merge coincident sites of different paths (junctions)
    if tol > 0:
        pairs = cKDTree(P).query_pairs(tol, output_type="ndarray")
        rep = lowest_in_component(len(P), pairs[:, 0], pairs[:, 1]) if len(pairs) else \
            np.arange(len(P))
    else:
        _, inv = np.unique(P, axis=0, return_inverse=True)
        first = np.full(int(inv.max()) + 1, len(P))
        np.minimum.at(first, inv.ravel(), np.arange(len(P)))
        rep = first[inv.ravel()]
    uniq, new = np.unique(rep, return_inverse=True)
    sites = P[uniq]
    site_owner = np.full(len(uniq), n, np.int64)
    np.minimum.at(site_owner, new, owner)
    path_sites = []
    for k in range(n):
        idx = new[ptr[k]:ptr[k + 1]]
        idx = idx[np.r_[True, idx[1:] != idx[:-1]]]
        path_sites.append(idx.astype(np.int64))
    # conflict radius: the largest distance to a neighbour along any path
    spacing = np.zeros(len(sites))
    for k, idx in enumerate(path_sites):
        if len(idx) == 1:
            spacing[idx[0]] = max(spacing[idx[0]], float(_eval_size(fs[k], sites[idx], h0, k)[0]))
            continue
        d = np.linalg.norm(np.diff(sites[idx], axis=0), axis=1)
        np.maximum.at(spacing, idx[:-1], d)
        np.maximum.at(spacing, idx[1:], d)
    member = np.unique(np.concatenate([ix * n + k for k, ix in enumerate(path_sites)]))
    npaths = np.bincount(member // n, minlength=len(sites))
    junctions = np.flatnonzero(npaths > 1).astype(np.int64)
    prot = np.zeros((0, 3))
    prot_sp = np.zeros(0)
    prot_of = np.zeros(0, np.int64)
    if prot_layer:
        prot, prot_sp, prot_of = _protection(sites, spacing, path_sites, prot_d)
    for a in (sites, spacing, site_owner, junctions, prot, prot_sp, prot_of, *path_sites):
        a.flags.writeable = False
    return LineSites3D(sites, spacing, site_owner, tuple(path_sites), junctions, prot,
                       prot_sp, prot_of)


#: Protection sites per ring.
_RING = 6


def _protection(sites, spacing, path_sites, prot_d):
    if prot_d is None:
        dist = spacing.copy()
    else:
        d = float(prot_d)
        if not (np.isfinite(d) and d > 0):
            raise OptionError(f"prot_d must be a positive number, got {prot_d!r}")
        dist = np.full(len(sites), d)
    ang = 2 * np.pi * np.arange(_RING) / _RING
    cs, sn = np.cos(ang), np.sin(ang)
    cs2, sn2 = np.cos(ang + np.pi / _RING), np.sin(ang + np.pi / _RING)
    P, D, S = [], [], []
    done = np.zeros(len(sites), bool)
    for idx in path_sites:
        if len(idx) < 2:
            continue
        x = sites[idx]
        seg = np.diff(x, axis=0)
        seg /= np.linalg.norm(seg, axis=1)[:, None]
        tang = np.zeros_like(x)
        tang[:-1] += seg
        tang[1:] += seg
        nt = np.linalg.norm(tang, axis=1)
        tang = np.where(nt[:, None] > 1e-9, tang / np.maximum(nt, 1e-300)[:, None],
                        np.r_[seg, seg[-1:]])
        # first frame vector: the coordinate axis least aligned with the path
        e = np.eye(3)[int(np.argmin(np.abs(tang[0])))]
        for i, s in enumerate(idx):
            t = tang[i]
            e = e - (e @ t) * t
            ne = np.linalg.norm(e)
            if ne < 1e-6:  # the path turned back on itself: restart the frame
                e = np.eye(3)[int(np.argmin(np.abs(t)))]
                e = e - (e @ t) * t
                ne = np.linalg.norm(e)
            e = e / ne
            if done[s]:  # a junction: its ring is the first path's
                continue
            done[s] = True
            f = np.cross(t, e)
            c, sg = (cs, sn) if i % 2 == 0 else (cs2, sn2)  # staggered rings
            P.append(sites[s] + dist[s] * (c[:, None] * e + sg[:, None] * f))
            D.append(np.full(_RING, dist[s]))
            S.append(np.full(_RING, s))
        for end, t in ((idx[0], -seg[0]), (idx[-1], seg[-1])):
            P.append(sites[end] + dist[end] * t[None])
            D.append([dist[end]])
            S.append([end])
    if not P:
        return np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64)
    P = np.vstack(P)
    D = np.concatenate(D)
    S = np.concatenate(S).astype(np.int64)
    # not closer to another well site than to its own
    d, _ = cKDTree(sites).query(P)
    keep = d >= 0.9 * D
    P, D, S = P[keep], D[keep], S[keep]
    # thin: no two protection sites closer than half their distance (first one wins)
    near = cKDTree(P).query_ball_point(P, 0.5 * D)
    gone = np.zeros(len(P), bool)
    for i, lst in enumerate(near):
        if not gone[i]:
            later = [j for j in lst if j > i]
            gone[later] = True
    return P[~gone], D[~gone], S[~gone]


def line_conflict_removal_3d(points: ArrayLike, well_sites: ArrayLike,
                             radii: ArrayLike) -> NDArray[np.float64]:
    """Background points outside every sphere ``(well_sites, radii)``.

    A background site closer to a well site than the distance to its neighbours along the
    path could take the face between two consecutive well cells; outside these spheres it
    cannot (a sphere of radius ``|a - b|`` around both ends of a well segment ``a b``
    contains the segment's diametral ball, MRST ``lineSufCond3D``'s criterion, with a
    margin that keeps the shared face from shrinking).

    Parameters
    ----------
    points : (n, 3) array_like of float [m]
        Background sites.
    well_sites : (m, 3) array_like of float [m]
        Sphere centres (:attr:`LineSites3D.sites`).
    radii : float or (m,) array_like of float [m]
        Sphere radii (:attr:`LineSites3D.spacing`), non-negative.

    Returns
    -------
    (k, 3) ndarray of float
        The kept points, in their original order.

    See Also
    --------
    line_sites_3d
    MRST ``lineSufCond3D``.

    Examples
    --------
    >>> line_conflict_removal_3d([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 0, 0.1]], 1.5).tolist()
    [[2.0, 0.0, 0.0]]
    """
    from ..geometry.polygons import as_points

    pts = as_points(points, "points", dim=3)
    return pts[~conflict_mask(pts, as_points(well_sites, "well_sites", dim=3), radii)]



#: the name before 0.2 (kept as an alias)
CellSites3D = LineSites3D
