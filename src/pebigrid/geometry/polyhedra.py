"""Validation and bookkeeping of convex polyhedral domains (3D).

A convex domain is given either by its vertices, a ``(k, 3)`` array-like whose convex hull
is the domain, or by half-spaces, a tuple ``(normals, offsets)`` meaning
``normals[j] . x <= offsets[j]`` for every ``j``.

Its boundary planes are numbered for :attr:`pebigrid.Grid.boundary_segment`:

* half-spaces keep the user's numbering (a redundant half-space, one that bounds no face
  of the domain, labels nothing);
* from vertices, the coplanar facets of the convex hull are merged into one plane each,
  and the planes are numbered by the coordinate axis their outward normal is closest to
  (x, y, z), the negative side first, ties by the normal's components; for an
  axis-aligned box this is ``0 x-min, 1 x-max, 2 y-min, 3 y-max, 4 z-min, 5 z-max``, the
  numbering of :func:`pebigrid.cartesian_grid_3d`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import InvalidGeometryError
from .polygons import as_points

__all__ = ["ConvexPolyhedron", "as_convex_polyhedron", "box_domain"]

#: Points within this distance (relative to the bounding-box diagonal) of a plane lie on it.
PLANE_RTOL = 1e-9


@dataclass(frozen=True, eq=False)
class ConvexPolyhedron:
    """A validated convex polyhedron.

    Attributes
    ----------
    normals : (m, 3) ndarray of float
        Unit outward normals of the boundary planes that bound a face of the domain.
    offsets : (m,) ndarray of float [m]
        ``normals[j] . x = offsets[j]`` on plane ``j``, in the user's coordinates.
    plane_index : (m,) ndarray of int
        The number of every plane for ``boundary_segment`` (see the module docstring).
    vertices : (k, 3) ndarray of float [m]
        The extreme points of the domain, user coordinates.
    centre : (3,) ndarray of float [m]
        Centre of the vertices' bounding box: the origin of the local frame that builders
        work in, so that map coordinates lose no digits.
    local_offsets : (m,) ndarray of float [m]
        ``offsets`` in the local frame (``offsets - normals @ centre``).
    volume : float [m^3]
    diameter : float [m]
        Diagonal of the vertices' bounding box, the scale of every tolerance.
    """

    normals: NDArray[np.float64]
    offsets: NDArray[np.float64]
    plane_index: NDArray[np.int64]
    vertices: NDArray[np.float64]
    centre: NDArray[np.float64]
    local_offsets: NDArray[np.float64]
    volume: float
    diameter: float

    @property
    def num_planes(self) -> int:
        return int(self.normals.shape[0])

    def signed_distances(self, local_points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Signed distance of points (local frame) to every plane, (n, m); < 0 inside."""
        return local_points @ self.normals.T - self.local_offsets

    def planes(self) -> NDArray[np.float64]:
        """Rows ``[nx, ny, nz, offset]`` (user coordinates) indexed by :attr:`plane_index`
        (the ``boundary_segment`` numbering); NaN rows for redundant half-spaces."""
        m = int(self.plane_index.max()) + 1 if self.plane_index.size else 0
        out = np.full((m, 4), np.nan)
        out[self.plane_index] = np.column_stack([self.normals, self.offsets])
        return out


