"""2D grids of the fracture surfaces, conforming to the lines (hierarchy level 2).

See :mod:`pebigrid.hierarchy` for the method."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from .._deprecation import renamed
from .._options import positive
from ..errors import ConstraintConflictError, InvalidGeometryError
from ..grid.core import Grid
from .intersections import _CLEAR, _STRICT, _TOL, SurfaceIntersections3D
from .line_grid import LineGrid3D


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
    from ..optimize.distmesh import polygon_signed_distance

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
    from ..errors import ConvergenceWarning
    from ..optimize.distmesh import distmesh_2d, polygon_signed_distance

    from ..errors import InvalidGeometryError

    lo, hi = poly2.min(axis=0), poly2.max(axis=0)
    fd = polygon_signed_distance(poly2)
    # a fracture a cell or two across holds too few DistMesh points at ds: it takes a
    # finer background (halved, at most twice), as a graded grid would
    for halvings in range(_SMALL_SURFACE_HALVINGS + 1):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                res = distmesh_2d(fd, lambda p: np.ones(len(p)), ds / 2 ** halvings,
                                  np.r_[lo, hi], fixed_points=fixed if len(fixed) else None,
                                  seed=seed, max_iter=200)
            break
        except InvalidGeometryError as err:
            if "fit in the domain" not in str(err) or halvings == _SMALL_SURFACE_HALVINGS:
                raise
    return res.points[res.num_fixed:], bool(res.converged)


#: Times a fracture too small for DistMesh at the cell size gets its background halved.
_SMALL_SURFACE_HALVINGS = 2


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
    from ..voronoi.clipped_2d import clipped_pebi_2d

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


@renamed(ds="cell_size")
def surface_grid_3d(surfaces: Sequence[ArrayLike], grids_1d: Sequence[LineGrid3D],
                    intersections: SurfaceIntersections3D, cell_size: float, gamma: float, *,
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
    cell_size : float [m]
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
    (``num_background_sites_removed_near_other_surfaces``) and holds ``gamma``.  Lines
    meeting at a 0D point at 90 degrees are fine at the chapter's offsets; at angles below about
    ``2 atan(gamma / gamma_1)`` the pair sites of one line fall inside the circles of the
    other and the grid is refused.

    See Also
    --------
    line_grid_3d, volume_grid_3d, pebigrid.clipped_pebi_2d, pebigrid.distmesh_2d
    MRST ``surfaceGrid3D``.

    Examples
    --------
    >>> from pebigrid import line_grid_3d, surface_intersections_3d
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
    h = positive("cell_size", cell_size)
    g = positive("gamma", gamma)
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
            ci, bi, w, D = _near_balls(v, r2, b, gamma)
            bad[bi[D <= gamma * np.abs(w @ gj.normal)]] = True
        drops.append(np.flatnonzero(bad))
    return drops


def _near_balls(v, r2, b, reach):
    """Pairs (ball ``ci``, point ``bi``) of the balls ``(v, r2)`` (centres, squared
    radii) and the points ``b`` within ``sqrt(r2) + reach`` of a centre, with ``w = v -
    b`` and the power ``D = |w|^2 - r2`` of every pair."""
    hits = cKDTree(b).query_ball_point(v, np.sqrt(r2) + reach)
    ci = np.repeat(np.arange(len(v)), [len(x) for x in hits])
    bi = np.concatenate([np.asarray(x, np.int64) for x in hits]) if len(ci) else ci
    w = v[ci] - b[bi]
    return ci, bi, w, np.sum(w * w, axis=1) - r2[ci]


# ----------------------------------------------------------------------------- level 3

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
