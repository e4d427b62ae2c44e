"""Centroidal PEBI grids: the CVT energy (:func:`cvt_energy_2d`) and its minimisation
(:func:`cpg_2d`).

Energy
------
For sites ``s_i`` with clipped Voronoi cells ``V_i`` (the Voronoi cells intersected with
the domain) and a density ``rho > 0`` the centroidal (CPG) energy is

    E(s) = sum_i ∫_{V_i} rho(x) |x - s_i|^2 dx,

with gradient ``dE/ds_i = 2 m_i (s_i - c_i)`` (``m_i = ∫_{V_i} rho``, ``c_i`` the mass
centroid); the terms from the moving cell boundaries cancel.  E is minimal only where every
site is the mass centroid of its cell.

Every evaluation clips each cell afresh in a numba kernel (``_cvt_kernels.cell_moments``:
the half-plane clip of :func:`pebigrid.clipped_pebi_2d`, bucket search and security-radius
certificate) and integrates it over the triangle fan from its site, in coordinates
relative to the site (so map coordinates lose nothing).  No grid topology is built.

* ``density=None`` (``rho = 1``): area, first and second moments are exact polynomial
  integrals.
* A density: the 7-point degree-5 Gauss rule (Dunavant) on every fan triangle, so the
  integrals are exact for ``rho = 1`` and for densities up to cubic polynomials.
* Non-convex domains (and holes): cells that come near a boundary edge off the convex
  hull are intersected with the domain by GEOS (shapely) and integrated over the pieces
  (signed fan triangles from the site; holes count negative).  The fan triangles stay in
  the convex cell, so a density is evaluated only inside the convex hull of the domain.

Minimisation
------------
``method="lbfgs"``: limited-memory BFGS (10 pairs) on the free sites with the diagonal
preconditioner ``1 / (2 m_i)`` as initial inverse Hessian (scaled by Shanno's factor), so
the first step, and every restart, is exactly a Lloyd step.  Each trial point is projected
onto the feasible set (below) and accepted by a backtracking (quadratic interpolation)
Armijo test on the projected step, ``E_new <= E + 1e-4 min(g . (x_new - x), 0)``: the
energy never increases.  Sites whose Lloyd target ``c_i`` is infeasible (inside a
forbidden circle, or outside a non-convex domain) form an active set, as in projected
Newton methods: they take the projected Lloyd step ``P(c_i) - s_i`` and are left out of
the quasi-Newton model.  When no step length decreases the energy the memory is dropped
and the Lloyd direction tried; when that fails too (round-off at convergence) the
iteration stops.  ``method="lloyd"``: ``s_i <- P(c_i)``; its energy decreases
monotonically unless a projection acts.

Convergence is measured by ``|P(c_i) - s_i|``, the step Lloyd would still take: zero at
a minimum, also for a site held on a circle (whose centroid stays off the site).

Feasible set and projection ``P``: free sites stay inside the domain (a site that leaves
it goes to the nearest boundary point, or back to where it was if that fails) and outside
the forbidden circles, ``|s - c_k| >= (1 + CIRCLE_MARGIN) r_k`` (a site inside is pushed
radially out to that radius from the circle it violates most; a few rounds for
overlapping circles, then, if still infeasible, back to where it was).
"""

from __future__ import annotations

import dataclasses
import numbers
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from .._threads import query_workers
from .._options import random_generator
from ..errors import InvalidGeometryError, OptionError
from ..geometry.polygons import as_boundary, as_points
from ..grid.core import Grid
from ._lbfgs import iterate, lbfgs_step
from ._options import check_cvt_options, cvt_report

__all__ = ["CIRCLE_MARGIN", "cpg_2d", "cvt_energy_2d"]

#: Free sites are kept at least ``(1 + CIRCLE_MARGIN)`` radii from a forbidden circle's
#: centre.
CIRCLE_MARGIN = 1e-3

_MEMORY = 10          # L-BFGS pairs
_ARMIJO = 1e-4        # sufficient-decrease constant
_MAX_BACKTRACK = 30   # step halvings (at least) before the line search gives up
_PROJECTION_ROUNDS = 4
_CHUNK = 1 << 16      # cells per kernel call when a density needs the cell vertices
_WIDTH = 16           # vertices stored per cell (more: recomputed)
_DUPLICATE_TOL = 1e-9  # relative to the bounding-box diagonal, as clipped_pebi_2d
_SERIAL_BELOW = 32768  # cells below which kernels use one thread
#: Sites seen on average in the 3 x 3 buckets around a site above which the neighbours
#: come from a k-nearest query instead (graded sites crowd the buckets of a junction).
_CROWDED = 96
_LISTED = 32           # neighbours queried in that case (the ring search where too few)

Density = Callable[[NDArray[np.float64]], ArrayLike]
Callback = Callable[[int, float, float], "bool | None"]


def _dunavant7():
    """Barycentric points and weights (summing to 1) of the 7-point degree-5 rule."""
    r = np.sqrt(15.0)
    a1, b1 = (9.0 - 2.0 * r) / 21.0, (6.0 + r) / 21.0
    a2, b2 = (9.0 + 2.0 * r) / 21.0, (6.0 - r) / 21.0
    w1, w2 = (155.0 + r) / 1200.0, (155.0 - r) / 1200.0
    bary = np.array([[1 / 3, 1 / 3, 1 / 3],
                     [a1, b1, b1], [b1, a1, b1], [b1, b1, a1],
                     [a2, b2, b2], [b2, a2, b2], [b2, b2, a2]])
    w = np.array([0.225, w1, w1, w1, w2, w2, w2])
    return bary, w


_QUAD_BARY, _QUAD_W = _dunavant7()


