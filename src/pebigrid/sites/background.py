"""Background sites that follow a size field: nested lattices, evenly thinned.

Level ``k`` is a lattice of spacing ``s_k = s_0 / 2^k`` (triangular -- each site has six
neighbours at ``s_k``, the hexagonal cells of a PEBI grid -- or square, the Cartesian
cells of a composite grid).  A point of level ``k`` is used where the size field lies in
``[s_k, 2 s_k)``, and kept there with probability ``(s_k / h)^2`` so the local density of
sites is that of a lattice of spacing ``h``.  The thinning is an ordered dither (a Bayer
matrix on the lattice indices), not random: at a constant probability the kept points are
spread evenly, so the centroidal optimisation that follows has little to do.  Where the
field is the requested size the sites are the level-0 lattice itself, exactly.

Nothing here is random: the same field and origin give the same sites, bit for bit.
"""

from __future__ import annotations

import numpy as np
import shapely
from numpy.typing import NDArray

from .size_field import SizeField

__all__ = ["BackgroundSites", "lattice_sites"]

# 8 x 8 Bayer (ordered dither) thresholds, in (0, 1)
_B2 = np.array([[0, 2], [3, 1]])
_B4 = np.block([[4 * _B2, 4 * _B2 + 2], [4 * _B2 + 3, 4 * _B2 + 1]])
_B8 = np.block([[4 * _B4, 4 * _B4 + 2], [4 * _B4 + 3, 4 * _B4 + 1]])
_DITHER = (_B8 + 0.5) / 64.0

_MAX_LEVELS = 40


class BackgroundSites:
    """Sites of :func:`lattice_sites`.

    Attributes
    ----------
    points : (n, 2) float [m]
    size : (n,) float [m]
        The size field at every point.
    regular : (n,) bool
        Points of an unthinned level-0 lattice (the field is the requested size there):
        already centroidal, they need no optimisation.
    level : (n,) int
        Lattice level of every point (spacing ``s_0 / 2^level``).
    """

    def __init__(self, points, size, regular, level):
        self.points = points
        self.size = size
        self.regular = regular
        self.level = level

    def select(self, keep: NDArray[np.bool_]) -> BackgroundSites:
        return BackgroundSites(self.points[keep], self.size[keep], self.regular[keep],
                               self.level[keep])

    def free(self, constraint_sites, polygon=None, reach: float = 2.5) -> NDArray[np.bool_]:
        """Points the centroidal optimisation should move: those of thinned or mixed
        lattices (not :attr:`regular`, or next to a point of another level), those within
        ``reach`` local sizes of a constraint site or of such a point, and, given a
        ``polygon``, those within ``reach`` sizes of its boundary (clipped cells)."""
        from scipy.spatial import cKDTree

        n = len(self.points)
        free = ~self.regular
        levels = np.unique(self.level)
        if n > 1 and levels.size > 1:
            # next to a point of another level (only points near a finer level can be)
            fine = self.level > levels[0]
            d, _ = cKDTree(self.points[fine]).query(
                self.points, distance_upper_bound=1.5 * float(self.size.max()) * _WITHIN ** 2)
            cand = np.flatnonzero(d <= 1.5 * self.size * _WITHIN)
            k = min(7, n)
            d, j = cKDTree(self.points).query(self.points[cand], k=k)
            near = d <= 1.5 * self.size[cand, None] * _WITHIN
            free[cand] |= (near & (self.level[j] != self.level[cand, None])).any(axis=1)
        seeds = [np.asarray(constraint_sites, float).reshape(-1, 2), self.points[free]]
        seeds = np.vstack(seeds)
        if len(seeds):
            d, _ = cKDTree(seeds).query(self.points)
            free |= d <= reach * self.size * _WITHIN
        if polygon is not None and n:
            d = shapely.distance(polygon.boundary, shapely.points(self.points))
            free |= d <= reach * self.size * _WITHIN
        return free


