"""Removing background sites that would break conformity: ``remove_conflict_points``."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from .._threads import query_workers
from ..errors import InvalidGeometryError
from ..geometry.polygons import as_points

__all__ = ["remove_conflict_points", "conflict_mask"]


def conflict_mask(points: ArrayLike, centres: ArrayLike, radii: ArrayLike) -> NDArray[np.bool_]:
    """True for every point inside (or on) any of the circles -- in 3D the spheres --
    ``(centres, radii)``: the one conflict test of the 2D and 3D builders.

    Parameters
    ----------
    points : (n, 2) or (n, 3) array_like of float [m]
    centres : (m, 2) or (m, 3) array_like of float [m]
        In the points' dimension.
    radii : float or (m,) array_like of float [m]
        Non-negative.

    Returns
    -------
    (n,) ndarray of bool

    Examples
    --------
    >>> conflict_mask([[0, 0], [2, 0]], [[0.1, 0]], 0.5).tolist()
    [True, False]
    """
    dim = np.shape(points)[1] if np.ndim(points) == 2 else 2
    pts = as_points(points, "points", dim=dim if dim in (2, 3) else 2)
    cen = as_points(centres, "centres", dim=pts.shape[1])
    r = np.broadcast_to(np.asarray(radii, dtype=float), (len(cen),))
    if np.any(~np.isfinite(r)) or np.any(r < 0):
        raise InvalidGeometryError("radii must be finite and non-negative")
    out = np.zeros(len(pts), bool)
    if len(pts) == 0 or len(cen) == 0:
        return out
    if float(r.max()) > 0:
        hits = cKDTree(pts).query_ball_point(cen, r * (1 + 1e-9),
                                                 workers=query_workers(len(cen)))
        inside = [np.asarray(h, np.int64) for h in hits if h]
        if inside:
            out[np.concatenate(inside)] = True
    return out


def remove_conflict_points(points: ArrayLike, centres: ArrayLike,
                           radii: ArrayLike) -> NDArray[np.float64]:
    """Points that lie outside every circle ``(centres, radii)``.

    Background sites inside a constraint circle would break the empty-circle property
    that makes faces trace constraints (or cells trace wells); this drops them.

    Parameters
    ----------
    points : (n, 2) array_like of float [m]
    centres : (m, 2) array_like of float [m]
    radii : float or (m,) array_like of float [m]

    Returns
    -------
    (k, 2) ndarray of float
        The kept points, in their original order.

    See Also
    --------
    MRST ``removeConflictPoints``.

    Examples
    --------
    >>> remove_conflict_points([[0, 0], [1, 0], [2, 0]], [[0, 0]], 1.5).tolist()
    [[2.0, 0.0]]
    """
    pts = as_points(points, "points")
    return pts[~conflict_mask(pts, centres, radii)]
