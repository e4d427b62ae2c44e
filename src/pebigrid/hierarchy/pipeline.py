"""The whole hierarchy in one call: :func:`fracture_grid_3d`."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike

from .._stages import stage
from ..errors import InvalidGeometryError, OptionError, PebigridError
from ..grid.core import Grid
from .intersections import surface_intersections_3d
from .line_grid import line_grid_3d
from .surface_grid import surface_grid_3d
from .volume_grid import volume_grid_3d


def fracture_grid_3d(cell_size: float, domain_size: ArrayLike, *,
                     face_constraints: Sequence[ArrayLike] = (),
                     cell_constraints: Sequence[ArrayLike] = (),
                     origin: ArrayLike = (0.0, 0.0, 0.0),
                     gamma_factors: Sequence[float] = (1.0, 4.0, 8.0),
                     min_gamma: float | None = None, seed: int = 0) -> Grid:
    """3D PEBI grid of a box whose faces trace intersecting planar fractures, built by
    the 0D-3D hierarchy of the chapter's section 1.4.3 in one call.

    Runs :func:`~pebigrid.hierarchy.surface_intersections_3d`,
    :func:`~pebigrid.hierarchy.line_grid_3d`,
    :func:`~pebigrid.hierarchy.surface_grid_3d` and
    :func:`~pebigrid.hierarchy.volume_grid_3d` with ``cell_size`` and the
    offsets ``gamma = cell_size / gamma_factors`` (the chapter's ``ds ./ [1, 4, 8]``).

    Parameters
    ----------
    cell_size : float [m]
        Background spacing and target size along the fractures (``ds``).
    domain_size : (3,) array_like of float [m]
        Box extent; the box starts at ``origin``.
    face_constraints : sequence of (k, 3) array_like [m]
        Convex planar fracture polygons inside the box (they may intersect).
    cell_constraints : sequence, optional
        Must be empty: wells are not part of the hierarchy (use
        :func:`pebigrid.composite_pebi_grid_3d`).
    origin : (3,) array_like of float [m]
    gamma_factors : three floats, default (1, 4, 8)
        ``cell_size`` divided by these gives the offsets of the 1D, 2D and 3D levels.
    min_gamma : float, optional
        Passed to :func:`~pebigrid.hierarchy.volume_grid_3d`.
    seed : int
        Seed of the surfaces' background sites.

    Returns
    -------
    Grid
        ``kind="volumeGrid3D"``; ``face_constraint`` is the fracture a face lies on.
        ``G.info`` adds ``intersections``, ``grids_1d`` and ``grids_2d`` (the lower
        levels).

    Raises
    ------
    InvalidGeometryError
        Bad sizes or polygons, or wells given.
    ConstraintConflictError
        Fractures meeting at too sharp an angle (naming both).

    Examples
    --------
    >>> import numpy as np
    >>> G = fracture_grid_3d(0.3, (6, 6, 6), face_constraints=[
    ...     [[2, 2, 3.3], [5, 2, 3.3], [5, 4, 3.3], [2, 4, 3.3]],
    ...     [[3, 1, 1], [3, 5, 1], [3, 5, 5], [3, 1, 5]]])
    >>> sorted(set(G.face_constraint.tolist()))
    [-1, 0, 1]
    >>> round(float(G.geometry.cell_volumes.sum()), 9)
    216.0
    """
    if len(cell_constraints):
        raise InvalidGeometryError(
            "fracture_grid_3d traces fractures only; wells (cell_constraints) need "
            "composite_pebi_grid_3d")
    g = np.asarray(gamma_factors, dtype=float).reshape(-1)
    if g.size != 3 or not np.all(np.isfinite(g) & (g > 0)):
        raise OptionError(
            f"gamma_factors must be three positive numbers, got {gamma_factors!r}")
    ds = float(cell_size)
    if not (np.isfinite(ds) and ds > 0):
        raise OptionError(f"cell_size must be a positive number, got {cell_size!r}")
    surfaces = [np.asarray(s, dtype=float) for s in face_constraints]
    gamma = ds / g
    try:
        stage("fracture intersections (0D, 1D)", len(surfaces), "fractures")
        inter = surface_intersections_3d(surfaces)
        g1 = line_grid_3d(inter, gamma[0], ds)
        stage("fracture surface grids (2D)", len(surfaces), "fractures")
        g2 = surface_grid_3d(surfaces, g1, inter, ds, gamma[1], seed=seed)
        stage("volume grid (3D)")
        G = volume_grid_3d(domain_size, surfaces, g2, ds, gamma[2], origin=origin,
                           min_gamma=min_gamma)
    except PebigridError as err:  # the steps' advice names their gamma, ours does not
        text = str(err)
        if "gamma" in text and "gamma_factors" not in text:
            raise type(err)(
                f"{text} (in fracture_grid_3d: gamma = cell_size / gamma_factors, "
                f"(line, surface, volume) = ({', '.join(f'{v:.3g}' for v in gamma)}); "
                f"raise gamma_factors, or give a smaller cell_size)") from err
        if "h0" in text:
            raise type(err)(f"{text} (in fracture_grid_3d h0 is cell_size = {ds:g}: give a "
                            f"smaller cell_size)") from err
        raise
    return replace(G, _info=dict(G.info, intersections=inter, grids_1d=g1, grids_2d=g2))