def _hull(points: NDArray[np.float64], what: str):
    from scipy.spatial import ConvexHull, QhullError

    try:
        return ConvexHull(points)
    except (QhullError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InvalidGeometryError(
            f"{what} do not span a 3D volume (coplanar, collinear or fewer than 4 "
            f"distinct points): {first}") from None


def _merge_coplanar(hull, local: NDArray[np.float64], tol: float):
    """Group the hull's facets by plane.  Returns (normals, local offsets) of the planes."""
    from .graph import lowest_in_component

    eq = hull.equations
    simp = hull.simplices
    # facet j lies on the plane of facet i if its three vertices do (and it faces the
    # same way)
    dist = np.abs(local[simp].reshape(-1, 3) @ eq[:, :3].T + eq[:, 3]).reshape(
        len(simp), 3, len(eq))
    on = (dist <= tol).all(axis=1).T & (eq[:, :3] @ eq[:, :3].T > 0)  # on[i, j]
    i, j = np.nonzero(on)
    group = lowest_in_component(len(eq), i, j)
    labels, inv = np.unique(group, return_inverse=True)
    # area-weighted normal of each group; offset from the group's vertices
    tri = local[simp]
    area_vec = 0.5 * np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(area_vec, axis=1)
    normals = np.zeros((labels.size, 3))
    for k in range(3):
        normals[:, k] = np.bincount(inv, weights=area * eq[:, k], minlength=labels.size)
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    offs = np.full(labels.size, -np.inf)
    np.maximum.at(offs, np.repeat(inv, 3), np.einsum("ij,ij->i", tri.reshape(-1, 3),
                                                     normals[np.repeat(inv, 3)]))
    return normals, offs


def _plane_order(normals: NDArray[np.float64]) -> NDArray[np.int64]:
    """Canonical numbering: by the axis closest to the normal, negative side first."""
    axis = np.argmax(np.abs(normals), axis=1)
    positive = normals[np.arange(len(normals)), axis] > 0
    return np.lexsort((normals[:, 2], normals[:, 1], normals[:, 0], positive, axis))


def _from_vertices(vertices) -> ConvexPolyhedron:
    pts = as_points(vertices, name="boundary vertices", dim=3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = 0.5 * (lo + hi)
    L = float(np.linalg.norm(hi - lo))
    local = pts - centre
    hull = _hull(local, "boundary vertices")
    tol = PLANE_RTOL * L
    normals, offs = _merge_coplanar(hull, local, tol)
    # Convexity: every given vertex must lie on the hull's surface, not inside it.
    depth = (local @ normals.T - offs).max(axis=1)
    inner = np.flatnonzero(depth < -tol)
    if inner.size:
        k = int(inner[0])
        raise InvalidGeometryError(
            f"boundary vertex {k} at {tuple(float(v) for v in pts[k])} lies "
            f"{-depth[k]:.6g} inside the convex hull of the others: the domain must be a "
            f"convex polyhedron given by its vertices ({inner.size} vertices are interior; "
            "non-convex domains are not supported here)")
    order = _plane_order(normals)
    normals, offs = normals[order], offs[order]
    extreme = pts[np.sort(hull.vertices)]
    return ConvexPolyhedron(
        normals=normals, offsets=offs + normals @ centre,
        plane_index=np.arange(len(normals), dtype=np.int64), vertices=extreme,
        centre=centre, local_offsets=offs, volume=float(hull.volume), diameter=L)


def _from_halfspaces(normals, offsets) -> ConvexPolyhedron:
    from scipy.optimize import linprog
    from scipy.spatial import HalfspaceIntersection, QhullError

    n = as_points(normals, name="half-space normals", dim=3)
    try:
        d = np.asarray(offsets, dtype=np.float64).ravel()
    except (TypeError, ValueError) as exc:
        raise InvalidGeometryError(f"half-space offsets must be numbers: {exc}") from None
    if d.size != n.shape[0]:
        raise InvalidGeometryError(
            f"{n.shape[0]} half-space normals but {d.size} offsets were given")
    if not np.isfinite(d).all():
        raise InvalidGeometryError("half-space offsets must be finite")
    norm = np.linalg.norm(n, axis=1)
    zero = np.flatnonzero(~(norm > 0))
    if zero.size:
        raise InvalidGeometryError(f"half-space {int(zero[0])} has a zero normal")
    n = n / norm[:, None]
    d = d / norm
    if n.shape[0] < 4:
        raise InvalidGeometryError(
            f"a bounded polyhedron needs at least 4 half-spaces, got {n.shape[0]}")
    # Chebyshev centre: the deepest interior point (also proves the domain bounded).
    res = linprog(np.r_[0.0, 0.0, 0.0, -1.0], A_ub=np.column_stack([n, np.ones(len(n))]),
                  b_ub=d, bounds=[(None, None)] * 3 + [(0, None)], method="highs")
    if res.status == 3:
        raise InvalidGeometryError("the half-spaces do not bound a finite domain")
    if res.status != 0 or not res.x[3] > 0:
        raise InvalidGeometryError("the half-spaces have no common interior (empty or flat "
                                   "domain)")
    inner = res.x[:3]
    try:
        with np.errstate(divide="ignore", invalid="ignore"):
            hs = HalfspaceIntersection(np.column_stack([n, -d]), inner)
    except QhullError as exc:
        raise InvalidGeometryError(f"cannot intersect the half-spaces: {exc}") from None
    verts = hs.intersections
    if not np.isfinite(verts).all():
        raise InvalidGeometryError("the half-spaces do not bound a finite domain")
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    centre = 0.5 * (lo + hi)
    L = float(np.linalg.norm(hi - lo))
    local = verts - centre
    hull = _hull(local, "the vertices of the half-space intersection")
    local_d = d - n @ centre
    # A half-space bounds a face if some hull facet lies in its plane.
    on = np.abs(local[hull.simplices].reshape(-1, 3) @ n.T - local_d).reshape(
        len(hull.simplices), 3, len(n)).max(axis=1) <= PLANE_RTOL * L
    facing = hull.equations[:, :3] @ n.T > 0
    active = np.flatnonzero((on & facing).any(axis=0))
    uniq = np.unique(np.round(local, 12), axis=0, return_index=True)[1]
    return ConvexPolyhedron(
        normals=n[active], offsets=d[active], plane_index=active.astype(np.int64),
        vertices=verts[np.sort(uniq)], centre=centre, local_offsets=local_d[active],
        volume=float(hull.volume), diameter=L)


def as_convex_polyhedron(boundary) -> ConvexPolyhedron:
    """Validate a convex polyhedral domain.

    Parameters
    ----------
    boundary : (k, 3) array_like of float [m], or tuple ((m, 3) array_like, (m,) array_like)
        The vertices of a convex polyhedron (any order; points on its faces or edges are
        allowed), or half-spaces ``(normals, offsets)``: ``normals[j] . x <= offsets[j]``.

    Returns
    -------
    ConvexPolyhedron

    Raises
    ------
    InvalidGeometryError
        NaN or infinite coordinates, fewer than 4 non-coplanar vertices, a vertex inside
        the hull of the others (a non-convex polyhedron), half-spaces that are empty,
        flat or unbounded.

    Examples
    --------
    >>> cube = [[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)]
    >>> P = as_convex_polyhedron(cube)
    >>> P.num_planes, P.volume
    (6, 1.0)
    >>> P.normals[1].tolist(), float(P.offsets[1])     # plane 1: x = 1
    ([1.0, 0.0, 0.0], 1.0)
    """
    if isinstance(boundary, ConvexPolyhedron):
        return boundary
    if isinstance(boundary, tuple) and len(boundary) == 2:
        return _from_halfspaces(*boundary)
    return _from_vertices(boundary)


def box_domain(domain_size, origin):
    """``(origin, size)`` of the box ``origin + [0, W] x [0, H] x [0, D]`` as float arrays,
    or :class:`~pebigrid.errors.InvalidGeometryError` naming the bad entry."""
    try:
        size = np.asarray(domain_size, dtype=float).ravel()
        o = np.asarray(origin, dtype=float).ravel()
    except (TypeError, ValueError):
        raise InvalidGeometryError(
            f"domain_size must be (width, height, depth), got {domain_size!r}") from None
    if size.shape != (3,) or not np.all(np.isfinite(size) & (size > 0)):
        raise InvalidGeometryError(
            f"domain_size must be (width, height, depth) with positive entries, got "
            f"{domain_size!r}")
    if o.shape != (3,) or not np.all(np.isfinite(o)):
        raise InvalidGeometryError(f"origin must be three finite numbers, got {origin!r}")
    return o, size
