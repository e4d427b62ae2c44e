"""3D Voronoi (PEBI) grids of convex polyhedral domains: :func:`mirrored_pebi_3d`, and the
conversion of a :class:`scipy.spatial.Voronoi` diagram to a Grid: :func:`voronoi_to_grid_3d`.

Data flow of :func:`mirrored_pebi_3d`
-------------------------------------
1. Validate the domain (:func:`~pebigrid.geometry.polyhedra.as_convex_polyhedron`: planes
   from the convex hull with coplanar facets merged, or the user's half-spaces) and the
   sites: a site outside the domain or on its boundary is an error, near-duplicates
   (``duplicate_tol``) are merged.  Everything below runs in a local frame centred on the
   domain, so map coordinates lose no digits; every tolerance is relative to the
   domain's bounding-box diagonal ``L``.
2. Mirror sites across the boundary planes.  A site's mirror across a plane makes that
   plane the bisector between them, so the Voronoi cell of a site among the sites and the
   mirrors is its cell clipped to the domain as soon as it lies inside the domain (for a
   convex domain a mirror is never closer to a point of the domain than the site it
   mirrors).  Only sites whose cell can reach a plane are mirrored across it (near the
   plane, and with a nonempty polygon of the plane closer to them than to their 16
   nearest neighbours, a numba kernel); every cell is then *checked*: a cell with a
   vertex outside the domain, or an unbounded cell, gets the missing mirrors and the
   diagram is recomputed (rare).  The result equals mirroring every site across every
   plane, as MRST's ``mirroredPebi3D`` does, at a fraction of the points.
3. One Delaunay tetrahedralisation (Qhull) of sites and mirrors.  Voronoi vertices are the
   circumcentres of the tetrahedra, computed from the coordinates, or, for the flat
   tetrahedra that Qhull's triangulation of cospherical sites produces (a cubic lattice),
   from Qhull's facet hyperplane.  Circumcentres of neighbouring tetrahedra closer than
   ``snap_tol · L`` are one node, so cospherical sites give one vertex, shared exactly.
4. The faces are walked topologically around every Delaunay edge (numba kernel), so their
   nodes are cyclically ordered whatever the conditioning; faces that collapse to fewer
   than three nodes (the zero-area faces between diagonal neighbours of a lattice) are
   dropped, so the coplanar pieces of one bisector always form one face per pair.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import chain

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from .._threads import query_workers
from ..errors import InternalError, InvalidGeometryError, OptionError
from ..geometry.graph import lowest_in_component
from ..geometry.polygons import as_points
from ..geometry.polyhedra import ConvexPolyhedron, as_convex_polyhedron
from ..grid.core import Csr, Grid, read_only

__all__ = ["mirrored_pebi_3d", "voronoi_to_grid_3d"]

#: Candidates for a mirror across a plane: sites closer to it than this many times the
#: distance to their ``_K``-th nearest neighbour (measured on random sites: those whose
#: cells touch a plane lie within 1.05 such distances); of those, only the sites whose
#: cell among their ``_K`` neighbours meets the plane are mirrored.  The check of every
#: cell catches any other.
_REACH = 2.0
_K = 16
#: Tetrahedra flatter than this (|det| over the cube of the longest edge from the first
#: vertex) take their circumcentre from Qhull's hyperplane instead of the coordinates.
_FLAT = 1e-9
#: ... and those below this get one step of iterative refinement.
_REFINE = 1e-3
_MAX_PASSES = 8
#: Largest round-off (relative to L) by which a Voronoi vertex may leave the domain.
_CLAMP = 1e-6


@dataclass
class Diagram:
    """Voronoi faces of the sites ``0 .. n-1`` (local frame).

    ``face_b >= n`` is the mirror ``face_b - n``, across plane ``mirror_plane[face_b - n]``
    of the domain; ``face_nodes`` index ``nodes``.
    """

    n: int
    nodes: NDArray[np.float64]
    face_a: NDArray[np.int64]
    face_b: NDArray[np.int64]
    face_ptr: NDArray[np.int64]
    face_nodes: NDArray[np.int64]
    mirror_site: NDArray[np.int64]
    mirror_plane: NDArray[np.int64]
    passes: int


# --------------------------------------------------------------------------- Delaunay
def _delaunay(points: NDArray[np.float64]):
    from scipy.spatial import Delaunay, QhullError

    try:
        return Delaunay(points)
    except (QhullError, ValueError) as exc:
        msg = str(exc).strip().splitlines()
        raise InternalError(f"Qhull failed: {msg[0] if msg else type(exc).__name__}") from None


def _circumcentres(tri, pts: NDArray[np.float64], tets: NDArray[np.int64]):
    """Circumcentres of the tetrahedra ``tets`` (local frame), and their shape quality
    ``|det| / (longest edge from the first vertex)^3``.

    Cramer's rule relative to the first vertex; flat tetrahedra (Qhull's triangulation of
    cospherical points) start from Qhull's facet hyperplane instead.  Ill-conditioned ones
    get one step of iterative refinement, which brings the centre back onto the bisector
    planes of its vertices (to round-off) even where its position along them is uncertain.
    """
    s = tri.simplices[tets]
    a = pts[s[:, 0]]
    u = pts[s[:, 1]] - a
    v = pts[s[:, 2]] - a
    w = pts[s[:, 3]] - a
    vw = np.cross(v, w)
    wu = np.cross(w, u)
    uv = np.cross(u, v)
    det = np.einsum("ij,ij->i", u, vw)
    uu = np.einsum("ij,ij->i", u, u)
    vv = np.einsum("ij,ij->i", v, v)
    ww = np.einsum("ij,ij->i", w, w)
    scale = np.maximum(np.maximum(uu, vv), ww) ** 1.5
    q = np.abs(det) / scale
    flat = ~(q > _FLAT)
    with np.errstate(divide="ignore", invalid="ignore"):
        y = (uu[:, None] * vw + vv[:, None] * wu + ww[:, None] * uv) / (2.0 * det[:, None])
        if flat.any():
            eq = tri.equations[tets[flat]]
            y[flat] = -eq[:, :3] / (2.0 * tri.paraboloid_scale * eq[:, 3:4]) - a[flat]
        ill = np.flatnonzero(q < _REFINE)
        if ill.size:
            # One refinement step by the pseudo-inverse of [u; v; w], directions of
            # negligible singular value left alone (there the position is undetermined).
            yi = y[ill]
            M = np.stack([u[ill], v[ill], w[ill]], axis=1)
            r = 0.5 * np.column_stack([uu[ill], vv[ill], ww[ill]]) - np.einsum("kij,kj->ki",
                                                                            M, yi)
            U, sv, Vt = np.linalg.svd(M)
            keep = sv > 1e-6 * sv[:, :1]
            inv = np.where(keep, 1.0 / np.where(keep, sv, 1.0), 0.0)
            dy = np.einsum("kji,kj,kj->ki", Vt, inv, np.einsum("kji,kj->ki", U, r))
            ok = np.isfinite(dy).all(axis=1) & np.isfinite(yi).all(axis=1)
            y[ill[ok]] += dy[ok]
    return a + y, q


def _merge_close(tri, tets: NDArray[np.int64], centres: NDArray[np.float64], r: float,
                 n: int) -> NDArray[np.int64]:
    """Node id of every circumcentre of the tetrahedra ``tets``: centres within ``r`` of
    each other (transitively) are one node, named by the lowest index of their group.

    Close centres of cospherical points belong to tetrahedra that tile one polytope, so
    pairs are looked for among face neighbours; and, by a k-d tree, among the tetrahedra
    that hold mirrors, which may be joined only through tetrahedra of mirrors alone (those
    are not in ``tets``).  A tetrahedron of sites alone never touches one of mirrors alone.
    """
    nt = tri.simplices.shape[0]
    pos = np.full(nt + 1, -1, np.int64)
    pos[tets] = np.arange(tets.size)
    j = pos[tri.neighbors[tets]].ravel()  # -1 (no neighbour) maps to pos[-1] = -1
    i = np.repeat(np.arange(tets.size), 4)
    keep = j > i
    i, j = i[keep], j[keep]
    d = centres[i] - centres[j]
    close = np.einsum("ij,ij->i", d, d) <= r * r
    pa, pb = [i[close]], [j[close]]
    mixed = np.flatnonzero((tri.simplices[tets] >= n).any(axis=1))
    if mixed.size > 1:
        pr = cKDTree(centres[mixed]).query_pairs(r, output_type="ndarray")
        pa.append(mixed[pr[:, 0]])
        pb.append(mixed[pr[:, 1]])
    a, b = np.concatenate(pa), np.concatenate(pb)
    if not a.size:
        return np.arange(tets.size, dtype=np.int64)
    return lowest_in_component(tets.size, a, b)


def _cluster_centres(simp: NDArray, pts: NDArray[np.float64], node_of: NDArray[np.int64],
                     centres: NDArray[np.float64]) -> NDArray[np.float64]:
    """Coordinates of every node: the circumcentre of its tetrahedron, or, for tetrahedra
    merged into one node, the centre of the sphere that fits all their points best (least
    squares), so that the node lies as close as it can to every bisector it is on."""
    out = centres.copy()
    grouped = np.flatnonzero(np.bincount(node_of, minlength=node_of.size)[node_of] > 1)
    if not grouped.size:
        return out
    comp = node_of[grouped]
    # the distinct points of every group
    npts = np.int64(len(pts))
    key = np.unique(np.repeat(comp.astype(np.int64), 4) * npts + simp[grouped].ravel())
    g, p = key // npts, key % npts
    first = np.r_[True, g[1:] != g[:-1]]
    start = np.flatnonzero(first)
    origin = pts[p[start]]
    gi = np.cumsum(first) - 1
    q = pts[p] - origin[gi]
    scale = np.sqrt(np.maximum(np.bincount(gi, weights=np.einsum("ij,ij->i", q, q)), 1e-300))
    q /= scale[gi, None]
    # rows [2 q, 1] . (y, c) = |q|^2, normal equations per group
    A = np.column_stack([2.0 * q, np.ones(len(q))])
    b = np.einsum("ij,ij->i", q, q)
    ng = start.size
    ata = np.zeros((ng, 4, 4))
    atb = np.zeros((ng, 4))
    for r_ in range(4):
        atb[:, r_] = np.bincount(gi, weights=A[:, r_] * b, minlength=ng)
        for c_ in range(r_, 4):
            ata[:, r_, c_] = ata[:, c_, r_] = np.bincount(gi, weights=A[:, r_] * A[:, c_],
                                                         minlength=ng)
    with np.errstate(all="ignore"):
        try:
            y = np.linalg.solve(ata, atb[:, :, None])[:, :3, 0]
        except np.linalg.LinAlgError:
            y = np.full((ng, 3), np.nan)
    y = origin + y * scale[:, None]
    ok = np.isfinite(y).all(axis=1)
    names = g[start]
    out[names[ok]] = y[ok]
    return out


def _mirror_planes_of(s: NDArray, n: int, mirror_plane: NDArray, num_planes: int):
    """(row, plane) pairs: rows of ``s`` (tetrahedra with a site ``< n``) that hold a mirror
    across ``plane``.

    Their circumcentres lie exactly on that plane once every cell is inside the domain: a
    vertex ``x`` of the cell of site ``i`` equidistant from ``i`` and the mirror ``j'`` of
    site ``j`` across plane ``P`` has ``|x - j'| = |x - i| <= |x - j|``, while every point
    of the domain has ``|x - j'| >= |x - j|`` with equality only on ``P``.
    """
    keys = []
    for j in range(4):
        m = np.flatnonzero(s[:, j] >= n)
        if m.size:
            keys.append(m.astype(np.int64) * num_planes + mirror_plane[s[m, j] - n])
    if not keys:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    key = np.unique(np.concatenate(keys))
    return key // num_planes, key % num_planes


def _snap_to_planes(x: NDArray[np.float64], rows: NDArray[np.int64], planes: NDArray[np.int64],
                    dom: ConvexPolyhedron) -> None:
    """Move ``x[rows]`` (in place) the least distance onto the planes ``planes`` (a point
    on several: onto their common line or corner)."""
    if not rows.size:
        return
    m = dom.num_planes
    key = np.unique(rows.astype(np.int64) * m + planes)
    rows, planes = key // m, key % m
    first = np.r_[True, rows[1:] != rows[:-1]]
    start = np.flatnonzero(first)
    cnt = np.diff(np.r_[start, rows.size])
    pos = np.arange(rows.size) - np.repeat(start, cnt)
    keep = pos < 3  # more than three planes through one point: the first three suffice
    r = rows[first]
    N = np.zeros((r.size, 3, 3))
    res = np.zeros((r.size, 3))
    g = np.repeat(np.arange(r.size), cnt)[keep]
    N[g, pos[keep]] = dom.normals[planes[keep]]
    res[g, pos[keep]] = np.einsum("ij,ij->i", x[rows[keep]], dom.normals[planes[keep]]) \
        - dom.local_offsets[planes[keep]]
    # least-norm move onto the planes: dx = -pinv(N) res (padding rows of N are zero)
    dx = -np.einsum("kij,kj->ki", np.linalg.pinv(N, rcond=1e-10), res)
    ok = np.isfinite(dx).all(axis=1)
    x[r[ok]] += dx[ok]


def _refine_at_mirrors(centres: NDArray[np.float64], quality: NDArray[np.float64], s: NDArray,
                       pts: NDArray[np.float64], n: int, mirror_site: NDArray,
                       mirror_plane: NDArray, dom: ConvexPolyhedron) -> None:
    """Recompute (in place) the circumcentres of tetrahedra ``s`` that hold mirrors.

    Such a centre (a vertex of a cell inside the domain) lies on the plane of every mirror
    it is equidistant from, and is equidistant from the mirrored sites themselves (see
    :func:`_mirror_planes_of`).  So it solves the bisector equations of the tetrahedron's
    *sites* (each mirror replaced by its site) together with those planes: a system that
    stays well conditioned when a site lies very near the boundary (where the site and its
    mirror nearly coincide).  Solved as a least-norm correction of the current estimate,
    which also settles the exactly degenerate cases (two sites and their two mirrors).
    Done where it matters: ill-shaped tetrahedra (``quality`` below ``_REFINE``) and those
    with a mirror closer to its site than 1% of the tetrahedron's size; elsewhere the
    circumcentre is accurate and only needs moving onto the planes (:func:`_snap_to_planes`).
    """
    has = (s >= n).any(axis=1)
    cand = np.flatnonzero(has & (quality >= _REFINE))
    near = np.zeros(cand.size, bool)
    if cand.size:
        S = s[cand]
        size2 = np.max(np.sum((pts[S[:, 1:]] - pts[S[:, :1]]) ** 2, axis=2), axis=1)
        for j in range(4):
            m = S[:, j] >= n
            k = S[m, j] - n
            gap2 = np.sum((pts[S[m, j]] - pts[mirror_site[k]]) ** 2, axis=1)
            near[m] |= gap2 < 1e-4 * size2[m]
    rows = np.union1d(np.flatnonzero(has & (quality < _REFINE)), cand[near])
    if not rows.size:
        return
    S = s[rows]
    mirror = S >= n
    k = np.where(mirror, S - n, 0)
    orig = np.where(mirror, mirror_site[k], S)
    plane = np.where(mirror, mirror_plane[k], -1)
    base = pts[orig[:, 0]]
    x0 = centres[rows] - base
    A = np.zeros((rows.size, 7, 3))
    b = np.zeros((rows.size, 7))
    for j in range(1, 4):
        u = pts[orig[:, j]] - base
        nu = np.linalg.norm(u, axis=1)
        ok = nu > 0
        A[ok, j - 1] = u[ok] / nu[ok, None]          # (u / |u|) . x' = |u| / 2
        b[ok, j - 1] = 0.5 * nu[ok]
    for j in range(4):
        m = mirror[:, j]
        A[m, 3 + j] = dom.normals[plane[m, j]]
        b[m, 3 + j] = dom.local_offsets[plane[m, j]] - np.einsum(
            "ij,ij->i", base[m], dom.normals[plane[m, j]])
    res = b - np.einsum("kij,kj->ki", A, x0)
    dx = np.einsum("kij,kj->ki", np.linalg.pinv(A, rcond=1e-8), res)
    ok = np.isfinite(dx).all(axis=1)
    centres[rows[ok]] += dx[ok]


def mirrored_diagram(pts: NDArray[np.float64], dom: ConvexPolyhedron, r_snap: float,
                      tol_out: float) -> Diagram:
    """Voronoi faces of the sites ``pts`` (local frame) clipped to ``dom`` by mirroring."""
    from . import _kernels_3d as K

    n = len(pts)
    normals = dom.normals
    dist = dom.local_offsets[None, :] - pts @ normals.T  # (n, m), > 0 inside
    if n > _K + 1:
        dk, knn = cKDTree(pts).query(pts, k=_K + 1, workers=query_workers(len(pts)))
        need = dist < (_REACH * dk[:, -1])[:, None]
        # of those, only the sites whose cell among their neighbours meets the plane
        ci, cp = np.nonzero(need)
        ok = K.cells_reach_planes(
            np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1]),
            np.ascontiguousarray(pts[:, 2]), np.ascontiguousarray(knn[:, 1:], dtype=np.int64),
            ci.astype(np.int64), cp.astype(np.int64), np.ascontiguousarray(normals[:, 0]),
            np.ascontiguousarray(normals[:, 1]), np.ascontiguousarray(normals[:, 2]),
            np.ascontiguousarray(dom.local_offsets), 2.0 * dom.diameter,
            1e-9 * dom.diameter)
        need[ci[~ok], cp[~ok]] = False
    else:
        need = np.ones_like(dist, dtype=bool)
    for passes in range(1, _MAX_PASSES + 1):
        mi, mp = np.nonzero(need)
        mirrors = pts[mi] + (2.0 * dist[mi, mp])[:, None] * normals[mp]
        P = np.vstack([pts, mirrors])
        tri = _delaunay(P)
        simp = tri.simplices
        cop = tri.coplanar
        if cop.size and np.any(cop[:, 0] < n):
            k = int(cop[cop[:, 0] < n][0, 0])
            j = int(simp[cop[cop[:, 0] == k][0, 1]].ravel()[0])
            raise InternalError(f"site {k} coincides with point {j} to within Qhull's "
                                "precision")
        tets = np.flatnonzero((simp < n).any(axis=1))
        centres, quality = _circumcentres(tri, P, tets)
        # Check every cell: a vertex outside the domain or an unbounded cell needs mirrors.
        excess = centres @ normals.T - dom.local_offsets  # (nt', m)
        bt, bp = np.nonzero(excess > tol_out)
        add = np.zeros_like(need)
        if bt.size:
            s = simp[tets[bt]]
            rows = np.repeat(np.arange(bt.size), 4)
            v = s.ravel()
            o = v < n
            add[v[o], bp[rows[o]]] = True
        hull_pts = np.unique(tri.convex_hull.ravel())
        hull_sites = hull_pts[hull_pts < n]
        add[hull_sites] = True
        add &= ~need
        if not add.any():
            if hull_sites.size:
                raise InternalError("mirroring every site across every plane left an "
                                    "unbounded cell")
            if bt.size:
                # Every site of these tetrahedra has its mirror across the plane, so the
                # vertex lies on the domain's side in exact arithmetic: round-off of an
                # ill-conditioned vertex (sites very near the boundary).  Clamp it.
                worst = float(excess[bt, bp].max())
                if worst > _CLAMP * dom.diameter:
                    raise InternalError(f"a Voronoi vertex lies {worst:.3g} outside the "
                                        "domain although every mirror is present")
                _snap_to_planes(centres, bt, bp, dom)
            break
        need |= add
    else:
        raise InternalError("mirror sites did not converge")
    # every centre equidistant from a site and a mirror lies on the mirror's plane
    _refine_at_mirrors(centres, quality, simp[tets], P, n, mi, mp, dom)
    on_rows, on_planes = _mirror_planes_of(simp[tets], n, mp, dom.num_planes)
    node_of = _merge_close(tri, tets, centres, r_snap, n)
    tet_node = np.full(simp.shape[0], -1, np.int64)
    tet_node[tets] = node_of
    simp64 = np.ascontiguousarray(simp, dtype=np.int64)
    vt_ptr, vt_idx = K.site_tets(simp64, n)
    fa, fb, fptr, fnodes, status = K.voronoi_faces(
        simp64, np.ascontiguousarray(P[:, 0]), np.ascontiguousarray(P[:, 1]),
        np.ascontiguousarray(P[:, 2]), n, vt_ptr, vt_idx, tet_node)
    if np.any(status != K.STATUS_OK):
        raise InternalError(f"the tetrahedra around an edge of site "
                            f"{int(np.flatnonzero(status)[0])} do not close")
    used = np.zeros(tets.size, bool)
    used[fnodes] = True
    new = np.cumsum(used) - 1
    coords = _cluster_centres(simp[tets], P, node_of, centres)
    # merged nodes: back onto every plane one of their tetrahedra is on
    _snap_to_planes(coords, node_of[on_rows], on_planes, dom)
    return Diagram(n=n, nodes=coords[used], face_a=fa, face_b=fb, face_ptr=fptr,
                    face_nodes=new[fnodes], mirror_site=mi, mirror_plane=mp, passes=passes)


# --------------------------------------------------------------------------- assembly
def _cell_faces(face_a, face_b, n):
    """cell_faces CSR (faces of each cell in increasing order) of faces between ``face_a``
    and ``face_b`` (``face_b`` -1 or ``>= n`` outside)."""
    inner = (face_b >= 0) & (face_b < n)
    f = np.arange(face_a.size)
    cells = np.concatenate([face_a, face_b[inner]])
    faces = np.concatenate([f, f[inner]])
    order = np.lexsort((faces, cells))
    counts = np.bincount(cells, minlength=n)
    return Csr(np.concatenate([[0], np.cumsum(counts)]), faces[order])


def diagram_grid(diag: Diagram, dom: ConvexPolyhedron, sites_user, site_index, info) -> Grid:
    n = diag.n
    fa, fb = diag.face_a, diag.face_b
    inner = fb < n
    neighbors = np.column_stack([fa, np.where(inner, fb, -1)])
    mirror = np.where(inner, 0, fb - n)
    if diag.mirror_site.size:
        bseg = np.where(inner, -1, dom.plane_index[diag.mirror_plane[mirror]])
        foreign = (~inner) & (diag.mirror_site[mirror] != fa)
    else:  # no mirror, no boundary face
        bseg = np.full(fa.size, -1, np.int64)
        foreign = np.zeros(fa.size, bool)
    info = dict(info, num_mirror_sites=int(diag.mirror_site.size),
                num_delaunay_passes=diag.passes, num_foreign_mirror_faces=int(foreign.sum()))
    nodes = diag.nodes + dom.centre
    cf = _cell_faces(fa, fb, n)
    read_only(nodes, neighbors, bseg)
    return Grid(nodes=nodes, face_nodes=Csr(diag.face_ptr, diag.face_nodes), cell_faces=cf,
                neighbors=neighbors, sites=sites_user, boundary_segment=bseg,
                site_index=site_index, kind="mirroredPebi3D", _info=info)


def _check_tol(name: str, val: float) -> float:
    try:
        val = float(val)
    except (TypeError, ValueError):
        raise OptionError(f"{name} must be a number, got {val!r}") from None
    if not (np.isfinite(val) and 0 <= val < 1e-3):
        raise OptionError(f"{name} must lie in [0, 1e-3), got {val!r}")
    return val


def sites_inside(dom: ConvexPolyhedron, xyz: NDArray[np.float64], pts: NDArray[np.float64],
                  margin: float, what: str = "site") -> None:
    """Raise unless every point lies inside the domain, farther than ``margin`` from its
    boundary."""
    if not len(pts):
        return
    sd = dom.signed_distances(pts)
    worst = sd.max(axis=1)
    bad = np.flatnonzero(~(worst < -margin))
    if bad.size:
        k = int(bad[np.argmax(worst[bad])])
        j = int(np.argmax(sd[k]))
        where = "outside the domain" if worst[k] > margin else "on the domain's boundary"
        raise InvalidGeometryError(
            f"{bad.size} {what}(s) lie {where} or within {margin:.3g} of its boundary; "
            f"{what} {k} at {tuple(float(v) for v in xyz[k])} is {worst[k]:.6g} beyond "
            f"boundary plane {int(dom.plane_index[j])} (normal "
            f"{tuple(round(float(v), 6) for v in dom.normals[j])}, offset "
            f"{float(dom.offsets[j]):.9g}); mirrored grids need every site strictly inside")


def _merge_duplicates(pts: NDArray[np.float64], r: float):
    """Indices of the sites kept: the first of every cluster closer than ``r``."""
    if r <= 0 or len(pts) < 2:
        return np.arange(len(pts))
    pairs = cKDTree(pts).query_pairs(r, output_type="ndarray")
    if not pairs.size:
        return np.arange(len(pts))
    comp = lowest_in_component(len(pts), pairs[:, 0], pairs[:, 1])
    return np.flatnonzero(comp == np.arange(len(pts)))


def mirrored_pebi_3d(sites: ArrayLike, boundary, *, duplicate_tol: float = 1e-9,
                     snap_tol: float = 1e-11) -> Grid:
    """Voronoi (PEBI) grid of ``sites`` clipped to a convex polyhedron, by mirror sites.

    Parameters
    ----------
    sites : (n, 3) array_like of float [m]
        Generating points inside the domain, farther than ``duplicate_tol · L`` from its
        boundary, in any coordinates (map coordinates need no rescaling).
    boundary : (k, 3) array_like of float [m], or tuple ((m, 3), (m,)) of array_like
        The vertices of a convex polyhedron (any order), or half-spaces
        ``(normals, offsets)``: the domain is ``normals[j] . x <= offsets[j]`` for all ``j``.
    duplicate_tol : float, default 1e-9
        Sites closer than ``duplicate_tol · L`` (``L`` the diagonal of the domain's
        bounding box) are duplicates: the one listed first is kept, the others generate no
        cell (:attr:`Grid.site_index` tells which site made each cell).
    snap_tol : float, default 1e-11
        Voronoi vertices closer than ``snap_tol · L`` (cospherical sites, such as a
        Cartesian lattice, or a boundary plane through a Voronoi vertex) are one node;
        faces that shrink to nothing are removed, so a lattice gives cubes with six faces.

    Returns
    -------
    Grid
        One cell per kept site, in the order of the input; ``kind="mirroredPebi3D"``.
        Faces are planar polygons with nodes ordered counter-clockwise about the normal,
        which points from ``neighbors[:, 0]`` to ``neighbors[:, 1]`` (out of the domain on
        boundary faces, whose ``neighbors[:, 1]`` is -1).  ``boundary_segment`` is the
        boundary plane a boundary face lies on (numbering in
        :mod:`pebigrid.geometry.polyhedra`; ``G.info["boundary_planes"]`` lists them as
        rows ``[nx, ny, nz, offset]``, ``n . x = offset``).  ``G.info`` also records the
        tolerances, merged sites and mirror sites used.

    Raises
    ------
    InvalidGeometryError
        Malformed sites or boundary (NaN, wrong shape, fewer than 4 non-coplanar
        vertices, a non-convex vertex set, empty or unbounded half-spaces), a site outside
        the domain or within ``duplicate_tol · L`` of its boundary, or a tolerance out of
        range.

    Notes
    -----
    Exactly cospherical sites (a lattice, also one rounded by map coordinates) give one
    node per Voronoi vertex.  Sites that are cospherical only to within about
    ``1e-11 .. 1e-7 · L`` (a lattice deliberately perturbed by that much) give sliver
    faces whose normals are dominated by round-off, which
    :func:`pebigrid.testing.assert_valid_grid` reports; the grid is still closed and
    conforming.

    See Also
    --------
    voronoi_to_grid_3d : the grid of scipy's Voronoi diagram of arbitrary points.
    MRST ``mirroredPebi3D``: the same construction; here only the sites near a plane are
        mirrored (the rest cannot change a cell; every cell is checked), Voronoi vertices
        of cospherical sites are merged and coplanar facets form one face.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> cube = [[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)]
    >>> G = mirrored_pebi_3d(rng.random((30, 3)), cube)
    >>> G.num_cells, bool(np.isclose(G.geometry.cell_volumes.sum(), 1.0))
    (30, True)
    >>> sorted(set(G.boundary_segment[G.boundary_faces].tolist()))
    [0, 1, 2, 3, 4, 5]
    """
    dom = as_convex_polyhedron(boundary)
    xyz = as_points(sites, dim=3)
    duplicate_tol = _check_tol("duplicate_tol", duplicate_tol)
    snap_tol = _check_tol("snap_tol", snap_tol)
    if xyz.shape[0] == 0:
        raise InvalidGeometryError("no sites given")
    L = dom.diameter
    pts = xyz - dom.centre
    sites_inside(dom, xyz, pts, duplicate_tol * L)
    kept = _merge_duplicates(pts, duplicate_tol * L)
    # below 64 ulp of the coordinates two nodes cannot be told apart in map coordinates
    ulp = 64.0 * np.finfo(float).eps * float(np.abs(dom.vertices).max())
    r_snap = max(snap_tol * L, ulp)
    tol_out = max(1e-10 * L, 4 * ulp)
    try:
        diag = mirrored_diagram(pts[kept], dom, r_snap, tol_out)
    except InternalError as exc:
        raise InvalidGeometryError(f"mirrored_pebi_3d: {exc}") from None
    info = dict(duplicate_tol=duplicate_tol, snap_tol=snap_tol, length_scale=L,
                num_sites_input=len(xyz), num_duplicate_sites=int(len(xyz) - kept.size),
                boundary_planes=dom.planes(), domain_volume=dom.volume)
    sites_user = xyz[kept]
    read_only(sites_user, kept)
    return diagram_grid(diag, dom, sites_user, kept, info)


# --------------------------------------------------------------------------- scipy Voronoi
def _flatten(lists, count: int):
    lengths = np.fromiter(map(len, lists), dtype=np.int64, count=count)
    flat = np.fromiter(chain.from_iterable(lists), dtype=np.int64, count=int(lengths.sum()))
    return lengths, flat


def _rows_of(ptr: NDArray[np.int64], rows: NDArray[np.int64]) -> NDArray[np.int64]:
    counts = np.diff(ptr)[rows]
    starts = np.repeat(ptr[rows], counts)
    return starts + np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)


def _prev_in_rows(ptr: NDArray[np.int64]) -> NDArray[np.int64]:
    prev = np.arange(ptr[-1]) - 1
    nonempty = np.diff(ptr) > 0
    prev[ptr[:-1][nonempty]] = ptr[1:][nonempty] - 1
    return prev


def _row_sum(values: NDArray, rows: NDArray, num: int) -> NDArray:
    return np.column_stack([np.bincount(rows, weights=values[:, k], minlength=num)
                            for k in range(values.shape[1])])


def voronoi_to_grid_3d(vor, num_sites: int | None = None, *, snap_tol: float = 1e-12) -> Grid:
    """Grid of the bounded cells of a 3D :class:`scipy.spatial.Voronoi` diagram.

    Parameters
    ----------
    vor : scipy.spatial.Voronoi
        A 3D diagram (any object with ``points``, ``vertices``, ``ridge_points`` and
        ``ridge_vertices`` as scipy's).  Qhull computes it in the coordinates it was
        given: subtract a centre first when they are map coordinates.
    num_sites : int, optional
        Only the first ``num_sites`` input points get cells (the rest, e.g. mirror or
        padding points, only shape them); default all.
    snap_tol : float, default 1e-12
        Voronoi vertices closer than ``snap_tol · L`` (``L`` the diagonal of the bounding
        box of the kept cells' vertices) along a Voronoi edge are one node; faces that
        shrink to fewer than three nodes are dropped.

    Returns
    -------
    Grid
        One cell for every bounded Voronoi region among the first ``num_sites`` points, in
        the order of the points (``G.site_index``); unbounded regions get none.  Ridges
        between two cells are interior faces; ridges between a cell and any other point
        are boundary faces (``neighbors[:, 1] = -1``, normal out of the cell).  Ridges of
        one pair of points that Qhull splits (cospherical points) become one face.  Nodes
        keep Qhull's coordinates; ``boundary_segment`` is -1.  ``kind="voronoi3D"``.

    Raises
    ------
    InvalidGeometryError
        ``vor`` is not a 3D diagram, ``num_sites`` is out of range, or no region is
        bounded.

    See Also
    --------
    mirrored_pebi_3d : the clipped grid of a convex domain.
    MRST ``voronoi2mrstGrid3D``.

    Examples
    --------
    >>> import numpy as np
    >>> from scipy.spatial import Voronoi
    >>> g = (np.arange(4) + 0.5) / 4
    >>> pts = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    >>> G = voronoi_to_grid_3d(Voronoi(pts))        # the 2 x 2 x 2 inner cells
    >>> G.num_cells, G.cell_faces.counts.tolist(), round(float(G.geometry.cell_volumes.sum()), 12)
    (8, [6, 6, 6, 6, 6, 6, 6, 6], 0.125)
    """
    try:
        P = np.asarray(vor.points, dtype=np.float64)
        V = np.asarray(vor.vertices, dtype=np.float64)
        rp = np.asarray(vor.ridge_points, dtype=np.int64).reshape(-1, 2)
        rv = vor.ridge_vertices
    except AttributeError as exc:
        raise InvalidGeometryError(f"vor must be a scipy.spatial.Voronoi diagram: {exc}") \
            from None
    if P.ndim != 2 or P.shape[1] != 3:
        raise InvalidGeometryError(f"voronoi_to_grid_3d needs a 3D diagram, got points of "
                                   f"shape {P.shape}")
    N = len(P)
    ns = N if num_sites is None else num_sites
    if isinstance(ns, bool) or not isinstance(ns, (int, np.integer)) or not 0 < ns <= N:
        raise OptionError(f"num_sites must be an integer in [1, {N}], got "
                                   f"{num_sites!r}")
    snap_tol = _check_tol("snap_tol", snap_tol)
    nr = rp.shape[0]
    lengths, flat = _flatten(rv, nr)
    rptr = np.concatenate([[0], np.cumsum(lengths)])
    ridge_of = np.repeat(np.arange(nr), lengths)
    unbounded_ridge = np.bincount(ridge_of[flat < 0], minlength=nr) > 0
    unbounded = np.bincount(rp[unbounded_ridge].ravel(), minlength=N) > 0
    has_ridge = np.bincount(rp.ravel(), minlength=N) > 0
    keep = (np.arange(N) < ns) & ~unbounded & has_ridge
    if not keep.any():
        raise InvalidGeometryError("no bounded Voronoi region among the first "
                                   f"{ns} points")
    ridges = np.flatnonzero(keep[rp].any(axis=1))
    ent = _rows_of(rptr, ridges)
    lptr = np.concatenate([[0], np.cumsum(lengths[ridges])])
    verts = flat[ent]
    used_v = np.unique(verts)
    lo, hi = V[used_v].min(axis=0), V[used_v].max(axis=0)
    c0 = 0.5 * (lo + hi)
    L = float(np.linalg.norm(hi - lo))
    r = snap_tol * L
    # Merge vertices closer than r along the ridges' edges.
    prev = _prev_in_rows(lptr)
    d2 = np.sum((V[verts] - V[verts[prev]]) ** 2, axis=1)
    close = d2 <= r * r
    rep = lowest_in_component(len(V), verts[close], verts[prev][close]) if close.any() \
        else np.arange(len(V))
    # One group of ridges per pair of points, the kept point first.
    a, b = rp[ridges, 0], rp[ridges, 1]
    swap = ~keep[a] | (keep[b] & (b < a))
    a, b = np.where(swap, b, a), np.where(swap, a, b)
    key = a * N + b
    order = np.argsort(key, kind="stable")
    key_s = key[order]
    first = np.r_[True, key_s[1:] != key_s[:-1]]
    group_of_sorted = np.cumsum(first) - 1
    group = np.empty(ridges.size, np.int64)
    group[order] = group_of_sorted
    ng = int(first.sum())
    ga = np.empty(ng, np.int64)
    gb = np.empty(ng, np.int64)
    ga[group_of_sorted] = a[order]
    gb[group_of_sorted] = b[order]
    multi = np.bincount(group, minlength=ng) > 1
    node = rep[verts]
    row = np.repeat(np.arange(ridges.size), lengths[ridges])
    # single ridges keep Qhull's cyclic order, without consecutive repeats
    single_ent = ~multi[group[row]]
    drop = single_ent & (node == node[prev])
    # split facets: the union of their vertices, ordered by angle below
    multi_ent = ~single_ent
    mk = np.unique(np.column_stack([group[row[multi_ent]], node[multi_ent]]), axis=0)
    ent_group = np.concatenate([group[row[single_ent & ~drop]], mk[:, 0]])
    ent_node = np.concatenate([node[single_ent & ~drop], mk[:, 1]])
    ent_sort = np.argsort(ent_group, kind="stable")  # single rows keep their order
    ent_group, ent_node = ent_group[ent_sort], ent_node[ent_sort]
    counts = np.bincount(ent_group, minlength=ng)
    fptr = np.concatenate([[0], np.cumsum(counts)])
    x = V[ent_node] - c0
    centre = _row_sum(x, ent_group, ng) / np.maximum(counts, 1)[:, None]
    u = P[gb] - P[ga]
    u /= np.linalg.norm(u, axis=1)[:, None]
    if multi.any():
        # order the merged faces' nodes by angle about u around their centre
        e = np.flatnonzero(multi[ent_group])
        g = ent_group[e]
        rel = x[e] - centre[g]
        start = fptr[:-1][g]
        e1 = x[start] - centre[g]
        e1 -= np.einsum("ij,ij->i", e1, u[g])[:, None] * u[g]
        e1 /= np.linalg.norm(e1, axis=1)[:, None]
        e2 = np.cross(u[g], e1)
        ang = np.arctan2(np.einsum("ij,ij->i", rel, e2), np.einsum("ij,ij->i", rel, e1))
        o = np.lexsort((ang, g))
        ent_node[e] = ent_node[e[o]]
        x[e] = x[e[o]]
    # orientation: counter-clockwise about u = p_b - p_a
    nxt = np.arange(fptr[-1]) + 1
    nonempty = counts > 0
    nxt[fptr[1:][nonempty] - 1] = fptr[:-1][nonempty]
    cr = np.cross(x - centre[ent_group], x[nxt] - centre[ent_group])
    area_vec = 0.5 * _row_sum(cr, ent_group, ng)
    flip = np.einsum("ij,ij->i", area_vec, u) < 0
    if flip.any():
        fe = np.flatnonzero(flip[ent_group])
        g = ent_group[fe]
        within = fe - fptr[g]
        ent_node[fe] = ent_node[fptr[g] + counts[g] - 1 - within]
    # faces with fewer than three distinct nodes are degenerate
    good = counts >= 3
    if not good.all():
        sel = good[ent_group]
        ent_node, ent_group = ent_node[sel], ent_group[sel]
        newg = np.cumsum(good) - 1
        ent_group = newg[ent_group]
        ga, gb, counts = ga[good], gb[good], counts[good]
        fptr = np.concatenate([[0], np.cumsum(counts)])
    cell_id = np.where(keep, np.cumsum(keep) - 1, -1)
    fa = cell_id[ga]
    fb = cell_id[gb]
    used = np.zeros(len(V), bool)
    used[ent_node] = True
    new = np.cumsum(used) - 1
    nodes = V[used]
    site_index = np.flatnonzero(keep)
    nc = site_index.size
    cf = _cell_faces(fa, np.where(fb >= 0, fb, -1), nc)
    neighbors = np.column_stack([fa, fb])
    info = dict(snap_tol=snap_tol, length_scale=L, num_points=N, num_sites=int(ns),
                num_unbounded=int(np.sum(unbounded[:ns])),
                num_split_ridges=int(np.sum(np.bincount(group, minlength=ng)[multi])))
    return Grid(nodes=nodes, face_nodes=Csr(fptr, new[ent_node]), cell_faces=cf,
                neighbors=neighbors, sites=P[site_index], site_index=site_index,
                kind="voronoi3D", _info=info)
