"""Force-based smoothing of a Delaunay triangulation (DistMesh): :func:`distmesh_2d`.

Method
------
Persson and Strang's DistMesh treats the edges of a Delaunay triangulation as compressed
springs and moves the points until the forces balance:

1. Fill the bounding box with an equilateral (hexagonal) lattice of spacing ``h0``; keep
   the points inside the domain (``signed_distance < geps``) and thin them by rejection,
   keeping a point with probability ``(min size / size) ** 2`` so the density follows the
   size function.  Free points closer than half the local spacing to a fixed point are
   dropped (fixed points win).
2. Triangulate (``scipy.spatial.Delaunay``) whenever some point moved more than
   ``0.1 · max(h0, its shortest edge)`` since the last triangulation (DistMesh:
   ``0.1 · h0``; the same where the size function is smallest, fewer retriangulations
   where it is large); keep the triangles whose centroid lies inside
   (``signed_distance < -geps``) and take their edges.
3. Give every edge the target length ``L0 = Fscale · size(midpoint) · sqrt(ΣL² / Σsize²)``
   (``Fscale = 1.2``: springs slightly longer than the edges, so they push) and the force
   ``F = max(L0 - L, 0)``; sum the forces at the points and move the free points by
   ``dt · F`` (``dt = 0.2``).
4. Project the points that left the domain back onto its boundary with one Newton step
   along a forward-difference gradient of the signed distance (step ``sqrt(eps) · h0``).
5. Stop when the largest move of an interior point (``signed_distance < -geps``) is below
   ``tol · h0``, or after ``max_iter`` steps.

Where this differs from the DistMesh code MRST ``upr`` ships
-------------------------------------------------------------
* Non-convergence is reported (:attr:`DistMeshResult.converged`) and warned about
  (:class:`ConvergenceWarning`); the iteration cap is ``max_iter = 500`` (upr: 200).
* Fixed points are never dropped: every fixed point given is in
  :attr:`DistMeshResult.points`, first and bit for bit; coincident fixed points and fixed
  points outside the domain are errors.
* All work happens in a local frame centred on the bounding box (map coordinates lose
  nothing); every tolerance is relative to ``h0``.
* The signed distance is evaluated only where it can matter: a free point's bound
  ``d(p) <= d(q) + |p - q|`` from its last exact evaluation at ``q`` certifies most interior
  points without a call (this assumes ``signed_distance`` is 1-Lipschitz, as a distance
  is; the final points are always checked exactly, so a function that is not still gives
  points inside the domain).
* "Retriangulate" first tries to restore the Delaunay property of the previous
  triangulation by edge flips (exact, vectorised, a few times cheaper than Qhull), and
  calls Qhull only when a triangle inside the domain has inverted or the hull has become
  reflex.  Near-cocircular quadrilaterals keep their diagonal, so the springs do not
  switch back and forth between tied triangulations.  Springs between two fixed points
  are left out (they move nothing; DistMesh lets them set the global length scale).
* ``linearize=True`` (upr's ``'linearize'``): the size function is evaluated at the
  points and averaged to the edge midpoints; its values at the fixed points are computed
  once.

References
----------
P.-O. Persson and G. Strang, "A simple mesh generator in MATLAB", SIAM Review 46(2),
329-345, 2004.  MRST ``upr`` module: ``pebiGrid2D`` and its modified ``distmesh2d``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from .._options import positive, random_generator
from ..errors import ConvergenceWarning, InvalidGeometryError, OptionError
from ..geometry.polygons import as_boundary, as_points
from ..geometry.triangulation import MovingDelaunay as _Triangulation

__all__ = [
    "ConvergenceWarning",
    "DistMeshResult",
    "distance_to_points_size",
    "distmesh_2d",
    "polygon_signed_distance",
    "rectangle_signed_distance",
]

SignedDistance = Callable[[NDArray[np.float64]], NDArray[np.float64]]
SizeFunction = Callable[[NDArray[np.float64]], NDArray[np.float64]]
Callback = Callable[[int, NDArray[np.float64], float], "bool | None"]

_FSCALE = 1.2          # target spring length / actual length (DistMesh's Fscale)
_DT = 0.2              # time step of the forward-Euler move
_TTOL = 0.1            # retriangulate after a move of _TTOL·h0
_GEPS = 1e-3           # boundary tolerance, relative to h0
_DEPS = math.sqrt(np.finfo(float).eps)   # numerical-gradient step, relative to h0
_DUPLICATE = 1e-8      # points closer than _DUPLICATE·h0 coincide
_MAX_LATTICE = 20_000_000   # points of the initial lattice
_CHUNK = 1 << 20       # lattice points evaluated per call while filling the box


@dataclass(frozen=True, eq=False)
class DistMeshResult:
    """Points and triangulation returned by :func:`distmesh_2d`.

    Attributes
    ----------
    points : (num_points, 2) ndarray of float64 [m]
        The fixed points first, in the order given and bit-for-bit unchanged, then the free
        points.  Read-only.
    num_fixed : int
        Number of fixed points (``points[:num_fixed]``).
    triangles : (num_triangles, 3) ndarray of int64
        Delaunay triangles of the final points whose centroid lies inside the domain,
        counter-clockwise, as rows of indices into ``points``.  Read-only.
    converged : bool
        True when the largest move of an interior point fell below ``tol · h0``.
    iterations : int
        Number of force steps taken.
    max_move : float
        Largest move of an interior point in the last step, relative to ``h0``
        (dimensionless; ``inf`` if no step was taken).
    stopped : bool
        True when the callback asked to stop before convergence.
    """

    points: NDArray[np.float64]
    num_fixed: int
    _triangulate: Callable[[], NDArray[np.int64]] = field(repr=False)
    converged: bool
    iterations: int
    max_move: float
    stopped: bool = False

    @property
    def triangles(self) -> NDArray[np.int64]:
        # triangulated on first use (a Qhull call the grid builders do not need)
        cached = self.__dict__.get("_triangles")
        if cached is None:
            cached = self._triangulate()
            cached.flags.writeable = False
            object.__setattr__(self, "_triangles", cached)
        return cached

    @property
    def num_points(self) -> int:
        return int(self.points.shape[0])

    @property
    def fixed_points(self) -> NDArray[np.float64]:
        """``(num_fixed, 2)`` view of the fixed points."""
        return self.points[: self.num_fixed]

    @property
    def free_points(self) -> NDArray[np.float64]:
        """``(num_points - num_fixed, 2)`` view of the free (moved) points."""
        return self.points[self.num_fixed:]


# --------------------------------------------------------------------------- validation

def _as_bbox(bbox) -> tuple[float, float, float, float]:
    try:
        b = np.asarray(bbox, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InvalidGeometryError(
            f"bbox must be (xmin, ymin, xmax, ymax), got {bbox!r}") from None
    if b.size != 4:
        raise InvalidGeometryError(
            f"bbox must be (xmin, ymin, xmax, ymax), got {b.size} values")
    if not np.isfinite(b).all():
        raise InvalidGeometryError(f"bbox must be finite, got {tuple(b.tolist())}")
    x0, y0, x1, y1 = (float(v) for v in b)
    if not (x1 > x0 and y1 > y0):
        raise InvalidGeometryError(
            f"bbox must have xmax > xmin and ymax > ymin, got ({x0:.6g}, {y0:.6g}, "
            f"{x1:.6g}, {y1:.6g})")
    return x0, y0, x1, y1


class _Evaluator:
    """A user function of points, called in user coordinates and checked."""

    def __init__(self, func, centre: NDArray[np.float64], name: str, positive: bool):
        if not callable(func):
            raise OptionError(f"{name} must be callable, got {type(func).__name__}")
        self.func = func
        self.centre = centre
        self.name = name
        self.positive = positive

    def __call__(self, p_local: NDArray[np.float64]) -> NDArray[np.float64]:
        n = p_local.shape[0]
        if n == 0:
            return np.empty(0)
        q = p_local + self.centre
        v = np.asarray(self.func(q), dtype=np.float64)
        if v.size != n:
            raise OptionError(
                f"{self.name} must return one value per point: got shape {v.shape} for "
                f"{n} points")
        v = v.reshape(n)
        bad = ~np.isfinite(v) | (v <= 0) if self.positive else ~np.isfinite(v)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            want = "positive finite" if self.positive else "finite"
            raise OptionError(
                f"{self.name} must return {want} values; got {v[i]} at "
                f"({q[i, 0]:.6g}, {q[i, 1]:.6g})")
        return v


# ------------------------------------------------------------------------- mesh pieces

def _lattice(fd: _Evaluator, lo, hi, h0: float, geps: float):
    """Hexagonal lattice points of spacing ``h0`` in the box that lie inside the domain."""
    dy = h0 * math.sqrt(3.0) / 2.0
    nx = math.floor((hi[0] - lo[0]) / h0 + 1e-10) + 1
    ny = math.floor((hi[1] - lo[1]) / dy + 1e-10) + 1
    if nx * ny > _MAX_LATTICE:
        raise OptionError(
            f"h0 = {h0:.6g} fills the bounding box with a lattice of {nx * ny} points "
            f"(limit {_MAX_LATTICE}); use a larger h0 or pass initial_points")
    x = lo[0] + np.arange(nx) * h0
    rows = max(1, _CHUNK // nx)
    pts, dist = [], []
    for j0 in range(0, ny, rows):
        j = np.arange(j0, min(ny, j0 + rows))
        xx = (x[None, :] + (j % 2)[:, None] * (0.5 * h0)).ravel()
        yy = np.repeat(lo[1] + j * dy, nx)
        p = np.column_stack([xx, yy])
        d = fd(p)
        keep = d < geps
        pts.append(p[keep])
        dist.append(d[keep])
    return np.concatenate(pts), np.concatenate(dist)


def _project(pf, idx, d, fd: _Evaluator, deps: float) -> None:
    """Move ``pf[idx]`` (signed distances ``d > 0``) onto the zero level set, in place."""
    q = pf.take(idx, axis=0)
    k = idx.size
    dd = fd(np.concatenate([q + np.array([deps, 0.0]), q + np.array([0.0, deps])]))
    gx = (dd[:k] - d) / deps
    gy = (dd[k:] - d) / deps
    g2 = gx * gx + gy * gy
    ok = g2 > 0
    s = d[ok] / g2[ok]
    pf[idx[ok], 0] -= s * gx[ok]
    pf[idx[ok], 1] -= s * gy[ok]


def _pairs_closer_than(a, b, r):
    """First pair ``(i, j)`` with ``|a[i] - b[j]| <= r`` (``b is None``: pairs within a)."""
    ta = cKDTree(a)
    if b is None:
        pairs = ta.query_pairs(r, output_type="ndarray")
        if pairs.size == 0:
            return None
        pairs.sort(axis=1)
        return tuple(int(v) for v in pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))[0]])
    dist, j = ta.query(b, distance_upper_bound=r)
    hit = np.flatnonzero(np.isfinite(dist))
    return None if hit.size == 0 else (int(j[hit[0]]), int(hit[0]))


# ----------------------------------------------------------------------------- driver

def distmesh_2d(
    signed_distance: SignedDistance,
    size_function: SizeFunction,
    h0: float,
    bbox: ArrayLike,
    fixed_points: ArrayLike | None = None,
    *,
    max_iter: int = 500,
    tol: float = 1e-3,
    seed: int = 0,
    callback: Callback | None = None,
    linearize: bool = False,
    initial_points: ArrayLike | None = None,
) -> DistMeshResult:
    """Distribute points in a 2D domain by force-based Delaunay smoothing (DistMesh).

    Parameters
    ----------
    signed_distance : callable, (n, 2) ndarray of float [m] -> (n,) ndarray of float [m]
        Signed distance to the domain boundary, negative inside, vectorised.  It should be
        (close to) a true distance, i.e. 1-Lipschitz; see :func:`polygon_signed_distance`
        and :func:`rectangle_signed_distance`.
    size_function : callable, (n, 2) ndarray of float [m] -> (n,) ndarray of float
        Relative edge length wanted at the points, positive, vectorised; only ratios
        matter.  ``lambda p: np.ones(len(p))`` gives uniform edges; see
        :func:`distance_to_points_size`.
    h0 : float [m]
        Spacing of the initial lattice: the edge length where the size function takes its
        minimum.  Every tolerance is relative to it.
    bbox : (4,) array_like of float [m]
        ``(xmin, ymin, xmax, ymax)``, a box containing the domain.
    fixed_points : (k, 2) array_like of float [m], optional
        Points that never move (the constraint sites of faults and wells).  Each must lie
        inside the domain or on its boundary (``signed_distance <= 1e-3 · h0``) and no two
        may coincide.
    max_iter : int, default 500
        Cap on the number of force steps (MRST's modified DistMesh: 200).
    tol : float, default 1e-3
        Convergence threshold on the largest move of an interior point per step,
        relative to ``h0`` (DistMesh's ``dptol``).
    seed : int, default 0
        Seed of the :class:`numpy.random.Generator` of the rejection step.  The same input
        and seed give bit-identical output.
    callback : callable, optional
        ``callback(iteration, points, max_move)`` after every step, with the 1-based step
        number, a fresh ``(num_points, 2)`` array of all points (fixed first) in user
        coordinates and the step's largest relative move.  Returning True stops the
        iteration (``stopped=True``, no warning).
    linearize : bool, default False
        Evaluate ``size_function`` at the points and interpolate linearly to the edge
        midpoints, instead of evaluating it at the midpoints (MRST ``upr``'s
        ``'linearize'``; several times fewer evaluations).
    initial_points : (m, 2) array_like of float [m], optional
        Starting free points instead of the lattice (no rejection, no seed).  Points that
        coincide (within ``1e-8 · h0``) with a fixed point or an earlier initial point are
        dropped; points outside the domain are projected onto it in the first step.

    Returns
    -------
    DistMeshResult
        ``points`` (fixed first, unchanged, then free), ``num_fixed``, ``triangles``,
        ``converged``, ``iterations``, ``max_move``, ``stopped``.

    Raises
    ------
    InvalidGeometryError
        ``h0`` not positive and finite; ``bbox`` not four finite numbers with
        ``xmax > xmin`` and ``ymax > ymin``; a fixed point outside the domain (the message
        names the first) or two coincident fixed points; a function returning the wrong
        shape, NaN, or (``size_function``) a value ``<= 0``; fewer than 3 points in all;
        ``h0`` so small that the lattice would exceed 2·10^7 points.

    Warns
    -----
    ConvergenceWarning
        When ``max_iter`` steps were taken without convergence.

    See Also
    --------
    polygon_signed_distance, rectangle_signed_distance, distance_to_points_size
    MRST upr ``pebiGrid2D`` (its modified ``distmesh2d``); P.-O. Persson and G. Strang,
    DistMesh, ``distmesh2d`` (SIAM Review 46(2), 2004).

    Notes
    -----
    Work per step is linear in the number of points, plus a retriangulation (edge flips,
    or Qhull when flips cannot do) when some point moved more than ``0.1 · h0`` (or 0.1
    of its shortest edge, if longer) since the last one.  Measured on a shared 2-core
    machine: the Branets domain with 2701 points of which 613 fixed fault sites takes
    0.6 ms per step between retriangulations and 1.2 ms per step on average (0.4 s for
    200 steps, 0.6 s for 500); 26 000 points take 4 ms and 13 ms.  The free points'
    order is that of the lattice rows (bottom to top) and never changes.

    Free points caged by fixed points (a row squeezed between two close fault or
    fracture traces) can keep switching neighbours and never come to rest; the run then
    ends at ``max_iter`` with ``converged=False`` and a :class:`ConvergenceWarning`.

    Examples
    --------
    >>> import numpy as np
    >>> fd = rectangle_signed_distance(0.0, 0.0, 1.0, 1.0)
    >>> corners = [[0, 0], [1, 0], [1, 1], [0, 1]]
    >>> res = distmesh_2d(fd, lambda p: np.ones(len(p)), 0.2, (0, 0, 1, 1), corners)
    >>> res.converged, res.num_fixed, res.points.shape[1]
    (True, 4, 2)
    >>> bool(np.all(fd(res.points) <= 1e-3 * 0.2))
    True
    """
    h0 = positive("h0", h0)
    x0, y0, x1, y1 = _as_bbox(bbox)
    tol = positive("tol", tol)
    if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) \
            or max_iter < 0:
        raise OptionError(f"max_iter must be a non-negative integer, got {max_iter!r}")
    if callback is not None and not callable(callback):
        raise OptionError(f"callback must be callable, got {type(callback).__name__}")
    centre = np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1)])
    fd = _Evaluator(signed_distance, centre, "signed_distance", positive=False)
    fh = _Evaluator(size_function, centre, "size_function", positive=True)
    geps = _GEPS * h0
    deps = _DEPS * h0
    dup = _DUPLICATE * h0

    fixed_user, fixed, d_fixed = _fixed_points(fixed_points, fd, centre, geps, dup)
    nf = fixed_user.shape[0]
    if initial_points is None:
        free, d_free = _lattice_points(fd, fh, (x0, y0, x1, y1), centre, h0, geps, seed,
                                       fixed)
    else:
        free, d_free = _given_points(initial_points, fd, centre, fixed, dup)

    p = np.ascontiguousarray(np.concatenate([fixed, free]))
    n = p.shape[0]
    if n < 3:
        raise InvalidGeometryError(
            f"only {n} point(s) fit in the domain with h0 = {h0:.6g}; use a smaller h0")
    pf = p[nf:]                                  # view: the free points
    nfree = pf.shape[0]
    d_eval = d_free.copy()                       # exact distance at p_eval
    p_eval = pf.copy()
    h_fixed = fh(fixed) if linearize else None

    def sq_norm(v: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.einsum("ij,ij->i", v, v)

    def upper_bounds() -> NDArray[np.float64]:
        u = np.empty(n)
        u[:nf] = d_fixed
        u[nf:] = d_eval + np.sqrt(sq_norm(pf - p_eval))
        return u

    def verify() -> bool:
        """Evaluate every free point exactly and project the outside ones.

        True when none was outside by more than ``geps`` (the bound-based skipping of
        evaluations was sound).
        """
        d = fd(pf)
        d_eval[:] = d
        p_eval[:] = pf
        out = np.flatnonzero(d > 0)
        if out.size:
            _project(pf, out, d[out], fd, deps)
        return not bool((d > geps).any())

    triangulation: _Triangulation | None = None
    p_old = pf
    a = b = np.empty(0, dtype=np.int64)
    iteration = 0
    converged = stopped = False
    max_move = math.inf
    moved2 = np.zeros(0)
    while iteration < max_iter:
        # -- retriangulate after large moves
        if triangulation is None or np.any(sq_norm(pf - p_old) > moved2):
            if triangulation is None:
                triangulation = _Triangulation(p, ghosts=True)
            else:
                triangulation.update(p, lambda c: fd(c) < -geps)
            p_old = pf.copy()
            bars = triangulation.edges(triangulation.inside(p, upper_bounds(), fd, geps))
            free_bar = np.flatnonzero(bars[:, 1] >= nf)   # springs between fixed points
            a, b = bars[free_bar, 0], bars[free_bar, 1]   # do nothing
            # retriangulate when a point moved _TTOL of its shortest edge (at least h0)
            shortest = np.full(n, np.inf)
            length = np.sqrt(sq_norm(p.take(a, axis=0) - p.take(b, axis=0)))
            np.minimum.at(shortest, a, length)
            np.minimum.at(shortest, b, length)
            shortest = shortest[nf:]
            shortest[np.isinf(shortest)] = h0
            moved2 = (_TTOL * np.maximum(shortest, h0)) ** 2
        # -- spring forces (repulsive only)
        pb = p.take(b, axis=0)
        vec = p.take(a, axis=0) - pb
        length = np.sqrt(sq_norm(vec))
        if linearize:
            h_pts = np.concatenate([h_fixed, fh(pf)])
            h_bar = 0.5 * (h_pts[a] + h_pts[b])
        else:
            h_bar = fh(pb + 0.5 * vec)
        step = np.zeros((nfree, 2))
        if a.size:
            l0 = h_bar * (_FSCALE * math.sqrt((length * length).sum() / (h_bar * h_bar).sum()))
            scale = np.maximum(l0 - length, 0.0)
            scale /= np.maximum(length, dup)
            scale *= _DT
            for k in (0, 1):
                w = scale * vec[:, k]
                step[:, k] = (np.bincount(a, w, n) - np.bincount(b, w, n))[nf:]
        pf += step
        # -- boundary: exact distances only where the Lipschitz bound cannot decide
        unsure = np.flatnonzero(d_eval + np.sqrt(sq_norm(pf - p_eval)) >= -geps)
        moves = sq_norm(step)
        if unsure.size:
            q = pf.take(unsure, axis=0)
            d = fd(q)
            d_eval[unsure] = d
            p_eval[unsure] = q
            moves[unsure[d >= -geps]] = 0.0      # boundary points do not count
            out = d > 0
            if out.any():
                _project(pf, unsure[out], d[out], fd, deps)
        iteration += 1
        max_move = math.sqrt(moves.max(initial=0.0)) / h0
        if max_move < tol:
            converged = verify()
        if callback is not None:
            if callback(iteration, np.concatenate([fixed_user, pf + centre]), max_move) \
                    and not converged:
                stopped = True
                break
        if converged:
            break

    if not converged:
        verify()
        if not stopped:
            warnings.warn(
                f"distmesh_2d did not converge in {max_iter} iterations: the largest move "
                f"of an interior point was {max_move:.3g}·h0 > tol = {tol:.3g}; raise "
                f"max_iter or tol", ConvergenceWarning, stacklevel=2)
    p_final = p.copy()
    upper = upper_bounds()

    def triangulate() -> NDArray[np.int64]:
        final = _Triangulation(p_final)
        return final.tri[final.inside(p_final, upper, fd, geps)]

    points = np.concatenate([fixed_user, pf + centre])
    points.flags.writeable = False
    return DistMeshResult(points=points, num_fixed=nf, _triangulate=triangulate,
                          converged=converged,
                          iterations=iteration, max_move=max_move, stopped=stopped)


# ---------------------------------------------------------------------------- helpers

_SEGMENTS_BRUTE = 1024   # up to this many boundary edges: numpy over all pairs


def _segment_distance(q, ax, ay, ex, ey, inv_len2) -> NDArray[np.float64]:
    """Distance from every point ``q`` (n, 2) to the nearest segment.

    The segments are ``(ax, ay) + t (ex, ey)``, ``0 <= t <= 1``; all pairs are visited,
    in cache-sized chunks of points.
    """
    n = q.shape[0]
    chunk = max(1, (1 << 15) // ax.size)
    out = np.empty(n)
    for s in range(0, n, chunk):
        wx = q[s:s + chunk, 0, None] - ax
        wy = q[s:s + chunk, 1, None] - ay
        t = (wx * ex + wy * ey) * inv_len2
        np.clip(t, 0.0, 1.0, out=t)
        wx -= t * ex
        wy -= t * ey
        wx *= wx
        wy *= wy
        wx += wy
        out[s:s + chunk] = wx.min(axis=1)
    return np.sqrt(out, out=out)


def polygon_signed_distance(boundary: ArrayLike | shapely.Polygon) -> SignedDistance:
    """Vectorised signed distance to a polygon: negative inside, positive outside.

    Parameters
    ----------
    boundary : (k, 2) array_like of float [m], or shapely.Polygon
        Simple polygon, either orientation, closed or open ring; a shapely Polygon may
        have holes (validated by :func:`pebigrid.geometry.polygons.as_boundary`).

    Returns
    -------
    callable, (..., 2) array_like of float [m] -> (...) ndarray of float64 [m]
        Exact Euclidean distance to the nearest boundary edge (holes included), negated
        for points strictly inside (shapely ``contains_xy``).  Works in a frame centred
        on the polygon's bounding box, so map coordinates lose nothing.  Up to 1024 edges
        the distance is taken over all point-edge pairs in numpy (about 9 ns a pair:
        0.35 µs a point for a 41-edge polygon); beyond, through a shapely ``STRtree`` of
        the edges (about 10 µs a point).

    Raises
    ------
    InvalidGeometryError
        The polygon is invalid (see ``as_boundary``).

    See Also
    --------
    distmesh_2d, rectangle_signed_distance
    DistMesh ``dpoly`` (Persson and Strang); MRST upr ``pebiGrid2D`` with ``'polyBdr'``.

    Examples
    --------
    >>> fd = polygon_signed_distance([[0, 0], [2, 0], [2, 1], [0, 1]])
    >>> fd([[1.0, 0.5], [3.0, 0.5], [2.0, 1.0]]).tolist()
    [-0.5, 1.0, 0.0]
    """
    b = as_boundary(boundary)
    bx0, by0, bx1, by1 = b.bounds
    c = np.array([0.5 * (bx0 + bx1), 0.5 * (by0 + by1)])
    local = shapely.transform(b.polygon, lambda xy: xy - c)
    shapely.prepare(local)
    a = b.seg_start - c
    e = b.seg_end - b.seg_start
    ax, ay, ex, ey = (np.ascontiguousarray(v) for v in (a[:, 0], a[:, 1], e[:, 0], e[:, 1]))
    inv_len2 = 1.0 / (ex * ex + ey * ey)
    tree = None
    if b.num_segments > _SEGMENTS_BRUTE:
        tree = shapely.STRtree(shapely.linestrings(np.stack([a, a + e], axis=1)))

    def signed_distance(p: ArrayLike) -> NDArray[np.float64]:
        q = np.asarray(p, dtype=np.float64)
        if q.shape[-1:] != (2,):
            raise InvalidGeometryError(f"points must have shape (..., 2), got {q.shape}")
        flat = q.reshape(-1, 2) - c
        if flat.shape[0] == 0:
            return np.empty(q.shape[:-1])
        if tree is None:
            dist = _segment_distance(flat, ax, ay, ex, ey, inv_len2)
        else:
            idx, d = tree.query_nearest(shapely.points(flat), all_matches=False,
                                        return_distance=True)
            dist = np.empty(flat.shape[0])
            dist[idx[0]] = d
        inside = shapely.contains_xy(local, flat[:, 0], flat[:, 1])
        return np.where(inside, -dist, dist).reshape(q.shape[:-1])

    return signed_distance


def rectangle_signed_distance(x0: float, y0: float, x1: float, y1: float) -> SignedDistance:
    """Vectorised exact signed distance to the rectangle ``[x0, x1] x [y0, y1]``.

    Parameters
    ----------
    x0, y0, x1, y1 : float [m]
        Corners, ``x1 > x0`` and ``y1 > y0``.

    Returns
    -------
    callable, (..., 2) array_like of float [m] -> (...) ndarray of float64 [m]
        Negative inside; outside, the Euclidean distance to the rectangle (also near the
        corners, where DistMesh's ``drectangle`` is only an estimate).

    Raises
    ------
    InvalidGeometryError
        Non-finite corners or an empty rectangle.

    See Also
    --------
    distmesh_2d, polygon_signed_distance
    DistMesh ``drectangle``; MRST upr ``pebiGrid2D`` (rectangular ``pdims``).

    Examples
    --------
    >>> fd = rectangle_signed_distance(0, 0, 2, 1)
    >>> fd([[1.0, 0.5], [3.0, 2.0], [2.0, 0.5]]).round(6).tolist()
    [-0.5, 1.414214, 0.0]
    """
    x0, y0, x1, y1 = _as_bbox((x0, y0, x1, y1))
    c = np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1)])
    half = np.array([0.5 * (x1 - x0), 0.5 * (y1 - y0)])

    def signed_distance(p: ArrayLike) -> NDArray[np.float64]:
        q = np.asarray(p, dtype=np.float64)
        if q.shape[-1:] != (2,):
            raise InvalidGeometryError(f"points must have shape (..., 2), got {q.shape}")
        e = np.abs(q - c) - half
        outside = np.sqrt((np.maximum(e, 0.0) ** 2).sum(axis=-1))
        return outside + np.minimum(e.max(axis=-1), 0.0)

    return signed_distance

def _fixed_points(fixed_points, fd, centre, geps, dup):
    """The fixed points as given (user coordinates, kept verbatim), in the local frame,
    and their signed distances; one outside the domain, or two that coincide, is an
    error."""
    if fixed_points is None or np.size(fixed_points) == 0:
        fixed_user = np.empty((0, 2))
    else:
        fixed_user = as_points(fixed_points, name="fixed points").copy()
    nf = fixed_user.shape[0]
    fixed = fixed_user - centre
    d_fixed = fd(fixed)
    outside = np.flatnonzero(d_fixed > geps)
    if outside.size:
        i = int(outside[0])
        raise InvalidGeometryError(
            f"fixed point {i} at ({fixed_user[i, 0]:.6g}, {fixed_user[i, 1]:.6g}) lies "
            f"outside the domain (signed distance {d_fixed[i]:.3g} > {geps:.3g} = 1e-3·h0); "
            f"{outside.size} of {nf} fixed points are outside")
    if nf > 1:
        pair = _pairs_closer_than(fixed, None, dup)
        if pair is not None:
            i, j = pair
            raise InvalidGeometryError(
                f"fixed points {i} and {j} coincide (closer than {dup:.3g} = 1e-8·h0) at "
                f"({fixed_user[i, 0]:.6g}, {fixed_user[i, 1]:.6g})")
    return fixed_user, fixed, d_fixed


def _lattice_points(fd, fh, bbox, centre, h0, geps, seed, fixed):
    """DistMesh's start: the triangular lattice of spacing ``h0`` inside the domain,
    thinned with probability ``(h_min / h)^2`` (``seed``), clear of the fixed points by
    half the local size; returns the points and their signed distances."""
    x0, y0, x1, y1 = bbox
    lo = (x0 - centre[0], y0 - centre[1])
    hi = (x1 - centre[0], y1 - centre[1])
    free, d_free = _lattice(fd, lo, hi, h0, geps)
    rng = random_generator(seed)
    if free.shape[0]:
        h_free = fh(free)
        h_min = h_free.min()
        keep = rng.random(free.shape[0]) < (h_min / h_free) ** 2
        free, d_free, h_free = free[keep], d_free[keep], h_free[keep]
        if len(fixed) and free.shape[0]:
            radius = 0.5 * h0 * h_free / h_min
            dist, _ = cKDTree(fixed).query(free, distance_upper_bound=radius.max())
            keep = dist >= radius
            free, d_free = free[keep], d_free[keep]
    return free, d_free


def _given_points(initial_points, fd, centre, fixed, dup):
    """The user's start points in the local frame, without those that coincide with a
    fixed point or an earlier start point; and their signed distances."""
    free = as_points(initial_points, name="initial points") - centre
    drop = np.zeros(free.shape[0], dtype=bool)
    if len(fixed) and free.shape[0]:
        dist, _ = cKDTree(fixed).query(free, distance_upper_bound=dup)
        drop |= np.isfinite(dist)
    if free.shape[0] > 1:
        pairs = cKDTree(free).query_pairs(dup, output_type="ndarray")
        if pairs.size:
            drop[pairs.max(axis=1)] = True
    free = free[~drop]
    return free, fd(free)



def distance_to_points_size(points: ArrayLike, h_near: float, h_far: float,
                            eps: float) -> SizeFunction:
    """Size function refined exponentially towards a set of points.

    ``size(x) = min(h_far, h_near · exp(dist(x) / eps))`` with ``dist(x)`` the Euclidean
    distance from ``x`` to the nearest of ``points`` (a :class:`scipy.spatial.cKDTree`
    query).  It equals ``h_near`` at the points and reaches ``h_far`` at the distance
    ``eps · log(h_far / h_near)``.

    Parameters
    ----------
    points : (k, 2) array_like of float [m]
        Points to refine towards (e.g. the fault and well sites used as fixed points).
    h_near : float [m]
        Size at the points, positive.
    h_far : float [m]
        Cap on the size far from the points, ``>= h_near`` (``inf`` for no cap).
    eps : float [m]
        Length scale of the growth (upr's ``FCEps``/``CCEps``), positive.

    Returns
    -------
    callable, (..., 2) array_like of float [m] -> (...) ndarray of float64 [m]

    Raises
    ------
    InvalidGeometryError
        No points, non-finite points, or ``h_near``, ``h_far``, ``eps`` out of range.

    See Also
    --------
    distmesh_2d
    MRST upr ``pebiGrid2D`` with ``'FCRefinement'``/``'CCRefinement'`` (which passes
    ``min(1, 1.2·exp(dist/eps))``-type functions to DistMesh) and eq. (1.4) of the upr
    chapter ``h(x) = min(1, min_i a_i exp(|x - y_i| / eps_i))``: combine several of these
    functions with :func:`numpy.minimum` for point-dependent ``a_i``, ``eps_i``.

    Examples
    --------
    >>> fh = distance_to_points_size([[0.0, 0.0]], h_near=1.0, h_far=4.0, eps=2.0)
    >>> fh([[0.0, 0.0], [2.0, 0.0], [100.0, 0.0]]).round(6).tolist()
    [1.0, 2.718282, 4.0]
    """
    pts = as_points(points, name="refinement points")
    if pts.shape[0] == 0:
        raise InvalidGeometryError("distance_to_points_size needs at least one point")
    h_near = positive("h_near", h_near)
    eps = positive("eps", eps)
    try:
        h_far = float(h_far)
    except (TypeError, ValueError):
        raise OptionError(f"h_far must be a number, got {h_far!r}") from None
    if math.isnan(h_far) or h_far < h_near:
        raise OptionError(f"h_far must be >= h_near = {h_near:.6g}, got {h_far}")
    cap = math.log(h_far / h_near) if math.isfinite(h_far) else 700.0
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c = 0.5 * (lo + hi)
    tree = cKDTree(pts - c)
    radius = eps * cap          # beyond it the size is h_far: the query may stop there

    def size(p: ArrayLike) -> NDArray[np.float64]:
        q = np.asarray(p, dtype=np.float64)
        if q.shape[-1:] != (2,):
            raise InvalidGeometryError(f"points must have shape (..., 2), got {q.shape}")
        flat = q.reshape(-1, 2) - c
        dist, _ = tree.query(flat, distance_upper_bound=radius if math.isfinite(h_far)
                             else np.inf)
        out = np.minimum(h_far, h_near * np.exp(np.minimum(dist / eps, cap)))
        out[np.isinf(dist)] = h_far             # beyond the query radius
        return out.reshape(q.shape[:-1])

    return size
