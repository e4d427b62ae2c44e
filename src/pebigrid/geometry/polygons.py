"""Validation and bookkeeping of boundary polygons.

A boundary is any simple polygon, given as a ``(k, 2)`` array-like (either orientation,
closed or open ring) or as a shapely ``Polygon`` (holes allowed).  Its edges are numbered
for :attr:`pebigrid.Grid.boundary_segment`: edge ``b`` of the outer ring runs from the
``b``-th vertex the user gave to the next; the edges of the holes follow, hole by hole, each
numbered from its own first vertex.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray

from ..errors import InvalidGeometryError

__all__ = ["Boundary", "as_boundary", "as_points"]


def as_points(points, name: str = "sites", dim: int = 2) -> NDArray[np.float64]:
    """Validate a ``(n, dim)`` array of finite coordinates.

    Raises
    ------
    InvalidGeometryError
        Wrong shape, non-numeric entries, NaN or infinity (the message names the first
        offending row).
    """
    try:
        arr = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidGeometryError(f"{name} must be numeric coordinates: {exc}") from None
    if arr.ndim == 1 and arr.size == dim:
        arr = arr.reshape(1, dim)
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise InvalidGeometryError(f"{name} must have shape (n, {dim}), got {arr.shape}")
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InvalidGeometryError(
            f"{name} contain {int(bad.sum())} non-finite row(s); first is row {i}: {arr[i]}")
    return arr


@dataclass(frozen=True, eq=False)
class Boundary:
    """A validated polygonal domain.

    Attributes
    ----------
    polygon : shapely.Polygon
        The domain (exterior counter-clockwise, holes clockwise).
    seg_start, seg_end : (num_segments, 2) ndarray of float
        End points of every boundary edge, in the user's numbering and orientation.
    seg_ring : (num_segments,) ndarray of int
        Ring of each edge: 0 the exterior, ``1 + k`` hole ``k``.
    """

    polygon: shapely.Polygon
    seg_start: NDArray[np.float64]
    seg_end: NDArray[np.float64]
    seg_ring: NDArray[np.int64]

    @property
    def num_segments(self) -> int:
        return int(self.seg_start.shape[0])

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return tuple(float(v) for v in self.polygon.bounds)

    @property
    def diameter(self) -> float:
        """Length of the diagonal of the bounding box: the scale of every tolerance."""
        x0, y0, x1, y1 = self.bounds
        return float(np.hypot(x1 - x0, y1 - y0))

    @property
    def area(self) -> float:
        return float(self.polygon.area)

    @property
    def is_rectangle(self) -> bool:
        """True for an axis-aligned rectangle given by its four corners."""
        if self.num_segments != 4 or self.polygon.interiors:
            return False
        d = self.seg_end - self.seg_start
        return bool(np.all((d[:, 0] == 0) | (d[:, 1] == 0)))


def _ring(coords, what: str) -> NDArray[np.float64]:
    arr = as_points(coords, name=f"{what} vertices")
    if arr.shape[0] >= 2 and np.array_equal(arr[0], arr[-1]):
        arr = arr[:-1]
    # Repeated consecutive vertices describe no edge: refuse them, so edge numbers stay
    # the user's.
    d = np.diff(np.vstack([arr, arr[:1]]), axis=0)
    zero = np.flatnonzero((d == 0).all(axis=1))
    if zero.size:
        k = int(zero[0])
        raise InvalidGeometryError(
            f"{what} has a zero-length edge: vertex {k} repeats as vertex {(k + 1) % len(arr)} "
            f"at ({arr[k, 0]:.6g}, {arr[k, 1]:.6g})")
    if arr.shape[0] < 3:
        raise InvalidGeometryError(
            f"{what} needs at least 3 distinct vertices, got {arr.shape[0]}")
    return arr


def _explain(poly: shapely.Geometry, what: str) -> str:
    reason = shapely.is_valid_reason(poly)
    if "Self-intersection" in reason or "Ring Self-intersection" in reason:
        xy = reason[reason.find("[") + 1 : reason.find("]")].split()
        try:
            x, y = float(xy[0]), float(xy[1])
            return f"{what} intersects itself near ({x:.6g}, {y:.6g})"
        except (IndexError, ValueError):
            pass
    return f"{what} is not a valid simple polygon: {reason}"


def as_boundary(boundary) -> Boundary:
    """Validate a boundary polygon and number its edges.

    Parameters
    ----------
    boundary : (k, 2) array_like of float, or shapely.Polygon
        Simple polygon, either orientation, closed (last vertex = first) or not.  A shapely
        Polygon may have holes.

    Returns
    -------
    Boundary

    Raises
    ------
    InvalidGeometryError
        Fewer than 3 distinct vertices, a zero-length edge, NaN/inf, a self-intersecting
        or zero-area polygon, holes outside the shell.

    Examples
    --------
    >>> b = as_boundary([[0, 0], [0, 1], [1, 1], [1, 0]])   # clockwise is fine
    >>> b.num_segments, b.area, b.is_rectangle
    (4, 1.0, True)
    """
    if isinstance(boundary, shapely.MultiPolygon):
        raise InvalidGeometryError("boundary must be one polygon, got a MultiPolygon")
    if isinstance(boundary, shapely.Polygon):
        if boundary.is_empty:
            raise InvalidGeometryError("boundary polygon is empty")
        rings = [_ring(np.asarray(boundary.exterior.coords)[:, :2], "boundary")]
        rings += [_ring(np.asarray(r.coords)[:, :2], f"boundary hole {k}")
                  for k, r in enumerate(boundary.interiors)]
    elif isinstance(boundary, shapely.Geometry):
        raise InvalidGeometryError(
            f"boundary must be a polygon, got a {boundary.geom_type}")
    else:
        rings = [_ring(boundary, "boundary")]
    for k, r in enumerate(rings):
        ring_poly = shapely.Polygon(r)
        what = "boundary polygon" if k == 0 else f"boundary hole {k - 1}"
        d = r - r[0]
        span = np.abs(d).max()
        if np.abs(d[:, 0, None] * d[None, :, 1] - d[:, 1, None] * d[None, :, 0]).max() \
                <= 1e-14 * span * span:
            raise InvalidGeometryError(f"{what} has zero area (its vertices are collinear)")
        if not ring_poly.is_valid:
            raise InvalidGeometryError(_explain(ring_poly, what))
        if not ring_poly.area > 0:
            raise InvalidGeometryError(f"{what} has zero area")
    poly = shapely.Polygon(rings[0], rings[1:])
    if not poly.is_valid:
        raise InvalidGeometryError(_explain(poly, "boundary polygon with holes"))
    poly = shapely.orient_polygons(poly) if hasattr(shapely, "orient_polygons") else \
        shapely.geometry.polygon.orient(poly, 1.0)
    starts = np.vstack(rings)
    ends = np.vstack([np.roll(r, -1, axis=0) for r in rings])
    ring_id = np.concatenate([np.full(len(r), k) for k, r in enumerate(rings)])
    for a in (starts, ends, ring_id):
        a.flags.writeable = False
    return Boundary(poly, starts, ends, ring_id)


def rectangle(width: float, height: float, origin=(0.0, 0.0)) -> NDArray[np.float64]:
    """Corners of an axis-aligned rectangle, counter-clockwise from ``origin``."""
    x0, y0 = origin
    return np.array([[x0, y0], [x0 + width, y0], [x0 + width, y0 + height],
                     [x0, y0 + height]], dtype=np.float64)