# ------------------------------------------------------------------------- domain
class _Domain:
    """A validated boundary in the local frame (centred on its bounding box), with its
    convex hull, the edges off the hull and the tolerances of :func:`clipped_pebi_2d`."""

    def __init__(self, boundary):
        from ..voronoi.clipped_2d import Hull

        bnd = as_boundary(boundary)
        self.bnd = bnd
        self.boundary_input = boundary
        x0, y0, x1, y1 = bnd.bounds
        self.c0 = np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1)])
        self.L = L = bnd.diameter
        ulp_floor = 16.0 * np.finfo(float).eps * float(np.abs(bnd.seg_start).max())
        tol = max(1e-12 * L, ulp_floor)
        self.tol_d = min(1e-13 * L, 0.01 * tol)
        self.tol_in = max(tol, 1e-13 * L)
        self.hull = Hull(bnd, self.c0)
        on_hull = np.zeros(bnd.num_segments, bool)
        on_hull[self.hull.segment[self.hull.segment >= 0]] = True
        seg0 = bnd.seg_start - self.c0
        seg1 = bnd.seg_end - self.c0
        off = ~on_hull
        self.off = [np.ascontiguousarray(a) for a in
                    (seg0[off, 0], seg0[off, 1], seg1[off, 0], seg1[off, 1])]
        self.convex = not off.any()
        self.poly = shapely.transform(bnd.polygon, lambda p: p - self.c0)
        shapely.prepare(self.poly)
        self.ring = shapely.boundary(self.poly)
        shapely.prepare(self.ring)
        hx, hy = self.hull.xy[:, 0], self.hull.xy[:, 1]
        ex, ey = np.roll(hx, -1) - hx, np.roll(hy, -1) - hy
        el = np.hypot(ex, ey)
        self._half = (hx, hy, ex / el, ey / el)

    def inside(self, p: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Points (local frame) inside the domain or within ``tol_in`` of it."""
        if self.convex and self.hull.num <= 32:
            hx, hy, ux, uy = self._half
            ok = np.ones(len(p), bool)
            for k in range(self.hull.num):
                ok &= ux[k] * (p[:, 1] - hy[k]) - uy[k] * (p[:, 0] - hx[k]) >= -self.tol_in
            return ok
        ok = shapely.intersects_xy(self.poly, p[:, 0], p[:, 1])
        out = np.flatnonzero(~ok)
        if out.size:
            d = shapely.distance(self.poly, shapely.points(p[out]))
            ok[out[d <= self.tol_in]] = True
        return ok

    def nearest_on_boundary(self, p: NDArray[np.float64]) -> NDArray[np.float64]:
        """Nearest boundary points (local frame) of the points ``p``."""
        lines = shapely.shortest_line(self.ring, shapely.points(p))
        return shapely.get_coordinates(lines).reshape(-1, 2, 2)[:, 0]


def _check_inside(dom: _Domain, p: NDArray[np.float64], user: NDArray[np.float64],
                  what: str) -> None:
    ok = dom.inside(p)
    if not ok.all():
        bad = np.flatnonzero(~ok)
        i = int(bad[0])
        raise InvalidGeometryError(
            f"{bad.size} {what} lie outside the boundary polygon; first is {what[:-1]} {i} "
            f"at ({user[i, 0]:.9g}, {user[i, 1]:.9g})")


def _check_distinct(dom: _Domain, p: NDArray[np.float64], names) -> None:
    """Raise if two points (local frame) are closer than the duplicate tolerance."""
    from ..voronoi.clipped_2d import Buckets

    if len(p) < 2:
        return
    r = _DUPLICATE_TOL * dom.L
    b = Buckets(p, dom.hull)
    if r < b.bs and not b.clustered:
        from ..voronoi import _kernels as VK

        order = b.order  # in bucket order the search reads memory in sequence
        b = Buckets(p[order], dom.hull)
        pairs = np.sort(order[VK.close_pairs(b.sx, b.sy, *b.args(), r)], axis=1)
    else:
        pairs = cKDTree(p).query_pairs(r, output_type="ndarray")
    if pairs.size:
        pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
        i, j = (int(v) for v in pairs[0])
        raise InvalidGeometryError(
            f"{len(pairs)} pair(s) of sites coincide (closer than {_DUPLICATE_TOL:g} times "
            f"the domain's diagonal); first: {names(i)} and {names(j)} at "
            f"({p[i, 0]:.9g}, {p[i, 1]:.9g}) relative to the domain centre")


def _check_density(density) -> None:
    if density is not None and not callable(density):
        raise OptionError(
            f"density must be a callable (n, 2) -> (n,) or None, got {type(density).__name__}")


# ------------------------------------------------------------------------- integrals
@dataclasses.dataclass
class _Integrals:
    """Per-site integrals of the clipped cells (rows in site order)."""

    area: NDArray[np.float64]   # ∫ dx
    mass: NDArray[np.float64]   # ∫ rho dx
    m1: NDArray[np.float64]     # ∫ rho (x - s) dx, (n, 2)
    j: NDArray[np.float64]      # ∫ rho |x - s|^2 dx
    num_clipped: int            # cells intersected with a non-convex domain

    @property
    def energy(self) -> float:
        return float(np.sum(self.j))


def _kernel_args(dom: _Domain, pts: NDArray[np.float64]):
    """Bucket the sites (local frame); return the sites in bucket order and the order."""
    from ..voronoi.clipped_2d import Buckets

    b = Buckets(pts, dom.hull)
    order = b.order
    sx = np.ascontiguousarray(pts[order, 0])
    sy = np.ascontiguousarray(pts[order, 1])
    # In bucket order the bucket pointers stay the same and the order becomes the identity.
    border = np.arange(len(pts), dtype=np.int64)
    hx = np.ascontiguousarray(dom.hull.xy[:, 0])
    hy = np.ascontiguousarray(dom.hull.xy[:, 1])
    args = (sx, sy, (b.ptr, border, b.x0, b.y0, b.bs, b.nbx, b.nby), (hx, hy), dom.tol_d,
            tuple(dom.off), 10.0 * dom.tol_in)
    return args, order, _crowding_tree(b, sx, sy)


def _crowding_tree(b, sx, sy) -> cKDTree | None:
    """A k-d tree of the sites (bucket order) when the bucket grid is crowded: the ring
    search scans every site of the 3 x 3 buckets around a cell's site, which around a
    refined junction of a dense network were 1400 sites on average (23 000 sites in
    all), where the cell needs about 10."""
    occ = np.diff(b.ptr).reshape(b.nby, b.nbx).astype(np.float64)
    if sx.size < 4 * _CROWDED or occ.max() * 9 <= _CROWDED:
        return None
    pad = np.pad(occ, 1)
    block = sum(pad[dy:dy + b.nby, dx:dx + b.nbx] for dy in range(3) for dx in range(3))
    # every site of a bucket sees the block around it: the mean over sites
    seen = float(np.sum(occ * block)) / sx.size
    return cKDTree(np.column_stack([sx, sy])) if seen > _CROWDED else None


def _neighbours(tree: cKDTree, site: NDArray[np.float64], k: int) -> NDArray[np.int64]:
    """The ``k`` nearest sites of each of ``site`` (itself among them), nearest first and
    equal distances by index."""
    k = min(k, tree.n)
    d, idx = tree.query(site, k=k, workers=query_workers(len(site)))
    d, idx = d.reshape(len(site), k), idx.reshape(len(site), k)
    if np.any(d[:, 1:] == d[:, :-1]):    # (ties in the order of the index, not the tree's)
        idx = np.take_along_axis(idx, np.lexsort((idx, d), axis=-1), axis=-1)
    return np.ascontiguousarray(idx, dtype=np.int64)


def _threads(work: int):
    """One numba thread for small jobs (see :func:`pebigrid._threads.serial_below`)."""
    from .._threads import serial_below

    return serial_below(work, _SERIAL_BELOW)


def _run(args, cells: NDArray[np.int64], width: int, tree: cKDTree | None = None):
    """Kernel on ``cells`` (bucket-order rows); overflowing cells are redone with more room
    (with a k-d tree of the sites, the cells first clip by their nearest sites; those
    the list does not certify are redone with the ring search too).

    Returns ``(mom, touch, vptr, vx, vy)``: ``(m, 4)`` integrals, ``(m,)`` flags and, if
    ``width > 0``, the vertices (relative to the site) as CSR.
    """
    from . import _cvt_kernels as K

    n = args[0].size
    nh = args[3][0].size
    m = cells.size
    cap = nh + 128
    rings = np.zeros((0, 0), np.int64)     # the bucket grid's ring search
    first = rings if tree is None else _neighbours(
        tree, np.column_stack([args[0][cells], args[1][cells]]), _LISTED)
    mom = np.zeros((m, 4))
    touch = np.zeros(m, np.bool_)
    status = np.zeros(m, np.int64)
    nv = np.zeros(m, np.int64)
    vx = np.zeros((m, width))
    vy = np.zeros((m, width))
    with _threads(m):
        K.cell_moments(cells, *args, cap, (mom, touch, status, nv, vx, vy), first)
    extra = {}
    over = np.flatnonzero(status != K.STATUS_OK)
    while over.size:
        # (a large cell beside a crowd of small ones is not certified by its nearest
        # sites: those few take the ring search, which always certifies)
        cap = min(4 * cap, n + nh + 8)  # the last size always suffices
        w = cap if width > 0 else 0
        k = over.size
        mom1, touch1 = np.zeros((k, 4)), np.zeros(k, np.bool_)
        st1, nv1 = np.zeros(k, np.int64), np.zeros(k, np.int64)
        vx1, vy1 = np.zeros((k, w)), np.zeros((k, w))
        with _threads(k):
            K.cell_moments(cells[over], *args, cap, (mom1, touch1, st1, nv1, vx1, vy1),
                           rings)
        done = st1 == K.STATUS_OK
        mom[over[done]] = mom1[done]
        touch[over[done]] = touch1[done]
        nv[over[done]] = nv1[done]
        for r in np.flatnonzero(done) if width > 0 else ():
            extra[int(over[r])] = (vx1[r, :nv1[r]].copy(), vy1[r, :nv1[r]].copy())
        status[over[done]] = K.STATUS_OK
        over = over[~done]
    if width == 0:
        return mom, touch, None, None, None
    vptr = np.concatenate([[0], np.cumsum(nv)])
    px = np.empty(vptr[-1])
    py = np.empty(vptr[-1])
    inline = np.ones(m, bool)
    inline[list(extra)] = False
    mask = (np.arange(width)[None, :] < nv[:, None]) & inline[:, None]
    sel = np.repeat(inline, nv)
    px[sel] = vx[mask]
    py[sel] = vy[mask]
    for r, (ex, ey) in extra.items():
        px[vptr[r]:vptr[r + 1]] = ex
        py[vptr[r]:vptr[r + 1]] = ey
    return mom, touch, vptr, px, py


def _polygon_edges(vptr, px, py):
    """Edges ``(row, p, q)`` of CSR polygons (vertex k to k + 1, cyclically)."""
    counts = np.diff(vptr)
    row = np.repeat(np.arange(counts.size), counts)
    nxt = np.arange(vptr[-1]) + 1
    nz = counts > 0
    nxt[vptr[1:][nz] - 1] = vptr[:-1][nz]
    return row, px, py, px[nxt], py[nxt]


def _pieces(dom: _Domain, site: NDArray[np.float64], vptr, px, py):
    """Edges of the parts of convex cells inside a non-convex domain.

    ``site`` (k, 2) local frame; cell ``r`` has vertices ``vptr[r]:vptr[r+1]`` of ``px,
    py`` relative to it.  Returns ``(row, px, py, qx, qy, sign)`` relative to the site;
    ``sign`` orients every ring (exterior +1, hole -1) for the fan integrals.
    """
    counts = np.diff(vptr)
    row = np.repeat(np.arange(counts.size), counts)
    xy = np.column_stack([px, py]) + site[row]
    polys = shapely.polygons(shapely.linearrings(xy, indices=row))
    inter = shapely.intersection(polys, dom.poly)
    parts, src = shapely.get_parts(inter, return_index=True)
    keep = shapely.get_type_id(parts) == 3
    parts, src = parts[keep], src[keep]
    rings, ring_part = shapely.get_rings(parts, return_index=True)
    coords, ring_of = shapely.get_coordinates(rings, return_index=True)
    # consecutive coordinates of a ring are its edges (shapely repeats the first at the end)
    e = np.flatnonzero(ring_of[1:] == ring_of[:-1])
    r_of_e = ring_of[e]
    cell = src[ring_part[r_of_e]]
    rel = coords - site[src[ring_part[ring_of]]]
    ax, ay = rel[e, 0], rel[e, 1]
    bx, by = rel[e + 1, 0], rel[e + 1, 1]
    a2 = np.bincount(r_of_e, weights=ax * by - bx * ay, minlength=len(rings))
    is_ext = np.r_[True, ring_part[1:] != ring_part[:-1]] if len(rings) else np.zeros(0, bool)
    sign_ring = np.where(is_ext, 1.0, -1.0) * np.where(a2 >= 0, 1.0, -1.0)
    return cell, ax, ay, bx, by, sign_ring[r_of_e]


def _edge_moments(row, ax, ay, bx, by, sign, m):
    """Exact (area, m1x, m1y, j) of the fan triangles (0, a, b), summed by ``row``."""
    cr = (ax * by - bx * ay) * sign
    out = np.empty((m, 4))
    out[:, 0] = 0.5 * np.bincount(row, weights=cr, minlength=m)
    out[:, 1] = np.bincount(row, weights=(ax + bx) * cr, minlength=m) / 6.0
    out[:, 2] = np.bincount(row, weights=(ay + by) * cr, minlength=m) / 6.0
    jj = (ax * ax + ax * bx + bx * bx + ay * ay + ay * by + by * by) * cr
    out[:, 3] = np.bincount(row, weights=jj, minlength=m) / 12.0
    return out


def _edge_quadrature(row, ax, ay, bx, by, sign, m, origin, density):
    """(mass, m1x, m1y, j) of ``density`` over the fan triangles (0, a, b) by the 7-point
    rule; ``origin[row]`` (user coordinates) is the fan apex (the site)."""
    from . import _cvt_kernels as K

    f64 = np.ascontiguousarray
    args = (row.astype(np.int64), f64(ax), f64(ay), f64(bx), f64(by))
    linear = getattr(density, "site_linear", None)
    if linear is not None:
        # a density that offers a linear model per cell (a size field's h^-4): one
        # evaluation per cell instead of one per quadrature point
        rho_c, grad_c = linear(origin)
        rho_c = _density_values(lambda _: rho_c, origin)
        return K.fan_sums_linear(*args, f64(sign, dtype=np.float64), f64(rho_c),
                                 f64(grad_c[:, 0]), f64(grad_c[:, 1]), _QUAD_W, _QUAD_BARY,
                                 m)
    with _threads(ax.size):
        pts = K.fan_points(*args, f64(origin[:, 0]), f64(origin[:, 1]), _QUAD_BARY)
    rho = _density_values(density, pts)
    return K.fan_sums(*args, f64(sign, dtype=np.float64), rho, _QUAD_W, _QUAD_BARY, m)


def _density_values(density, pts: NDArray[np.float64]) -> NDArray[np.float64]:
    try:
        rho = np.asarray(density(pts), dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise OptionError(f"density must return numbers: {exc}") from None
    if rho.ndim == 0:
        rho = np.full(len(pts), float(rho))
    rho = rho.reshape(-1)
    if rho.size != len(pts):
        raise OptionError(
            f"density must return one value per point: called with {len(pts)} points, "
            f"returned {rho.size} values")
    bad = ~(np.isfinite(rho) & (rho > 0))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise OptionError(
            f"density must be finite and positive; it is {rho[i]:.6g} at "
            f"({pts[i, 0]:.9g}, {pts[i, 1]:.9g}) ({int(bad.sum())} such points)")
    return rho


def _integrate(dom: _Domain, pts: NDArray[np.float64], density=None,
               rows: NDArray[np.int64] | None = None) -> _Integrals:
    """Integrals of the clipped cells of ``pts`` (local frame, inside, distinct); with
    ``rows``, of those cells only (the others are zero; all sites shape the cells)."""
    n = len(pts)
    args, order, tree = _kernel_args(dom, pts)
    sx, sy = args[0], args[1]
    site = np.column_stack([sx, sy])  # bucket order
    inv = np.empty(n, np.int64)
    inv[order] = np.arange(n)
    todo = np.arange(n, dtype=np.int64) if rows is None else np.sort(inv[rows])
    if density is None:
        mom = np.zeros((n, 4))
        m, touch, *_ = _run(args, todo, 0, tree)
        mom[todo] = m
        cand = todo[touch] if not dom.convex else np.zeros(0, np.int64)
        if cand.size:
            _, _, vptr, px, py = _run(args, cand, _WIDTH, tree)
            row, ax, ay, bx, by, sg = _pieces(dom, site[cand], vptr, px, py)
            mom[cand] = _edge_moments(row, ax, ay, bx, by, sg, cand.size)
        quad = mom
    else:
        mom = np.zeros((n, 4))
        quad = np.zeros((n, 4))
        cand_all = []
        for lo in range(0, todo.size, _CHUNK):
            cells = todo[lo:lo + _CHUNK]
            m, touch, vptr, px, py = _run(args, cells, _WIDTH, tree)
            if dom.convex:
                touch[:] = False
            row, ax, ay, bx, by = _polygon_edges(vptr, px, py)
            keep = ~touch[row]
            sg = np.ones(keep.sum())
            row, ax, ay, bx, by = row[keep], ax[keep], ay[keep], bx[keep], by[keep]
            cand = np.flatnonzero(touch)
            if cand.size:
                counts = np.diff(vptr)[cand]
                cptr = np.concatenate([[0], np.cumsum(counts)])
                sel = np.repeat(vptr[cand] - cptr[:-1], counts) + np.arange(cptr[-1])
                prow, pax, pay, pbx, pby, psg = _pieces(dom, site[cells[cand]], cptr,
                                                        px[sel], py[sel])
                m[cand] = _edge_moments(prow, pax, pay, pbx, pby, psg, cand.size)
                prow = cand[prow]
                row = np.concatenate([row, prow])
                ax, ay = np.concatenate([ax, pax]), np.concatenate([ay, pay])
                bx, by = np.concatenate([bx, pbx]), np.concatenate([by, pby])
                sg = np.concatenate([sg, psg])
                cand_all.append(cells[cand])
            mom[cells] = m
            origin = site[cells] + dom.c0
            quad[cells] = _edge_quadrature(row, ax, ay, bx, by, sg, cells.size, origin,
                                           density)
        cand = np.concatenate(cand_all) if cand_all else np.zeros(0, np.int64)
    mom, quad = mom[inv], quad[inv]
    return _Integrals(area=mom[:, 0], mass=quad[:, 0], m1=quad[:, 1:3].copy(), j=quad[:, 3],
                      num_clipped=int(cand.size))


# ------------------------------------------------------------------------- public energy
def cvt_energy_2d(sites: ArrayLike, boundary, *, density: Density | None = None
                  ) -> tuple[float, NDArray[np.float64], dict[str, Any]]:
    """CVT (centroidal) energy of sites in a polygon, its gradient, and the cells' moments.

    ``E = sum_i ∫_{V_i} rho(x) |x - s_i|^2 dx`` over the clipped Voronoi cells ``V_i`` of
    the sites (the cells of :func:`pebigrid.clipped_pebi_2d`), computed exactly (cell by
    cell in a compiled kernel, without building the grid), and ``dE/ds_i = 2 m_i (s_i -
    c_i)`` with ``m_i`` the mass and ``c_i`` the mass centroid of cell ``i``.

    Parameters
    ----------
    sites : (n, 2) array_like of float [m]
        Distinct points inside the boundary (on it counts as inside).
    boundary : (k, 2) array_like of float [m], or shapely.Polygon
        Simple polygon, convex or not, either orientation; a shapely Polygon may have holes.
    density : callable, optional
        ``density(xy) -> (m,)`` for ``(m, 2)`` points [m], finite and positive (any
        unit, written ``rho`` below), vectorised; default ``rho = 1``.  It is integrated
        by a 7-point degree-5 rule on the triangles fanned from each site (exact for
        constant and polynomial densities up to degree 3) and evaluated only inside the
        domain's convex hull.

    Returns
    -------
    energy : float [rho · m^4]
    gradient : (n, 2) ndarray of float [rho · m^3]
        ``dE/ds``, rows in the order of ``sites``.
    info : dict
        ``mass`` (n,) [rho · m^2], ``area`` (n,) [m^2], ``centroids`` (n, 2) [m] (mass
        centroids), ``cell_energy`` (n,) [rho · m^4] and ``num_cells_clipped_by_domain``
        (cells intersected with a non-convex domain by GEOS).  Where a non-convex boundary
        cuts a Voronoi cell into pieces, the pieces are integrated together.

    Raises
    ------
    InvalidGeometryError
        Malformed boundary or sites (shape, NaN), a site outside the boundary, two sites
        closer than 1e-9 times the boundary's bounding-box diagonal, or a density that is
        not callable or returns non-positive, NaN or wrongly shaped values.

    See Also
    --------
    cpg_2d : minimises this energy.
    MRST ``upr``'s ``CPG2D`` evaluates it through the clipped grid each iteration.

    Notes
    -----
    One evaluation costs a fraction of one :func:`pebigrid.clipped_pebi_2d` of the same
    sites (see ``benchmarks/bench_cvt.py``).

    Examples
    --------
    >>> import numpy as np
    >>> square = [[0, 0], [1, 0], [1, 1], [0, 1]]
    >>> e, g, info = cvt_energy_2d([[0.5, 0.5]], square)
    >>> round(e, 12), bool(np.all(g == 0)), info["area"].tolist()
    (0.166666666667, True, [1.0])
    >>> e, g, _ = cvt_energy_2d([[0.25, 0.5], [0.75, 0.5]], square)
    >>> round(e, 12), bool(np.allclose(g, 0))
    (0.104166666667, True)
    """
    dom = _Domain(boundary)
    xy = as_points(sites)
    _check_density(density)
    if len(xy) == 0:
        raise InvalidGeometryError("sites must contain at least one point, got none")
    pts = xy - dom.c0
    _check_inside(dom, pts, xy, "sites")
    _check_distinct(dom, pts, lambda i: f"site {i}")
    r = _integrate(dom, pts, density)
    grad = -2.0 * r.m1
    with np.errstate(invalid="ignore", divide="ignore"):
        cent = xy + r.m1 / r.mass[:, None]
    info = dict(mass=r.mass, area=r.area, centroids=cent, cell_energy=r.j,
                num_cells_clipped_by_domain=r.num_clipped)
    return r.energy, grad, info


# ------------------------------------------------------------------------- feasibility
class _Feasible:
    """Projection of free sites (local frame) into the domain and out of circles."""

    def __init__(self, dom: _Domain, circles):
        self.dom = dom
        self.centres = None
        self.classes = []
        if circles is not None:
            cen, rad = circles
            self.centres = cen
            self.target = rad * (1.0 + CIRCLE_MARGIN)
            # circles grouped by radius (a factor 2 per group), one KD-tree each: the
            # ball searches then stay local where graded circles range over decades
            if len(rad):
                order = np.argsort(self.target, kind="stable")
                t = self.target[order]
                group = np.floor(np.log2(t / t[0])).astype(np.int64)
                for k in np.unique(group):
                    idx = order[group == k]
                    self.classes.append((idx, float(self.target[idx].max()),
                                         cKDTree(cen[idx])))

    def circle_violations(self, p: NDArray[np.float64]):
        """Rows of ``p`` inside some inflated circle, the circle violated most, and the
        distance to its centre."""
        empty = np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
        if not self.classes or len(p) == 0:
            return empty
        parts = []
        for idx, rmax, tree in self.classes:
            # the nearest few circles of the class (radii within a factor 2: a site inside
            # more than eight of them is inside one of its eight nearest)
            # (only the points with a centre of the class within reach: most have none)
            d1, _ = tree.query(p, k=1, distance_upper_bound=rmax,
                               workers=query_workers(len(p)))
            near = np.flatnonzero(d1 < rmax)
            if near.size == 0:
                continue
            k = min(8, idx.size)
            d, j = tree.query(p[near], k=k, distance_upper_bound=rmax,
                              workers=query_workers(near.size))
            d = d.reshape(near.size, k)
            j = j.reshape(near.size, k)
            who, col = np.nonzero(d < rmax)
            parts.append((near[who], idx[j[who, col]]))
        if not parts:
            return empty
        who = np.concatenate([w for w, _ in parts])
        circ = np.concatenate([c for _, c in parts])
        dist = np.hypot(*(p[who] - self.centres[circ]).T)
        viol = self.target[circ] * (1.0 - 1e-12) - dist
        hit = viol > 0
        who, circ, dist, viol = who[hit], circ[hit], dist[hit], viol[hit]
        if who.size == 0:
            return empty
        o = np.lexsort((circ, -viol, who))  # per site: largest violation, then lowest circle
        who, circ, dist = who[o], circ[o], dist[o]
        first = np.r_[True, who[1:] != who[:-1]]
        return who[first], circ[first], dist[first]

    def infeasible(self, p: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Rows of ``p`` outside the domain or inside an inflated circle."""
        bad = ~self.dom.inside(p)
        who, _, _ = self.circle_violations(p)
        bad[who] = True
        return bad

    def __call__(self, x: NDArray[np.float64], prev: NDArray[np.float64]) -> NDArray[np.float64]:
        """Feasible version of ``x`` (rows that cannot be made feasible return to
        ``prev``, which must be feasible)."""
        x = x.copy()
        for _ in range(_PROJECTION_ROUNDS):
            changed = False
            out = np.flatnonzero(~self.dom.inside(x))
            if out.size:
                changed = True
                q = self.dom.nearest_on_boundary(x[out])
                ok = self.dom.inside(q)
                x[out] = np.where(ok[:, None], q, prev[out])
            who, circ, dist = self.circle_violations(x)
            if who.size:
                changed = True
                c = self.centres[circ]
                v = x[who] - c
                zero = dist == 0
                if zero.any():  # exactly on a centre: push away along where it came from
                    v[zero] = prev[who[zero]] - c[zero]
                    nz = np.hypot(*v.T)
                    v[zero & (nz == 0)] = (1.0, 0.0)
                vn = np.hypot(*v.T)
                x[who] = c + v * (self.target[circ] / vn)[:, None]
            if not changed:
                return x
        bad = self.infeasible(x)
        x[bad] = prev[bad]
        return x


# ------------------------------------------------------------------------- optimiser
def _as_circles(forbidden_circles, dom: _Domain):
    if forbidden_circles is None:
        return None
    try:
        cen, rad = forbidden_circles
    except (TypeError, ValueError):
        raise InvalidGeometryError(
            "forbidden_circles must be a pair (centres (k, 2), radii (k,))") from None
    cen = as_points(cen, "forbidden circle centres") if np.size(cen) else np.zeros((0, 2))
    try:
        rad = np.asarray(rad, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidGeometryError(f"forbidden circle radii must be numbers: {exc}") from None
    rad = np.broadcast_to(rad, (len(cen),)).copy() if rad.ndim == 0 else rad.reshape(-1)
    if rad.shape != (len(cen),):
        raise InvalidGeometryError(
            f"forbidden_circles: {len(cen)} centres but {rad.size} radii")
    bad = ~(np.isfinite(rad) & (rad > 0))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InvalidGeometryError(
            f"forbidden circle radii must be finite and positive; radius {i} is {rad[i]:.6g}")
    return cen - dom.c0, rad


def _random_sites(n: int, dom: _Domain, feas: _Feasible, seed) -> NDArray[np.float64]:
    rng = random_generator(0 if seed is None else seed)
    lo = dom.hull.xy.min(axis=0)
    hi = dom.hull.xy.max(axis=0)
    frac = dom.bnd.area / float(np.prod(hi - lo))
    out = []
    have = 0
    for _ in range(1000):
        if have >= n:
            break
        m = int(1.2 * (n - have) / frac) + 16
        p = lo + (hi - lo) * rng.random((m, 2))
        keep = dom.inside(p)
        p = p[keep]
        who, _, _ = feas.circle_violations(p)
        ok = np.ones(len(p), bool)
        ok[who] = False
        out.append(p[ok])
        have += int(ok.sum())
    if have < n:
        raise InvalidGeometryError(
            f"could not place {n} random sites in the domain outside the forbidden circles")
    return np.vstack(out)[:n]


def _lloyd_targets(x, r: _Integrals, nfix: int, feas: _Feasible):
    """Mass centroids ``c`` of the free cells, their feasible versions ``P(c)`` and the rows
    where the two differ (a constraint stops the Lloyd step)."""
    c = x + r.m1[nfix:] / r.mass[nfix:, None]
    blocked = np.flatnonzero(feas.infeasible(c))
    pc = c.copy()
    if blocked.size:
        pc[blocked] = feas(c[blocked], x[blocked])
    return c, pc, blocked


def _lbfgs_step(x, E, g, r: _Integrals, nfix: int, mem: list, feas: _Feasible, evaluate,
                targets):
    """One projected L-BFGS iteration (:func:`~pebigrid.optimize._lbfgs.lbfgs_step`);
    returns ``(x_new, integrals)`` or None when no step length lowers the energy.

    Sites whose Lloyd target ``c_i`` is infeasible (in a forbidden circle, or outside a
    non-convex domain) form the active set: they take the projected Lloyd step
    ``P(c_i) - s_i`` and are left out of the quasi-Newton model, as in projected Newton
    methods; the others take the L-BFGS direction.
    """
    dinv = np.repeat(0.5 / r.mass[nfix:], 2).reshape(-1, 2)
    _, pc, blocked = targets
    return lbfgs_step(x, E, g, dinv, mem, project=feas, evaluate=evaluate,
                      gradient=lambda rt: -2.0 * rt.m1[nfix:], memory=_MEMORY,
                      max_backtrack=_MAX_BACKTRACK, armijo=_ARMIJO, blocked=blocked,
                      blocked_step=pc[blocked] - x[blocked])


def cpg_2d(sites: ArrayLike | int, boundary, *, fixed_points: ArrayLike | None = None,
           density: Density | None = None, max_iter: int = 300, tol: float = 1e-6,
           method: Literal["lbfgs", "lloyd"] = "lbfgs", forbidden_circles=None,
           callback: Callback | None = None, seed: int | None = None) -> Grid:
    """Centroidal PEBI grid: move the sites until they sit on their cells' mass centroids.

    Minimises the CVT energy (:func:`cvt_energy_2d`) over the free ``sites`` with the
    ``fixed_points`` held in place, by L-BFGS (default) or Lloyd iteration, and returns the
    clipped PEBI grid (:func:`pebigrid.clipped_pebi_2d`) of the final sites.

    Parameters
    ----------
    sites : (n, 2) array_like of float [m], or int
        Starting positions of the free sites, inside the boundary and outside the
        forbidden circles; or a number of sites placed uniformly at random (from ``seed``).
    boundary : (k, 2) array_like of float [m], or shapely.Polygon
        Simple polygon, convex or not, either orientation; a shapely Polygon may have holes.
    fixed_points : (m, 2) array_like of float [m], optional
        Sites that never move (e.g. the fault sites of :func:`pebigrid.surface_sites_2d`),
        inside the boundary.  They come first in the site list of the result, bit for bit
        as given, then the free sites: ``G.sites[G.site_index == i]`` is fixed point ``i``
        for ``i < m`` and free site ``i - m`` otherwise.
    density : callable, optional
        ``density(xy) -> (k,)``, finite and positive [any unit]; cells come out smaller where
        it is larger (size roughly ``density ** -1/4``).  Default: uniform.
    max_iter : int, default 300
        Iterations (L-BFGS steps or Lloyd updates); 0 returns the grid of the given sites.
    tol : float, default 1e-6
        Stop (``converged``) when the mean over the free sites of ``|P(c_i) - s_i|`` is at
        most ``tol`` times the free cells' mean diameter, ``c_i`` the mass centroid and
        ``P`` the projection onto the feasible set (so ``|c_i - s_i|`` for every site no
        constraint stops; a site held at a forbidden circle counts by what it could still
        move).
    method : {"lbfgs", "lloyd"}, default "lbfgs"
        L-BFGS with a projected backtracking line search (the energy never increases), or
        plain Lloyd iteration ``s_i <- c_i`` (projected; monotone unless a projection
        acts).  See the module docstring for the details.
    forbidden_circles : tuple ((k, 2) array_like, (k,) array_like) of float [m], optional
        ``(centres, radii)``: free sites stay at least ``(1 + CIRCLE_MARGIN)`` radii from
        every centre (pass ``(F.vertices, F.radii)`` of :func:`pebigrid.surface_sites_2d`
        so the fault faces stay exact).  After every step a site inside goes radially out
        to that radius; starting sites strictly inside a circle are an error.
    callback : callable, optional
        ``callback(iteration, energy, grad_norm)`` after every iteration (1-based; energy
        [rho · m^4], norm of the free sites' gradient [rho · m^3]).  Returning True stops.
    seed : int, optional
        Seed of the random starting sites when ``sites`` is a count (default 0); unused
        otherwise.  The same input, options and seed give bit-identical output.

    Returns
    -------
    Grid
        ``clipped_pebi_2d`` of the fixed, then the free sites.  ``G.info["cvt"]`` holds

        * ``method``, ``iterations``, ``evaluations`` (energy + gradient evaluations,
          line-search trials included), ``converged`` (the ``tol`` test held) and
          ``stop_reason`` (``"converged"``, ``"max_iter"``, ``"callback"``,
          ``"line search failed"``: no step lowers the energy, round-off at convergence);
        * ``energies``, ``gradient_norms``, ``evaluation_counts`` (evaluations so far):
          lists, the start then after every iteration;
        * ``num_fixed``, ``num_free``;
        * ``free_mean_offset``, ``free_max_offset``: mean and max of ``|c_i - s_i|`` over
          the free sites over the free cells' mean diameter; ``fixed_mean_offset``,
          ``fixed_max_offset`` the same for the fixed sites and cells (None without fixed
          points).  A cell's diameter is taken as ``sqrt(4 area / pi)``, a lower bound of
          its true diameter (isodiametric inequality), so the offsets are upper bounds;
        * ``free_mean_projected_offset``: the quantity ``tol`` bounds;
          ``num_free_blocked``: free sites whose Lloyd target is infeasible (held by a
          constraint) at the end;
        * ``num_cells_clipped_by_domain`` (last evaluation), ``site_order``,
          ``num_sites_without_cell`` (0 unless ``clipped_pebi_2d`` merged two sites).

    Raises
    ------
    InvalidGeometryError
        Malformed boundary, sites, fixed points or circles (shape, NaN); a site or fixed
        point outside the boundary; coincident sites; a free site inside a forbidden
        circle; ``max_iter`` not a non-negative integer; ``tol`` negative or NaN; an
        unknown ``method``; a ``density`` or ``callback`` that is not callable; density
        values that are not finite and positive.

    See Also
    --------
    cvt_energy_2d : the energy and gradient.
    MRST ``upr``'s ``CPG2D`` (its default ``maxIt`` is 40; here 300 with a tolerance).

    Notes
    -----
    Every iteration costs one energy evaluation in most steps (a fraction of one
    ``clipped_pebi_2d``), more when the line search backtracks.  Fixed sites cannot all
    sit on their centroids (a mirror pair of fault sites has two degrees of freedom and
    four centroid conditions), hence their offsets are reported separately.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(1)
    >>> G = cpg_2d(rng.random((40, 2)), [[0, 0], [1, 0], [1, 1], [0, 1]], max_iter=100)
    >>> G.num_cells, G.info["cvt"]["free_mean_offset"] < 1e-3
    (40, True)
    >>> e = G.info["cvt"]["energies"]
    >>> all(b <= a for a, b in zip(e, e[1:]))
    True
    """
    return optimize_sites_2d(sites, boundary, fixed_points=fixed_points, density=density,
                max_iter=max_iter, tol=tol, method=method,
                forbidden_circles=forbidden_circles, callback=callback, seed=seed)


def optimize_sites_2d(sites, boundary, *, fixed_points=None, density=None, max_iter=300, tol=1e-6,
         method="lbfgs", forbidden_circles=None, callback=None, seed=None,
         sites_only=False, active_fixed=None):
    """:func:`cpg_2d`; with ``sites_only`` it returns ``(free sites, info)`` instead of
    the grid, and with ``active_fixed`` (indices of fixed points) only those fixed cells
    and the free ones are integrated -- the others shape the cells but are far enough
    from every free site that their energy does not change (the builders' graded
    backgrounds: a band of free sites in a large lattice)."""
    from ..voronoi.clipped_2d import clipped_pebi_2d

    dom = _Domain(boundary)
    tol = check_cvt_options(max_iter, tol, method, callback)
    _check_density(density)
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))):
        raise OptionError(f"seed must be an integer or None, got {seed!r}")
    fixed_user = (as_points(fixed_points, "fixed_points") if fixed_points is not None
                  and np.size(fixed_points) else np.zeros((0, 2)))
    circles = _as_circles(forbidden_circles, dom)
    feas = _Feasible(dom, circles)
    if isinstance(sites, numbers.Integral) and not isinstance(sites, bool):
        if sites < 0:
            raise InvalidGeometryError(f"a number of sites must be >= 0, got {sites!r}")
        x = _random_sites(int(sites), dom, feas, seed)
        free_user = x + dom.c0
    else:
        free_user = as_points(sites)
        x = free_user - dom.c0
    nfix, nfree = len(fixed_user), len(x)
    if nfix + nfree == 0:
        raise InvalidGeometryError("no sites: give sites and/or fixed_points")
    fixed = fixed_user - dom.c0
    _check_inside(dom, fixed, fixed_user, "fixed points")
    _check_inside(dom, x, free_user, "sites")
    _check_distinct(dom, np.vstack([fixed, x]),
                    lambda i: f"fixed point {i}" if i < nfix else f"site {i - nfix}")
    if circles is not None:
        cen, rad = circles
        who, circ, dist = feas.circle_violations(x)
        strict = dist < rad[circ]
        if strict.any():
            k = int(np.flatnonzero(strict)[0])
            i, c = int(who[k]), int(circ[k])
            raise InvalidGeometryError(
                f"{int(strict.sum())} site(s) lie inside a forbidden circle; first: site {i} "
                f"at ({free_user[i, 0]:.9g}, {free_user[i, 1]:.9g}) is {dist[k]:.6g} from the "
                f"centre of circle {c} (radius {rad[c]:.6g}); remove them first "
                "(pebigrid.remove_conflict_points)")
        x = feas(x, x)  # sites in the margin ring go out to it

    x_start = x.copy()
    evals = 0
    # (internal: only these fixed sites' cells are integrated -- the ones next to the free
    # sites; the others still shape the cells but cannot change their energy)
    active = None if active_fixed is None else np.concatenate(
        [np.asarray(active_fixed, np.int64), nfix + np.arange(nfree)])

    def evaluate(xf):
        nonlocal evals
        evals += 1
        return _integrate(dom, np.vstack([fixed, xf]), density, active)

    def offsets(r: _Integrals, rows: slice):
        if active is not None:
            idx = np.arange(nfix + nfree)[rows]
            rows = idx[np.isin(idx, active)]
        off = np.hypot(*(r.m1[rows] / r.mass[rows, None]).T)
        diam = np.sqrt(4.0 * r.area[rows] / np.pi)
        if off.size == 0:
            return None, None
        scale = float(np.mean(diam))
        return float(np.mean(off)) / scale, float(np.max(off)) / scale

    free_rows = slice(nfix, nfix + nfree)
    state = {}

    def measure(x, r: _Integrals) -> float:
        """Mean |P(c_i) - s_i| of the free sites over their mean diameter (the Lloyd
        targets are kept for the next step)."""
        state["targets"] = targets = _lloyd_targets(x, r, nfix, feas)
        if nfree == 0:
            state["off"] = 0.0
        else:
            diam = float(np.mean(np.sqrt(4.0 * r.area[free_rows] / np.pi)))
            state["off"] = float(np.mean(np.hypot(*(targets[1] - x).T))) / diam
        return state["off"]

    def step(x, r, E, g, mem):
        targets = state["targets"]
        if method == "lloyd":
            return targets[1], evaluate(targets[1])
        moved = _lbfgs_step(x, E, g, r, nfix, mem, feas, evaluate, targets)
        return "line search failed" if moved is None else moved

    x, r, stop, it, energies, gnorms, counts = iterate(
        x, evaluate(x), step=step, measure=measure, gradient=lambda r: -2.0 * r.m1[nfix:],
        max_iter=max_iter, tol=tol, callback=callback, evaluations=lambda: evals)
    info = cvt_report(method=method, iterations=it, evaluations=evals, stop=stop,
                      energies=energies, gradient_norms=gnorms, evaluation_counts=counts,
                      num_fixed=nfix, num_free=nfree, free=offsets(r, free_rows),
                      fixed=offsets(r, slice(0, nfix)),
                      free_mean_projected_offset=state["off"],
                      num_free_blocked=int(state["targets"][2].size))
    info["num_cells_clipped_by_domain"] = r.num_clipped
    moved = np.any(x != x_start, axis=1)
    free_out = np.where(moved[:, None], x + dom.c0, free_user)
    if sites_only:
        return free_out, info
    all_sites = np.vstack([fixed_user, free_out])
    G = clipped_pebi_2d(all_sites, dom.boundary_input)
    # 0 unless clipped_pebi_2d merged sites (none closer than its duplicate_tol arrive)
    info["num_sites_without_cell"] = int(len(all_sites) - np.unique(G.site_index).size)
    return dataclasses.replace(G, _info=dict(G.info, cvt=info))
