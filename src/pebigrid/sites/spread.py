"""Moving face-constraint sites off near-cocircular configurations (no very short faces).

A site of a face constraint is an intersection of two neighbouring vertex circles of its
1D tessellation.  Every site on a vertex circle is at the same distance (the radius) from
the vertex, which is why the vertex is a grid node and the 1D cell a grid face -- for any
radii, as long as no other site falls inside a circle.  The radii are therefore a free
parameter of conformity.  Where sites of *different* constraints (or of one constraint
bending back) come together, four of them may be nearly, but not exactly, cocircular: the
Voronoi diagram then has a face a tiny fraction of the cell size long, which wrecks
time steps and matrix conditioning in a simulator.  Changing the radius of one vertex
circle by a few percent moves its four sites along the circles of their neighbours and
turns the near-degeneracy into a clear one (a face of normal length) -- without moving
any vertex, so the traced constraint is unchanged.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import QhullError, cKDTree

from ..errors import InvalidGeometryError
from ..geometry.triangulation import MovingDelaunay as _Triangulation
from ..geometry.triangulation import centred_delaunay

#: Voronoi edges shorter than this (relative) are round-off splits of one exact vertex
_DEGENERATE = 1e-6

__all__ = ["circle_sites", "dual_edge_lengths", "on_common_circle", "spread_near_cocircular"]


def circle_sites(V: NDArray, R: NDArray, S: NDArray):
    """The two intersections of the circles at the ends of every segment.

    Returns ``left, right, ok``: the intersection points left and right of each segment
    ``S`` (seen from ``V[S[:, 0]]`` to ``V[S[:, 1]]``) and whether the circles intersect
    at a clear angle.
    """
    p, q = V[S[:, 0]], V[S[:, 1]]
    Rp, Rq = R[S[:, 0]], R[S[:, 1]]
    d = np.linalg.norm(q - p, axis=1)
    t = (q - p) / d[:, None]
    nrm = np.column_stack([-t[:, 1], t[:, 0]])
    a = (Rp ** 2 - Rq ** 2 + d ** 2) / (2 * d)
    b2 = Rp ** 2 - a ** 2
    ok = b2 > (1e-6 * Rp) ** 2
    b = np.sqrt(np.maximum(b2, 0))
    left = p + a[:, None] * t + b[:, None] * nrm
    right = p + a[:, None] * t - b[:, None] * nrm
    return left, right, ok


def _circumcentres(points, simplices):
    P = points[simplices]
    o = P[:, 0]
    u, v = P[:, 1] - o, P[:, 2] - o
    den = 2.0 * (u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])
    uu, vv = (u * u).sum(1), (v * v).sum(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        cx = (v[:, 1] * uu - u[:, 1] * vv) / den
        cy = (u[:, 0] * vv - v[:, 0] * uu) / den
    return o + np.column_stack([cx, cy])


def _interior_edges(points, near=None):
    """Delaunay of ``points`` and its edges between two triangles: ``simplices, t, n, a,
    b, c, d`` (triangles ``t`` = (a, b, c) and ``n`` = (b, a, d)); None if flat.

    ``near = (centres, radii)`` triangulates only the points within ``radii`` of the
    ``centres`` and keeps the edges of triangles whose circumcircle lies inside one of
    those balls: every point of ``points`` in such a circle is among the triangulated
    ones, so those triangles (and edges) are the triangles of the Delaunay of all
    ``points`` -- the cheap update of the neighbourhood of a few changed points.
    """
    idx = None
    if near is not None:
        centres, radii = near
        if len(centres) == 0:
            return None
        hits = cKDTree(points).query_ball_point(centres, radii)
        idx = np.unique(np.concatenate([np.asarray(x, np.int64) for x in hits]))
        if len(idx) == len(points):
            idx = None
        else:
            points = points[idx]
    if len(points) < 4:
        return None
    try:
        tri = centred_delaunay(points)
    except QhullError:  # collinear: no bounded Voronoi edge
        return None
    return _edges_of(points, tri.simplices, tri.neighbors, idx, near)


def _edges_of(points, simp, neighbors, idx=None, near=None):
    """:func:`_interior_edges` of a given triangulation (``neighbors[t, k]`` across the
    edge opposite ``simp[t, k]``)."""
    t, j = np.nonzero(neighbors >= 0)
    n = neighbors[t, j]
    keep = t < n
    if idx is not None:
        centres, radii = near
        cc = _circumcentres(points, simp)
        rho = np.linalg.norm(cc - points[simp[:, 0]], axis=1)
        inner = np.isfinite(rho)           # (flat triangles: no circumcentre)
        dist, which = cKDTree(centres).query(cc[inner])
        inner[inner] = dist + rho[inner] < radii[np.minimum(which, len(radii) - 1)]
        keep &= inner[t] & inner[n]
    t, j, n = t[keep], j[keep], n[keep]
    a = simp[t, (j + 1) % 3]
    b = simp[t, (j + 2) % 3]
    c = simp[t, j]
    # the vertex of triangle n opposite the shared edge
    d = simp[n, np.argmax((neighbors[n] == t[:, None]), axis=1)]
    if idx is not None:
        simp, a, b, c, d = idx[simp], idx[a], idx[b], idx[c], idx[d]
    return simp, t, n, a, b, c, d


def dual_edge_lengths(points: NDArray, near=None):
    """Delaunay edges ``(a, b)`` of ``points``, the opposite vertices ``c, d`` of their
    two triangles, and the length of their Voronoi edge.

    Only edges between two triangles are returned (hull edges have unbounded Voronoi
    edges).  Exactly cocircular quadruples give lengths at round-off.  ``near =
    (centres, radii)``: only the edges certainly in the Delaunay of all ``points`` whose
    triangles' circumcircles lie within those balls (a local update).
    """
    topo = _interior_edges(points, near)
    if topo is None:
        empty = np.zeros(0, np.int64)
        return empty, empty, empty, empty, np.zeros(0)
    simp, t, n, a, b, c, d = topo
    cc = _circumcentres(points, simp)
    L = np.linalg.norm(cc[t] - cc[n], axis=1)
    L[~np.isfinite(L)] = np.inf
    return a, b, c, d, L


class _Local:
    """The Delaunay edges near one bad edge, with the triangulation (of the round's start)
    kept fixed while trial moves are scored: a small move changes the circumcentres
    continuously, and where it flips an edge the two circumcentres pass through each
    other, so ``|cc_t - cc_n|`` still measures the Voronoi edge of the flipped pair.

    Works on the local sites ``vert`` only (``P = X[vert]``)."""

    def __init__(self, topo, edges, local_size, short):
        simp, t, n, a, b = topo[:5]
        tris, inv = np.unique(np.r_[t[edges], n[edges]], return_inverse=True)
        self.ok = edges.size > 0
        self.vert, local = np.unique(simp[tris], return_inverse=True)
        self.simp = local.reshape(-1, 3)
        self.t, self.n = inv[:edges.size], inv[edges.size:]
        self.a = np.searchsorted(self.vert, a[edges])
        self.b = np.searchsorted(self.vert, b[edges])
        self.size = np.minimum(local_size[a[edges]], local_size[b[edges]])
        self.short = short

    def moved(self, P, idx, pts):
        """``P`` with the sites ``idx`` (global) at ``pts``."""
        Q = P.copy()
        at = np.searchsorted(self.vert, idx)
        hit = (at < len(self.vert)) & (self.vert[np.minimum(at, len(self.vert) - 1)] == idx)
        Q[at[hit]] = pts[hit]
        return Q

    def badness_batch(self, Ps):
        """:meth:`badness` of every row of ``Ps`` (``(m, len(vert), 2)``)."""
        if not self.ok:
            return np.zeros(len(Ps))
        T = Ps[:, self.simp]                                   # (m, nt, 3, 2)
        o = T[:, :, 0]
        u, v = T[:, :, 1] - o, T[:, :, 2] - o
        den = 2.0 * (u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0])
        uu, vv = (u * u).sum(-1), (v * v).sum(-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            cx = (v[..., 1] * uu - u[..., 1] * vv) / den
            cy = (u[..., 0] * vv - v[..., 0] * uu) / den
        cc = o + np.stack([cx, cy], axis=-1)
        L = np.linalg.norm(cc[:, self.t] - cc[:, self.n], axis=-1)
        scale = np.maximum(self.size, np.linalg.norm(Ps[:, self.a] - Ps[:, self.b], axis=-1))
        r = L / scale
        bad = (r > _DEGENERATE) & (r < self.short)
        with np.errstate(divide="ignore"):
            return np.where(bad, np.log(self.short / np.where(bad, r, 1.0)), 0.0).sum(axis=1)

    def badness(self, P):
        """Sum over the Voronoi edges shorter than ``short`` length scales (exact
        degeneracies aside) of ``log(short / length)``."""
        if not self.ok:
            return 0.0
        cc = _circumcentres(P, self.simp)
        L = np.linalg.norm(cc[self.t] - cc[self.n], axis=1)
        scale = np.maximum(self.size, np.linalg.norm(P[self.a] - P[self.b], axis=1))
        r = L / scale
        bad = (r > _DEGENERATE) & (r < self.short)
        return float(np.log(self.short / r[bad]).sum())


def on_common_circle(site_circles, a, b, c, d):
    """True where the four sites lie on one vertex circle by construction (their Voronoi
    edge is an exact degeneracy: one grid node)."""
    sc = site_circles
    out = np.zeros(len(a), bool)
    for col in range(sc.shape[1]):
        k = sc[a, col]
        hit = k >= 0
        for o in (b, c, d):
            hit &= (sc[o] == k[:, None]).any(axis=1)
        out |= hit
    return out


def spread_near_cocircular(sites, vertices, radii, segments, site_circles, movable,
                           local_size, *, short: float = 0.02,
                           min_half_angle: float = 0.2,
                           reach: float = 2.0, requested_size=None,
                           rounds: int = 5, inside=None, tol: float = 0.0, pairs=None):
    """Radii that leave no face-site Voronoi edge shorter than ``short`` local sizes.

    Parameters
    ----------
    sites : (n, 2) float
        Pair sites (``left`` of every segment, then ``right``), then tip sites.
    vertices, radii : (m, 2), (m,) float
        Vertex circles.
    segments : (k, 2) int
        1D cells (the pairs: sites ``i`` and ``k + i``).
    site_circles : (n, 2) to (n, 4) int
        The circles of every site by construction, ``-1`` padded (one for a tip, three
        for a merged wedge's site, four for a ladder's rung site).
    movable : (m,) bool
        Vertices whose radius may change (not the constraint nodes, whose circles carry
        the sites of several arms).
    local_size : (n,) float
        Local 1D cell size at every site (sets the thresholds).
    short : float
        Voronoi edges shorter than ``short`` local sizes are bad, unless their four
        sites lie on one circle by construction (an exact degeneracy: one grid node).
    reach : float
        Only sites at most ``reach`` requested cell sizes apart are considered (further
        apart, background sites lie between them).
    requested_size : (n,) float, optional
        Requested (background) cell size at every site; default ``local_size``.
    min_half_angle : float [rad]
        A changed circle must still cut its neighbours at half-angle at least this (the
        sites stay clearly off the constraint).
    inside : callable, optional
        ``inside(points) -> bool array``: moved sites must stay in the domain.
    tol : float
        Absolute tolerance of "inside a circle".
    pairs : (k, 2) int, optional
        The two sites (rows) of every segment; default ``(i, k + i)``.

    Returns
    -------
    radii, sites, num_changed
        New radii and sites (copies) and how many circles changed.
    """
    degenerate = _DEGENERATE
    R = radii.astype(float).copy()
    X = sites.astype(float).copy()
    if requested_size is None:
        requested_size = local_size
    S = segments
    ns = len(S)
    if pairs is None:
        pairs = np.column_stack([np.arange(ns), ns + np.arange(ns)])
    V = vertices
    seg_of_vertex = [[] for _ in range(len(V))]
    for s, (p, q) in enumerate(S):
        seg_of_vertex[p].append(s)
        seg_of_vertex[q].append(s)
    vtree = cKDTree(V)
    changed = set()
    # short edges no move could improve, with the sites around them at that time: tried
    # again only once one of those sites has moved
    stuck: dict[tuple[int, int], tuple[int, np.ndarray]] = {}
    last_move = np.full(len(X), -1, np.int64)
    step = 0
    mesh = None
    for _ in range(rounds):
        # the first round triangulates, the next ones repair that triangulation by edge
        # flips (the sites move little; Qhull again only where flips cannot do it)
        if len(X) < 4:
            break
        try:
            if mesh is None:
                mesh = _Triangulation(X, centred=True)
            else:
                mesh.update(X, _everywhere)
        except InvalidGeometryError:  # collinear: no bounded Voronoi edge
            break
        topo = _edges_of(X, mesh.tri, mesh.nbr)
        simp, t, n, a, b, c, d = topo
        cc = _circumcentres(X, simp)
        with np.errstate(invalid="ignore"):  # flat triangles: infinite circumcentres
            L = np.linalg.norm(cc[t] - cc[n], axis=1)
        L[~np.isfinite(L)] = np.inf
        hl = _edge_scale(X, local_size, a, b)
        exact = on_common_circle(site_circles, a, b, c, d)
        # (sites further apart than reach requested sizes have background sites between)
        near = np.linalg.norm(X[a] - X[b], axis=1) <= \
            reach * np.minimum(requested_size[a], requested_size[b])
        # round-off lengths (below 1e-6): exact degeneracies of mirror-symmetric arms,
        # split by round-off (most in map coordinates, near ill-conditioned crossings)
        bad = np.flatnonzero(near & (L < short * hl) & (L > degenerate * hl) & ~exact)
        if bad.size == 0:
            break
        bad = bad[np.argsort(L[bad] / hl[bad], kind="stable")]
        tree = cKDTree(X)
        in_loc = np.zeros(len(X), bool)
        candidate_edge = ~exact
        moved = 0
        for e in bad:
            ia, ib, h = a[e], b[e], hl[e]
            key = (int(min(ia, ib)), int(max(ia, ib)))
            if key in stuck and not np.any(last_move[stuck[key][1]] > stuck[key][0]):
                continue
            cands = {int(k) for k in np.concatenate([site_circles[ia], site_circles[ib]])
                     if k >= 0 and movable[k]}
            if not cands:
                continue
            mid = 0.5 * (X[ia] + X[ib])
            loc = tree.query(mid, min(len(X), 40))[1]
            in_loc[loc] = True
            in_loc[[ia, ib]] = True
            edges = np.flatnonzero(in_loc[a] & in_loc[b] & candidate_edge)
            in_loc[loc] = False
            in_loc[[ia, ib]] = False
            if edges.size == 0:
                continue
            local = _Local(topo, edges, local_size, short)
            P = X[local.vert]
            loc_all = np.unique(np.r_[loc, local.vert, pairs[np.concatenate(
                [seg_of_vertex[k] for k in cands])].ravel()])
            base = local.badness(P)
            best = (base - np.log(1.5), None)  # a move must cut the badness clearly
            vloc = np.sort(vtree.query(mid, min(len(V), 60))[1])
            ks = np.array(sorted(cands), np.int64)
            # enough to move the sites by ~3% of the edge scale, within 8%..25%
            dlt = np.clip(0.03 * h / R[ks], 0.08, 0.25)
            ks = np.repeat(ks, 2)
            rks = R[ks] * (1 + np.repeat(dlt, 2) * np.tile([-1.0, 1.0], len(dlt)))
            trials = _trials(R, V, S, pairs, ks, rks, seg_of_vertex, min_half_angle)
            if not trials:
                continue
            scores = local.badness_batch(
                np.stack([local.moved(P, idx, pts) for _, _, idx, pts in trials]))
            for t in np.argsort(scores, kind="stable"):
                if not scores[t] < best[0]:
                    break
                k, rk, idx, pts = trials[t]
                if inside is not None and not np.all(inside(pts)):
                    continue
                # the circle k against the sites near it, the moved sites against the
                # circles near them
                E = X[loc_all].copy()
                E[np.searchsorted(loc_all, idx)] = pts
                if _empty(E, loc_all, R, V, site_circles, k, rk, vloc, tol):
                    best = (float(scores[t]), trials[t])
                    break
            if best[1] is not None:
                k, rk, idx, pts = best[1]
                R[k] = rk
                X[idx] = pts
                changed.add(k)
                moved += 1
                step += 1
                last_move[idx] = step
                stuck.pop(key, None)
            else:
                stuck[key] = (step, loc_all)
        if moved == 0:
            break
    return R, X, len(changed)


def _everywhere(points):
    return np.ones(len(points), bool)


def _trials(R, V, S, pairs, ks, rks, seg_of_vertex, min_half_angle):
    """Sites of the two segments of each vertex ``ks[i]`` with radius ``rks[i]``: a list
    of ``(k, rk, idx, pts)`` for the admissible trials (the circles cut at a half-angle
    of at least ``min_half_angle``, the sites clearly off the constraint)."""
    segs = np.array([seg_of_vertex[k] for k in ks], np.int64)          # (m, 2)
    ends = S[segs]                                                      # (m, 2, 2)
    r = R[ends]
    r = np.where(ends == ks[:, None, None], rks[:, None, None], r)
    p, q = V[ends[..., 0]], V[ends[..., 1]]
    d = np.linalg.norm(q - p, axis=-1)
    t = (q - p) / d[..., None]
    a = (r[..., 0] ** 2 - r[..., 1] ** 2 + d ** 2) / (2 * d)
    b2 = r[..., 0] ** 2 - a ** 2
    ok = np.all(b2 > (np.sin(min_half_angle) * r.max(axis=-1)) ** 2, axis=1)
    b = np.sqrt(np.maximum(b2, 0.0))
    nrm = np.stack([-t[..., 1], t[..., 0]], axis=-1)
    foot = p + a[..., None] * t
    left = foot + b[..., None] * nrm
    right = foot - b[..., None] * nrm
    out = []
    for i in np.flatnonzero(ok):
        out.append((int(ks[i]), float(rks[i]), np.concatenate([pairs[segs[i], 0],
                                                               pairs[segs[i], 1]]),
                    np.vstack([left[i], right[i]])))
    return out


def _empty(Q, loc, R, V, site_circles, k, rk, vloc, tol):
    """No site of ``Q`` (sites ``loc``, after the change) strictly inside a circle it
    does not belong to (circles ``vloc``, circle ``k`` with radius ``rk``)."""
    Rl = R[vloc].copy()
    Rl[vloc == k] = rk
    d = np.linalg.norm(Q[:, None, :] - V[vloc][None], axis=2)
    inside = d < Rl[None] * (1 - 1e-9) - tol
    sc = site_circles[loc]
    own = (sc[:, :, None] == vloc[None, None, :]).any(axis=1)
    return not np.any(inside & ~own)


def _edge_scale(X, local_size, a, b):
    """Length scale of a Delaunay edge: the smaller local size at its ends, or the edge
    itself where the cells are larger than the 1D cells (sites facing across a gap)."""
    return np.maximum(np.minimum(local_size[a], local_size[b]),
                      np.linalg.norm(X[a] - X[b], axis=1))