def _quadtree(polygon, field_, s0, origin, levels, aspect):
    """Cell centres of a quadtree whose cells are no larger than the field at their
    centre (cells ``s0`` by ``aspect * s0`` at level 0, origin at a cell centre)."""
    x0, y0, x1, y1 = polygon.bounds
    wx, wy = s0, aspect * s0
    nx0 = int(np.floor((x0 - origin[0]) / wx)) - 1
    nx1 = int(np.ceil((x1 - origin[0]) / wx)) + 1
    ny0 = int(np.floor((y0 - origin[1]) / wy)) - 1
    ny1 = int(np.ceil((y1 - origin[1]) / wy)) + 1
    X, Y = np.meshgrid(origin[0] + wx * np.arange(nx0, nx1 + 1),
                       origin[1] + wy * np.arange(ny0, ny1 + 1))
    c = np.column_stack([X.ravel(), Y.ravel()])
    # cells that meet the domain
    boxes = shapely.box(c[:, 0] - wx / 2, c[:, 1] - wy / 2, c[:, 0] + wx / 2,
                        c[:, 1] + wy / 2)
    c = c[shapely.intersects(polygon, boxes)]
    out, sizes, regular, level = [], [], [], []
    for k in range(levels + 1):
        h = field_(c)
        split = (h < max(wx, wy) * (1 - 1e-9)) if k < levels else np.zeros(len(c), bool)
        leaf = c[~split]
        inside = _inside(polygon, leaf, 1e-9 * min(wx, wy))
        out.append(leaf[inside])
        sizes.append(h[~split][inside])
        regular.append(np.full(int(inside.sum()), k == 0))
        level.append(np.full(int(inside.sum()), k))
        qx, qy = 0.25 * wx, 0.25 * wy
        c = np.vstack([c[split] + [dx, dy] for dy in (-qy, qy) for dx in (-qx, qx)]) \
            if split.any() else np.zeros((0, 2))
        wx, wy = 0.5 * wx, 0.5 * wy
        if len(c) == 0:
            break
    return BackgroundSites(np.vstack(out), np.concatenate(sizes), np.concatenate(regular),
                           np.concatenate(level))


def _basis(kind: str, s: float):
    if kind == "hex":
        return np.array([s, 0.0]), np.array([0.5 * s, 0.5 * np.sqrt(3.0) * s])
    return np.array([s, 0.0]), np.array([0.0, s])


#: "Within a distance" on a lattice, whose distances are round multiples of the spacing
#: (a cell centre 2.5 cells from a box edge): with a relative margin, so that round-off
#: in local or in map coordinates does not decide.
_WITHIN = 1 + 1e-9


def _inside(polygon, p, margin):
    """Points of ``p`` inside ``polygon`` by more than ``margin``: a lattice point on the
    outline (a domain whose width is a multiple of the spacing) is outside in every
    frame, not inside or outside as round-off in local or map coordinates falls."""
    inner = polygon.buffer(-margin, join_style="mitre") if margin > 0 else polygon
    if inner.is_empty:
        inner = polygon
    return shapely.contains_xy(inner, p[:, 0], p[:, 1])


def _indices_in_box(kind, s, origin, lo, hi):
    """Lattice indices ``(i, j)`` of the points of spacing ``s`` in the box ``[lo, hi]``."""
    a1, a2 = _basis(kind, s)
    j0 = int(np.floor((lo[1] - origin[1]) / a2[1])) - 1
    j1 = int(np.ceil((hi[1] - origin[1]) / a2[1])) + 1
    j = np.arange(j0, j1 + 1)
    shift = j * a2[0]
    i0 = np.floor((lo[0] - origin[0] - shift) / s).astype(np.int64) - 1
    i1 = np.ceil((hi[0] - origin[0] - shift) / s).astype(np.int64) + 1
    cnt = i1 - i0 + 1
    jj = np.repeat(j, cnt)
    ii = np.repeat(i0, cnt) + np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    return np.column_stack([ii, jj])


def _points(kind, s, origin, ij):
    a1, a2 = _basis(kind, s)
    return origin + ij[:, :1] * a1 + ij[:, 1:] * a2


def _candidates(kind, s, origin, centres, radii):
    """Lattice indices of the points of spacing ``s`` within ``radii`` of ``centres``
    (deduplicated, sorted)."""
    if len(centres) == 0:
        return np.zeros((0, 2), np.int64)
    a1, a2 = _basis(kind, s)
    out = []
    # group the balls into boxes of about 64 x 64 lattice cells to bound the work
    cell = 64.0 * s
    # (boxes counted from the lattice's origin: the same groups in any frame)
    key = np.floor((centres - origin) / cell).astype(np.int64)
    order = np.lexsort((key[:, 1], key[:, 0]))
    key, centres, radii = key[order], centres[order], radii[order]
    start = np.flatnonzero(np.r_[True, (key[1:] != key[:-1]).any(axis=1)])
    stop = np.r_[start[1:], len(key)]
    for a, b in zip(start, stop):
        c, r = centres[a:b], radii[a:b]
        lo = (c - r[:, None]).min(axis=0)
        hi = (c + r[:, None]).max(axis=0)
        ij = _indices_in_box(kind, s, origin, lo, hi)
        p = _points(kind, s, origin, ij)
        # inside some ball of the group
        from scipy.spatial import cKDTree

        # (every ball, not the nearest few centres': the larger balls of a group
        # reach beyond its nearest centres)
        pairs = cKDTree(p).sparse_distance_matrix(cKDTree(c), float(r.max()),
                                                  output_type="ndarray")
        inside = np.zeros(len(p), bool)
        inside[pairs["i"][pairs["v"] <= r[pairs["j"]] * _WITHIN]] = True
        out.append(ij[inside])
    ij = np.vstack(out)
    return np.unique(ij, axis=0)


