"""A Delaunay triangulation of moving points, kept Delaunay by edge flips.

DistMesh moves its points a little at every step, and the face-site spreading moves a few
sites at a time: re-triangulating from scratch (Qhull) each time costs far more than
repairing the previous triangulation.  :class:`MovingDelaunay` repairs it:

1. triangles that have turned over inside the domain are re-triangulated in their
   cavity (all triangles around their vertices, a disc whose boundary did not move
   across itself) -- a Delaunay of the cavity's points, kept only if it tiles the cavity
   exactly;
2. edges that are not locally Delaunay are flipped, in rounds of non-overlapping flips.

By Delaunay's lemma the result is a Delaunay triangulation; whenever a step cannot be
certified (a reflex hull, a cavity that is not a disc, too many flips) Qhull
triangulates afresh.
"""

from __future__ import annotations

import numpy as np
import shapely
from numpy.typing import NDArray
from scipy.spatial import Delaunay

from ..errors import InvalidGeometryError
from .graph import lowest_in_component

__all__ = ["MovingDelaunay"]

_NEXT = np.array([1, 2, 0])
_PREV = np.array([2, 0, 1])


def centred_delaunay(points: NDArray[np.float64]) -> Delaunay:
    """``scipy.spatial.Delaunay`` of ``points`` moved to the centre of their bounding
    box (``simplices`` and ``neighbors`` index ``points``; ``tri.points`` are the moved
    ones).  Qhull's precision is relative to the largest coordinate: far from the origin
    (map coordinates, 1e6 off) it resolves near-cocircular sites 1e3-1e4 times more
    coarsely and picks other triangles than for the same sites in local coordinates."""
    points = np.asarray(points, dtype=np.float64)
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0)) if len(points) else 0.0
    return Delaunay(points - centre)


def _cross(u: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
    return u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]


