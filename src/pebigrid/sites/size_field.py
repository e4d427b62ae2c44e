"""The size field of a grid: the cell size wanted at every point, gradation-limited.

One field serves every stage of a conforming 2D build.  It starts from the user's request
(``cell_size`` and a size function) and is lowered by *sources*, points where the
geometry demands smaller cells -- the vertices of the 1D cells along faults and wells,
whose spacing already carries the refinements near junctions, bends, close constraints and
the boundary.  From every source the size may grow by at most ``gradation`` per unit
length (a cone), so neighbouring cells differ in size by at most a factor ``1 +
gradation``:

    h(x) = min(base(x), min_k (h_k + g |x - p_k|)).

This is the gradient-limited size function of Persson (2006) for point sources, solved
exactly: the minimum of cones is the largest function below the demands whose gradient is
at most ``g`` (in a convex domain; in a non-convex one it is a little smaller, which is
safe).  The background sites are sampled from it, the centroidal optimisation uses its
density ``h^-4``, and the conflict rules measure distances in it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from .._threads import query_workers
from ..errors import InvalidGeometryError, OptionError

__all__ = ["DEFAULT_GRADATION", "SizeField", "SizeRefinement"]

#: Default growth of the cell size per unit length (neighbouring cells differ in size by
#: at most ``1 + DEFAULT_GRADATION``).  Persson recommends 0.2-0.3; gmsh and JIGSAW
#: default to similar bounds.
DEFAULT_GRADATION = 0.25

_NEIGHBOURS = 8     # nearest sources per size class examined for every point
_CLASS_RATIO = 2.0  # size classes: sources whose sizes differ by less than this share one
_TIE = 1e-9         # relative: sizes this close are equal (rounding in map coordinates)


@dataclass(frozen=True)
class SizeRefinement:
    """Where, and why, the size field lies below the requested size.

    Attributes
    ----------
    point : (float, float) [m]
        The smallest size of a cluster of refined 1D vertices.
    size : float [m]
        The size there.
    requested : float [m]
        The size the user asked for there.
    reason : str
        What demanded it (``"junction of face_constraints[2, 5] at 21 deg"``, ...).
    """

    point: tuple
    size: float
    requested: float
    reason: str

    def as_dict(self) -> dict:
        return dict(point=self.point, size=self.size, requested=self.requested,
                    reason=self.reason)


@dataclass(frozen=True, eq=False)
class SizeField:
    """Cell size ``h(x)`` [m]: the requested size, lowered by cones around sources.

    Parameters
    ----------
    base : float or callable
        The requested size [m], or ``base(xy) -> (n,)`` sizes [m] (the user's cell size
        times a size function), vectorised.
    gradation : float
        Largest growth of the size per unit length, > 0.
    points : (k, 2) array_like of float [m]
        Sources.
    sizes : (k,) array_like of float [m]
        The size demanded at each source.

    Examples
    --------
    >>> f = SizeField(1.0, 0.25, [[0.0, 0.0]], [0.1])
    >>> f([[0.0, 0.0], [2.0, 0.0], [10.0, 0.0]]).round(3).tolist()
    [0.1, 0.6, 1.0]
    """

    base: float | Callable
    gradation: float
    points: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    sizes: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self):
        g = float(self.gradation)
        if not (np.isfinite(g) and g > 0):
            raise OptionError(f"gradation must be a positive number, got "
                                       f"{self.gradation!r}")
        pts = np.asarray(self.points, dtype=float).reshape(-1, 2)
        hs = np.asarray(self.sizes, dtype=float).reshape(-1)
        if len(pts) != len(hs) or not np.all(np.isfinite(hs) & (hs > 0)):
            raise InvalidGeometryError("size sources need one finite positive size each")
        object.__setattr__(self, "gradation", g)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "sizes", hs)
        object.__setattr__(self, "_classes", self._build_classes(pts, hs))

    @staticmethod
    def _build_classes(pts, hs):
        """Sources grouped by size (each group spans a factor below ``_CLASS_RATIO``),
        with a KD-tree each: the cone minimum over a group is found among its nearest
        few sources."""
        if hs.size == 0:
            return []
        order = np.argsort(hs, kind="stable")
        lo = hs[order[0]]
        out = []
        start = 0
        for k in range(1, hs.size + 1):
            if k == hs.size or hs[order[k]] >= lo * _CLASS_RATIO:
                sel = order[start:k]
                out.append((float(hs[sel].min()), cKDTree(pts[sel]), hs[sel]))
                if k < hs.size:
                    start, lo = k, hs[order[k]]
        return out

    def with_sources(self, points: ArrayLike, sizes: ArrayLike) -> SizeField:
        """A new field with more sources."""
        return SizeField(self.base, self.gradation,
                         np.vstack([self.points, np.asarray(points, float).reshape(-1, 2)]),
                         np.concatenate([self.sizes, np.asarray(sizes, float).reshape(-1)]))

    def requested(self, xy: ArrayLike) -> NDArray[np.float64]:
        """The base size (the user's request) at the points."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        if callable(self.base):
            return np.asarray(self.base(xy), dtype=float).reshape(-1)
        return np.full(len(xy), float(self.base))

    def __call__(self, xy: ArrayLike) -> NDArray[np.float64]:
        """The size at the points ``(n, 2)`` [m]."""
        return self.evaluate(xy)[0]

    def evaluate(self, xy: ArrayLike):
        """``(h, source)``: the size at the points and the source whose cone gives it
        (-1 where the requested size does)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        h = self.requested(xy)
        src = np.full(len(xy), -1, np.int64)
        if not self._classes or len(xy) == 0:
            return h, src
        g = self.gradation
        top = float(h.max())
        workers = query_workers(len(xy))
        offset = 0
        idx_all = np.argsort(self.sizes, kind="stable")
        for lo, tree, hs in self._classes:
            n = hs.size
            reach = (top - lo) / g
            if reach > 0:
                k = min(_NEIGHBOURS, n)
                d, i = tree.query(xy, k=k, distance_upper_bound=reach, workers=workers)
                d = d.reshape(len(xy), k)
                i = i.reshape(len(xy), k)
                ok = i < n
                cone = np.where(ok, hs[np.minimum(i, n - 1)] + g * d, np.inf)
                best = cone.min(axis=1)
                # a tie (within rounding) goes to the source listed first and to the
                # request, never to whichever rounding favours: the same point in local
                # and in map coordinates gets the same source, so the same gradient
                who = idx_all[offset + np.minimum(i, n - 1)]
                tied = cone <= best[:, None] * (1.0 + _TIE)
                j = np.argmin(np.where(tied, who, np.iinfo(np.int64).max), axis=1)
                better = best < h * (1.0 - _TIE)
                h = np.where(better, best, h)
                src = np.where(better, who[np.arange(len(xy)), j], src)
            offset += n
        return h, src

    def gradient(self, xy: ArrayLike):
        """``(h, grad h)`` at the points: the active cone's slope, or where the requested
        size is active, its central differences (zero for a constant request) -- the
        linear model the centroidal optimisation integrates the density with."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        h, src = self.evaluate(xy)
        grad = np.zeros_like(xy)
        on = src >= 0
        if on.any():
            v = xy[on] - self.points[src[on]]
            r = np.linalg.norm(v, axis=1)
            # at a cone's apex (within rounding) the slope is taken as 0
            grad[on] = np.where(r[:, None] > _TIE * h[on, None],
                                self.gradation * v / np.maximum(r, 1e-300)[:, None], 0.0)
        if callable(self.base) and (~on).any():
            # the requested size varies: central differences a tenth of the size apart
            p = xy[~on]
            d = 0.1 * h[~on]
            for k in (0, 1):
                e = np.zeros(2)
                e[k] = 1.0
                grad[~on, k] = (self(p + d[:, None] * e) - self(p - d[:, None] * e)) / (2 * d)
        return h, grad

    def density(self) -> Callable:
        """The CVT density ``h^-4`` (cells of a density-weighted centroidal tessellation
        in 2D have size ``density^-1/4``), as a callable that also offers the per-cell
        linear model (``site_linear(xy) -> (rho, grad rho)``) the optimiser uses."""
        return _Density(self)


class _Density:
    """``rho = h^-4`` of a :class:`SizeField`, relative to its smallest requested size (so
    values stay O(1) in any unit)."""

    def __init__(self, field_: SizeField):
        self.field = field_
        self.scale = None

    def _scale(self, h):
        if self.scale is None:
            self.scale = float(np.min(h)) if h.size else 1.0
        return self.scale

    def __call__(self, xy):
        h = self.field(xy)
        return (h / self._scale(h)) ** -4.0

    def site_linear(self, xy):
        """``(rho, grad rho)`` at the points; points passed in the previous call (the
        sites that did not move) are not evaluated again."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        z = xy[:, 0] + 1j * xy[:, 1]
        rho = np.empty(len(xy))
        grad = np.empty((len(xy), 2))
        todo = np.ones(len(xy), bool)
        cache = getattr(self, "_cache", None)
        if cache is not None and len(cache[0]):
            keys, c_rho, c_grad = cache
            at = np.minimum(np.searchsorted(keys, z), len(keys) - 1)
            hit = keys[at] == z
            rho[hit], grad[hit] = c_rho[at[hit]], c_grad[at[hit]]
            todo = ~hit
        if todo.any():
            h, gh = self.field.gradient(xy[todo])
            s = self._scale(h)
            r = (h / s) ** -4.0
            rho[todo] = r
            grad[todo] = (-4.0 * r / h)[:, None] * gh
        o = np.argsort(z)
        self._cache = (z[o], rho[o], grad[o])
        return rho, grad