def lattice_sites(polygon: shapely.Polygon, field_: SizeField, spacing: float, *,
                  kind: str = "hex", origin=None, aspect: float = 1.0) -> BackgroundSites:
    """Sites inside ``polygon`` whose spacing follows ``field_``.

    Parameters
    ----------
    polygon : shapely.Polygon
        The domain.
    field_ : SizeField
        The size field; where it equals ``spacing`` the sites form the level-0 lattice.
    spacing : float [m]
        Spacing of the coarsest level (the requested cell size).
    kind : {"hex", "square"}
        Triangular lattice (hexagonal cells) or square lattice (Cartesian cells, sites at
        the cell centres of a grid starting at ``origin``).
    origin : (2,) float [m], optional
        A lattice point of level 0 (default: the lower-left corner of the polygon's
        bounding box, shifted by half a cell for square lattices).
    aspect : float, default 1
        Square lattices only: cell height over width (``spacing`` is the width); a cell
        is split while its larger side exceeds the field at its centre.

    Returns
    -------
    BackgroundSites
    """
    x0, y0, x1, y1 = polygon.bounds
    s0 = float(spacing)
    if origin is None:
        origin = np.array([x0, y0]) + (0.5 * s0 * np.array([1.0, aspect])
                                       if kind == "square" else 0.0)
    origin = np.asarray(origin, dtype=float)
    hmin = float(field_.sizes.min()) if field_.sizes.size else s0
    top = s0 * max(1.0, float(aspect)) if kind == "square" else s0
    levels = int(np.clip(np.ceil(np.log2(top / hmin) + 1e-9), 0, _MAX_LEVELS))
    if kind == "square":
        return _quadtree(polygon, field_, s0, origin, levels, float(aspect))
    pts, sizes, regular, level = [], [], [], []
    g = field_.gradation
    for k in range(levels + 1):
        s = s0 / 2.0 ** k
        if k == 0:
            ij = _indices_in_box(kind, s, origin, np.array([x0, y0]), np.array([x1, y1]))
        else:
            # where the field can be below 2 s: within (2 s - h_k) / g of a finer source
            fine = field_.sizes < 2.0 * s * (1 - 1e-9)
            ij = _candidates(kind, s, origin, field_.points[fine],
                             (2.0 * s - field_.sizes[fine]) / g + s)
        p = _points(kind, s, origin, ij)
        if len(p) == 0:
            continue
        inside = _inside(polygon, p, 1e-9 * s)
        p, ij = p[inside], ij[inside]
        h = field_(p)
        # level of every point: s_k <= h < 2 s_k (the coarsest level takes all h >= s_0,
        # the finest all h < 2 s_k).  The lattices are nested -- a point of a coarser
        # level is on every finer one -- and each point is taken at its own level only.
        # (a relative margin, so that round-off -- map coordinates -- decides alike)
        mine = (h < 2.0 * s * (1 - 1e-9)) if k > 0 else np.ones(len(p), bool)
        if k < levels:
            mine &= h >= s * (1 - 1e-9)
        p, ij, h = p[mine], ij[mine], h[mine]
        prob = np.minimum((s / h) ** 2 * (1 + 1e-9), 1.0)
        keep = _DITHER[ij[:, 0] % 8, ij[:, 1] % 8] < prob
        pts.append(p[keep])
        sizes.append(h[keep])
        regular.append(np.full(int(keep.sum()), k == 0) & (prob[keep] >= 1.0))
        level.append(np.full(int(keep.sum()), k))
    if not pts:
        return BackgroundSites(np.zeros((0, 2)), np.zeros(0), np.zeros(0, bool),
                               np.zeros(0, np.int64))
    return BackgroundSites(np.vstack(pts), np.concatenate(sizes), np.concatenate(regular),
                           np.concatenate(level))