def _dot(u: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
    return u[:, 0] * v[:, 0] + u[:, 1] * v[:, 1]


class MovingDelaunay:
    """The Delaunay triangulation of moving points, repaired by edge flips when it can be.

    ``tri`` holds counter-clockwise triangles and ``nbr[t, k]`` the triangle across the
    edge opposite ``tri[t, k]`` (-1 on the convex hull).  :meth:`update` restores the
    Delaunay property after the points moved: when every triangle is still positively
    oriented and the hull still convex, it flips the edges whose two opposite angles sum
    to more than pi (by more than :attr:`FLIP_TOL`, so cocircular quadrilaterals keep
    their diagonal instead of flip-flopping), in rounds of flips whose neighbourhoods do
    not overlap, until none is left.  By Delaunay's lemma the result is a Delaunay
    triangulation (up to the frozen slivers outside the domain, see :meth:`update`);
    otherwise Qhull (``scipy.spatial.Delaunay``) triangulates afresh.
    """

    FLIP_TOL = 1e-9        # on cot(alpha) + cot(delta), dimensionless
    HULL_TOL = 1e-6        # reflex hull turn, relative to the product of edge lengths
    MAX_ROUNDS = 32
    MAX_FLIP_FRACTION = 0.05

    def __init__(self, p: NDArray[np.float64], ghosts: bool = False, centred: bool = False):
        # centred: Qhull sees the points about their bounding box's centre (see
        # centred_delaunay), so that the same sites far from the origin triangulate alike
        self.centred = centred
        self.qhull_calls = 0
        self.repairs = 0
        self.ghost = None
        if ghosts:
            # four points far outside (8 diameters): the hull is theirs, so points that
            # move on the hull of ``p`` turn triangles over inside, where the cavity
            # repair works; triangles with a ghost vertex are not :meth:`real`
            sv = np.linalg.svd(p - p.mean(axis=0), compute_uv=False) if len(p) > 1 else [0, 0]
            if len(p) < 3 or not sv[1] > 1e-12 * sv[0]:
                raise InvalidGeometryError(
                    f"cannot triangulate the {len(p)} points (are they collinear?)")
            lo, hi = p.min(axis=0), p.max(axis=0)
            r = 8.0 * max(float(np.max(hi - lo)), np.finfo(float).tiny)
            self.ghost = 0.5 * (lo + hi) + r * np.array([[-1.0, -1], [1, -1], [1, 1], [-1, 1]])
        self.num_points = len(p)
        self.rebuild(p)

    def _with_ghosts(self, p):
        return p if self.ghost is None else np.concatenate([p, self.ghost])

    def real(self) -> NDArray[np.bool_]:
        """Triangles of the points themselves (no ghost vertex)."""
        return np.all(self.tri < self.num_points, axis=1)

    def rebuild(self, p: NDArray[np.float64]) -> None:
        self.num_points = len(p)
        p = self._with_ghosts(p)
        try:
            dl = centred_delaunay(p) if self.centred else Delaunay(p)
        except Exception as exc:  # scipy.spatial.QhullError (its module moved)
            msg = str(exc).strip().splitlines()
            raise InvalidGeometryError(
                f"cannot triangulate the {p.shape[0]} points (are they collinear?): "
                f"{msg[0] if msg else exc!r}") from None
        tri = dl.simplices.astype(np.int64)
        nbr = dl.neighbors.astype(np.int64)
        neg = _cross(p[tri[:, 1]] - p[tri[:, 0]], p[tri[:, 2]] - p[tri[:, 0]]) < 0
        tri[neg] = tri[neg][:, [0, 2, 1]]
        nbr[neg] = nbr[neg][:, [0, 2, 1]]
        self.tri, self.nbr = tri, nbr
        self.qhull_calls += 1

    def update(self, p: NDArray[np.float64], is_inside) -> None:
        """Make the triangulation Delaunay again after the points moved.

        ``is_inside(centroids) -> bool`` tells the triangles DistMesh keeps: inverted
        triangles outside the domain (slivers between boundary points on a straight
        boundary edge, whose orientation round-off flips) are frozen instead of forcing a
        Qhull call.
        """
        full = self._with_ghosts(p)
        try:
            repaired = len(self.tri) and len(p) == self.num_points and \
                self.tri.max() < len(full) and self._repair(full, is_inside)
        except IndexError:  # a stale mesh (points were dropped): triangulate afresh
            repaired = False
        if repaired:
            self.repairs += 1
        else:
            self.rebuild(p)

    # -- flips
    def _valid(self, x, y, is_inside):
        """None if the mesh cannot be repaired, else the mask of frozen triangles."""
        tri, nbr = self.tri, self.nbr
        tx, ty = x.take(tri), y.take(tri)
        area2 = ((tx[:, 1] - tx[:, 0]) * (ty[:, 2] - ty[:, 0])
                 - (ty[:, 1] - ty[:, 0]) * (tx[:, 2] - tx[:, 0]))
        bad = np.flatnonzero(area2 <= 0)
        if bad.size:
            cen = np.column_stack([tx[bad].mean(axis=1), ty[bad].mean(axis=1)])
            if bad.size > self.MAX_FLIP_FRACTION * tri.shape[0] or np.any(is_inside(cen)):
                return None
        t, k = np.nonzero(nbr < 0)                    # hull edges s -> e, counter-clockwise
        s, e = tri[t, _NEXT[k]], tri[t, _PREV[k]]
        nxt = np.full(x.size, -1, dtype=np.int64)
        nxt[s] = e
        w = nxt[e]
        if np.any(w < 0):
            return None
        ux, uy = x[e] - x[s], y[e] - y[s]
        vx, vy = x[w] - x[e], y[w] - y[e]
        scale = np.sqrt((ux * ux + uy * uy) * (vx * vx + vy * vy))
        if np.any(ux * vy - uy * vx < -self.HULL_TOL * scale):
            return None
        if bad.size == 0:
            return np.zeros(0, dtype=bool)
        frozen = np.zeros(tri.shape[0], dtype=bool)
        frozen[bad] = True
        return frozen

    def _violations(self, x, y, t, k, frozen):
        """Half-edges ``(t, k)`` that are not locally Delaunay.

        Interior edges only, each once, neither side frozen; an edge is not locally
        Delaunay when the two angles opposite it sum to more than pi.
        """
        tri, nbr = self.tri, self.nbr
        if t is None:                                 # every half-edge
            u = nbr.ravel()
            ia, ib, ic = tri.ravel(), tri[:, _NEXT].ravel(), tri[:, _PREV].ravel()
            t, k = np.divmod(np.arange(u.size), 3)
        else:
            u = nbr[t, k]
            ia, ib, ic = tri[t, k], tri[t, _NEXT[k]], tri[t, _PREV[k]]
        ok = u > t
        if frozen.size:
            if frozen.size < tri.shape[0]:  # triangles added since: not frozen
                frozen = np.concatenate([frozen, np.zeros(tri.shape[0] - frozen.size, bool)])
            ok &= ~frozen[t] & ~frozen[np.maximum(u, 0)]
        sel = np.flatnonzero(ok)
        t, k, u = t[sel], k[sel], u[sel]
        ia, ib, ic = ia[sel], ib[sel], ic[sel]
        id_ = tri[u].sum(axis=1) - ib - ic             # the vertex of u off the edge
        xd, yd = x[id_], y[id_]
        xa, ya = x[ia], y[ia]
        bx, by = x[ib], y[ib]
        cx, cy = x[ic], y[ic]
        bax, bay, cax, cay = bx - xa, by - ya, cx - xa, cy - ya
        bdx, bdy, cdx, cdy = bx - xd, by - yd, cx - xd, cy - yd
        # minus the cotangent sum; a flat triangle's cotangent is infinite (an angle of pi
        # flips, inf > tol) or undefined (coincident points, nan: left as it is)
        with np.errstate(divide="ignore", invalid="ignore"):
            score = -((bax * cax + bay * cay) / (bax * cay - bay * cax)
                      + (cdx * bdx + cdy * bdy) / (cdx * bdy - cdy * bdx))
        bad = np.flatnonzero(score > self.FLIP_TOL)
        return t[bad], k[bad], u[bad], score[bad]

    # -- turned-over triangles
    def _untangle(self, x, y, is_inside) -> bool:
        """Re-triangulate the cavities of the triangles that turned over inside the
        domain; False where a cavity cannot be certified (then Qhull)."""
        tri = self.tri
        tx, ty = x.take(tri), y.take(tri)
        area2 = ((tx[:, 1] - tx[:, 0]) * (ty[:, 2] - ty[:, 0])
                 - (ty[:, 1] - ty[:, 0]) * (tx[:, 2] - tx[:, 0]))
        bad = np.flatnonzero(area2 <= 0)
        if bad.size == 0:
            return True
        if bad.size > self.MAX_FLIP_FRACTION * tri.shape[0]:
            return False
        bad = bad[is_inside(np.column_stack([tx[bad].mean(axis=1), ty[bad].mean(axis=1)]))]
        if bad.size == 0:
            return True
        flipped = area2 <= 0
        ring = np.zeros(x.size, bool)
        ring[tri[bad]] = True
        for _ in range(4):
            cav = np.flatnonzero(ring[tri].any(axis=1))   # the triangles around them
            in_cav = np.zeros(tri.shape[0], bool)
            in_cav[cav] = True
            # turned-over triangles next to a cavity (slivers outside the domain) join it
            nb = self.nbr[cav]
            touch = np.unique(nb[(nb >= 0) & ~in_cav[np.maximum(nb, 0)]])
            more = touch[flipped[touch]]
            if more.size == 0:
                break
            ring[tri[more]] = True
        # cavities: triangles of cav joined across their edges
        t, k = np.nonzero(in_cav[np.maximum(self.nbr[cav], 0)] & (self.nbr[cav] >= 0))
        comp = lowest_in_component(tri.shape[0], cav[t], self.nbr[cav[t], k])[cav]
        new = tri.copy()
        for c in np.unique(comp):
            T = cav[comp == c]
            out = self._cavity(x, y, T, in_cav, area2)
            if out is None:
                return False
            new[T] = out
        nbr = _neighbours(new, x.size)
        if nbr is None:
            return False
        self.tri, self.nbr = new, nbr
        return True

    def _cavity(self, x, y, T, in_cav, area2):
        """New counter-clockwise triangles for the cavity ``T`` (as many as it has),
        or None when its boundary is not one simple loop or the Delaunay of its points
        does not tile it."""
        tri, nbr = self.tri, self.nbr
        t, k = np.nonzero((nbr[T] < 0) | ~in_cav[np.maximum(nbr[T], 0)])
        t = T[t]
        if np.any(area2[t] <= 0):     # a turned-over triangle on the rim
            return None
        s, e = tri[t, _NEXT[k]], tri[t, _PREV[k]]
        if np.unique(s).size != s.size:
            return None
        nxt = dict(zip(s.tolist(), e.tolist()))
        loop = [int(s[0])]
        for _ in range(s.size - 1):
            loop.append(nxt.get(loop[-1], -1))
            if loop[-1] < 0:
                return None
        if nxt.get(loop[-1]) != loop[0] or len(set(loop)) != s.size:
            return None
        verts = np.unique(tri[T])
        inner = np.setdiff1d(verts, s)
        if len(T) != s.size + 2 * inner.size - 2:    # not a disc
            return None
        ring = np.array(loop)
        poly = shapely.Polygon(np.column_stack([x[ring], y[ring]]))
        if not poly.is_valid or poly.exterior.is_ccw is False:
            return None
        ids = np.concatenate([ring, inner])
        pts = np.column_stack([x[ids], y[ids]])
        try:
            d = centred_delaunay(pts)
        except Exception:  # noqa: BLE001 - Qhull errors: not certified
            return None
        cand = ids[d.simplices]
        cx, cy = x[cand].mean(axis=1), y[cand].mean(axis=1)
        cand = cand[shapely.contains_xy(poly, cx, cy)]
        if len(cand) != len(T):
            return None
        a2 = ((x[cand[:, 1]] - x[cand[:, 0]]) * (y[cand[:, 2]] - y[cand[:, 0]])
              - (y[cand[:, 1]] - y[cand[:, 0]]) * (x[cand[:, 2]] - x[cand[:, 0]]))
        cand[a2 < 0] = cand[a2 < 0][:, [0, 2, 1]]
        if not np.all(a2 != 0):
            return None
        # the rim must be edges of the new triangles (the areas then add up)
        n = x.size
        have = np.sort(np.concatenate([cand[:, [1, 2]], cand[:, [2, 0]], cand[:, [0, 1]]]),
                       axis=1)
        want = np.sort(np.column_stack([s, e]), axis=1)
        if not np.all(np.isin(want[:, 0] * n + want[:, 1], have[:, 0] * n + have[:, 1])):
            return None
        return cand

    def _repair(self, p, is_inside) -> bool:
        x, y = np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1])
        if not self._untangle(x, y, is_inside):
            return False
        frozen = self._valid(x, y, is_inside)
        if frozen is None:
            return False
        tri, nbr = self.tri, self.nbr
        m = tri.shape[0]
        t = k = None
        for _ in range(self.MAX_ROUNDS):
            t, k, u, score = self._violations(x, y, t, k, frozen)
            if t.size == 0:
                return True
            if t.size > self.MAX_FLIP_FRACTION * m:
                return False
            lu = np.argmax(nbr[u] == t[:, None], axis=1)
            # neighbourhood of a flip: its two triangles and their four outer neighbours;
            # a flip goes ahead when it has the highest priority in all six
            hood = np.column_stack([t, u, nbr[t, _NEXT[k]], nbr[t, _PREV[k]],
                                    nbr[u, _NEXT[lu]], nbr[u, _PREV[lu]]])
            rank = np.empty(t.size, dtype=np.int64)
            rank[np.lexsort((t, -score))] = np.arange(t.size)
            best = np.full(m + 1, t.size, dtype=np.int64)   # slot m collects hull (-1)
            np.minimum.at(best, hood.ravel(), np.repeat(rank, 6))
            best[m] = t.size
            go = np.all((best[hood] == rank[:, None]) | (hood < 0), axis=1)
            wait_t, wait_k = t[~go], k[~go]           # violations left for the next round
            t, k, u, lu = t[go], k[go], u[go], lu[go]
            a, b, c, d = tri[t, k], tri[t, _NEXT[k]], tri[t, _PREV[k]], tri[u, lu]
            n_ca, n_ab = nbr[t, _NEXT[k]], nbr[t, _PREV[k]]
            n_bd, n_dc = nbr[u, _NEXT[lu]], nbr[u, _PREV[lu]]
            tri[t] = np.column_stack([a, b, d])
            tri[u] = np.column_stack([a, d, c])
            nbr[t] = np.column_stack([n_bd, u, n_ab])
            nbr[u] = np.column_stack([n_dc, n_ca, t])
            for w, old, new in ((n_bd, u, t), (n_ca, t, u)):
                has = w >= 0
                w, old, new = w[has], old[has], new[has]
                j = np.argmax(nbr[w] == old[:, None], axis=1)
                nbr[w, j] = new
            changed = np.concatenate([t, u])
            t = np.repeat(changed, 3)
            k = np.tile(np.arange(3), changed.size)
            # both orientations of each new edge: (t, k) with nbr > t is kept by _violations
            nb = nbr[t, k]
            has = nb >= 0
            back = np.argmax(nbr[nb[has]] == t[has][:, None], axis=1)
            t = np.concatenate([wait_t, t, nb[has]])
            k = np.concatenate([wait_k, k, back])
        return False

    # -- what DistMesh uses
    def inside(self, p, upper, fd, geps: float) -> NDArray[np.bool_]:
        """Triangles whose centroid is inside (``signed_distance < -geps``).

        ``upper[i] >= d(p[i])`` are upper bounds at the vertices; with a 1-Lipschitz
        distance ``d(c) <= upper[i] + |c - p[i]|`` certifies most centroids without
        evaluating ``fd``.  Triangles with a ghost vertex are never inside.
        """
        real = None
        tri = self.tri
        if self.ghost is not None:
            real = np.flatnonzero(self.real())
            tri = tri[real]
        tx, ty = p[:, 0].take(tri), p[:, 1].take(tri)
        cx, cy = tx.sum(axis=1) / 3.0, ty.sum(axis=1) / 3.0
        tx -= cx[:, None]
        ty -= cy[:, None]
        tx *= tx
        ty *= ty
        tx += ty
        np.sqrt(tx, out=tx)
        tx += upper.take(tri)
        keep = tx.min(axis=1) < -geps
        unsure = np.flatnonzero(~keep)
        if unsure.size:
            keep[unsure] = fd(np.column_stack([cx[unsure], cy[unsure]])) < -geps
        if real is not None:
            out = np.zeros(len(self.tri), bool)
            out[real] = keep
            return out
        return keep

    def edges(self, keep: NDArray[np.bool_]) -> NDArray[np.int64]:
        """Edges ``(num_edges, 2)`` of the kept triangles, each once."""
        kt = np.flatnonzero(keep)
        out = []
        for k in range(3):
            nb = self.nbr[kt, k]
            own = (nb < kt) | ~keep[np.maximum(nb, 0)] | (nb < 0)
            tk = kt[own]
            out.append(np.column_stack([self.tri[tk, _NEXT[k]], self.tri[tk, _PREV[k]]]))
        e = np.concatenate(out)
        e.sort(axis=1)
        return e


def _neighbours(tri: NDArray[np.int64], n: int) -> NDArray[np.int64] | None:
    """``nbr[t, k]``: the triangle across the edge opposite ``tri[t, k]`` (-1 on the
    hull); None if an edge has more than two triangles."""
    a, b = tri[:, _NEXT].ravel(), tri[:, _PREV].ravel()
    key = np.minimum(a, b) * n + np.maximum(a, b)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    same = ks[1:] == ks[:-1]
    if np.any(same[1:] & same[:-1]):
        return None
    i, j = order[:-1][same], order[1:][same]
    nbr = np.full(key.size, -1, np.int64)
    nbr[i] = j // 3
    nbr[j] = i // 3
    return nbr.reshape(-1, 3)

