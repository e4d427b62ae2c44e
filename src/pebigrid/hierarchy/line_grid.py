"""1D grids of the intersection lines (hierarchy level 1).

See :mod:`pebigrid.hierarchy` for the method."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._deprecation import renamed
from .._options import positive
from ..errors import ConstraintConflictError, InvalidGeometryError
from .intersections import _TOL, SurfaceIntersections3D


@dataclass(frozen=True, eq=False)
class LineGrid3D:
    """The 1D grid of one intersection line (see :func:`line_grid_3d`).

    Attributes
    ----------
    line : int
        Index of the line in :attr:`SurfaceIntersections3D.lines`.
    surfaces : (2,) ndarray of int64
        The two surfaces the line lies on.
    sites : (k, 3) ndarray of float [m]
        The 1D sites, ordered from the line's first end point to its second.
    nodes : (k + 1, 3) ndarray of float [m]
        Cell boundaries: the first end point, the midpoints of consecutive sites, the
        second end point (cell ``i`` runs from ``nodes[i]`` to ``nodes[i + 1]``).
    end_points : (2,) ndarray of int64
        The 0D point at each end, -1 for none.
    """

    line: int
    surfaces: NDArray[np.int64]
    sites: NDArray[np.float64]
    nodes: NDArray[np.float64]
    end_points: NDArray[np.int64]

    @property
    def num_cells(self) -> int:
        return int(self.sites.shape[0])

    @property
    def direction(self) -> NDArray[np.float64]:
        """Unit vector from the first end point to the second."""
        d = self.nodes[-1] - self.nodes[0]
        return d / np.linalg.norm(d)


def _line_params(length: float, at_a: bool, at_b: bool, gamma: float, ds: float,
                 tol: float, what: str):
    """Site parameters along a line of ``length`` (0D points at the flagged ends)."""
    if at_a and at_b:
        inner = length - 2 * gamma
        if inner < -tol:
            raise ConstraintConflictError(
                f"{what} joins two 0D points {length:.6g} apart, less than 2 gamma = "
                f"{2 * gamma:.6g}: decrease gamma")
        if inner <= tol:
            return np.array([0.5 * length])
        m = max(1, int(round(inner / ds)))
        t = gamma + inner * np.arange(m + 1) / m
        t[-1] = length - gamma
        return t
    if at_a or at_b:
        inner = length - gamma
        if inner <= tol:
            raise ConstraintConflictError(
                f"{what} is {length:.6g} long, not longer than gamma = {gamma:.6g} from its "
                f"0D point: decrease gamma")
        k = max(1, int(round(inner / ds + 0.5)))
        h = inner / (k - 0.5)
        t = gamma + h * np.arange(k)
        return t if at_a else (length - t)[::-1]
    k = max(1, int(round(length / ds)))
    return (np.arange(k) + 0.5) * (length / k)


@renamed(ds="cell_size")
def line_grid_3d(intersections: SurfaceIntersections3D, gamma: float,
                 cell_size: float | None = None) -> list[LineGrid3D]:
    """1D PEBI grids of all intersection lines.

    Parameters
    ----------
    intersections : SurfaceIntersections3D
        From :func:`surface_intersections_3d`.
    gamma : float [m]
        Distance of the site nearest to a 0D point from it, the same on every line through
        the point (exactly, to round-off): the 2D grids rely on it.
    cell_size : float [m], optional
        Target distance between the other sites, spread equidistantly between the sites
        fixed by ``gamma`` (a free line end gets a half cell).  Default ``gamma`` (the
        chapter calls ``lineGrid3D(intersections, gamma(1))`` with ``gamma(1) = ds``).

    Returns
    -------
    list of LineGrid3D
        One per line, in the order of ``intersections.lines``.

    Raises
    ------
    InvalidGeometryError
        Non-positive ``gamma`` or ``ds``.
    ConstraintConflictError
        A line not longer than ``gamma`` from its 0D point (``2 gamma`` between two).

    See Also
    --------
    surface_intersections_3d, surface_grid_3d
    MRST ``lineGrid3D``.

    Examples
    --------
    >>> from pebigrid import surface_intersections_3d
    >>> I = surface_intersections_3d([[[0, 0, 0], [2, 0, 0], [2, 0, 2], [0, 0, 2]],
    ...                               [[1, -1, 0], [1, 1, 0], [1, 1, 2], [1, -1, 2]],
    ...                               [[0, -1, 1], [2, -1, 1], [2, 1, 1], [0, 1, 1]]])
    >>> g = line_grid_3d(I, 0.25)
    >>> len(g), {round(float(np.linalg.norm(x.sites - I.points[0], axis=1).min()), 12)
    ...          for x in g}
    (6, {0.25})
    """
    if not isinstance(intersections, SurfaceIntersections3D):
        raise InvalidGeometryError("intersections must come from surface_intersections_3d")
    g = positive("gamma", gamma)
    h = g if cell_size is None else positive("cell_size", cell_size)
    tol = _TOL * intersections.length_scale
    out = []
    for k in range(intersections.num_lines):
        a, b = intersections.lines[k]
        ln = float(np.linalg.norm(b - a))
        u = (b - a) / ln
        ends = intersections.line_points[k]
        what = (f"line {k} (surfaces[{intersections.line_surfaces[k, 0]}] and "
                f"surfaces[{intersections.line_surfaces[k, 1]}])")
        t = _line_params(ln, ends[0] >= 0, ends[1] >= 0, g, h, tol, what)
        sites = a + t[:, None] * u
        # the sites next to 0D points at exactly gamma from the point
        if ends[0] >= 0:
            sites[0] = a + g * u
        if ends[1] >= 0:
            sites[-1] = b - g * u
        nodes = np.vstack([a, 0.5 * (sites[1:] + sites[:-1]), b])
        for arr in (sites, nodes):
            arr.flags.writeable = False
        surf = intersections.line_surfaces[k].copy()
        ep = ends.copy()
        surf.flags.writeable = False
        ep.flags.writeable = False
        out.append(LineGrid3D(k, surf, sites, nodes, ep))
    return out


# ----------------------------------------------------------------------------- level 2
