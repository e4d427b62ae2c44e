"""The 0D-3D PEBI-conformity hierarchy (chapter 1.4.3, MRST ``upr``'s
``surfaceIntersections3D``, ``lineGrid3D``, ``surfaceGrid3D``, ``volumeGrid3D``).

A 3D PEBI grid whose faces trace intersecting planar fractures is built one dimension at
a time, each level conforming to the one below:

0. :func:`surface_intersections_3d`: the pairwise intersection segments of the convex
   planar polygons (1D *lines*), the points where three surfaces meet (*0D points*), and
   the lines split there so that lines meet only at their end points.
1. :func:`line_grid_3d`: a 1D grid of every line.  The site nearest a 0D point lies at
   exactly ``gamma`` from it on every line through the point; the others are spread
   equidistantly at about ``ds``.  1D cells are the 1D Voronoi cells clipped to the line.
2. :func:`surface_grid_3d`: a 2D PEBI grid of every polygon, in the polygon's plane.  Every
   1D site is duplicated at ``+-gamma`` along the in-plane normal of its line, so the
   bisector of the pair is the line; one site on the circle through the last pair,
   centred at the free end of a line that ends inside the polygon, stops the chain of
   faces there (of the arc beyond the end, the point farthest from the other surface of
   the line).  Background sites come from DistMesh
   (:func:`pebigrid.distmesh_2d`, constraint sites fixed); those inside the *vertex
   circles* (centred at a 1D node ``v``, radius ``sqrt(|v - p|^2 + gamma^2)``, ``p`` its
   1D site) are removed.  Because ``|x - y|^2 - |x - q|^2`` is affine in ``x``, a pair's
   face covers a whole 1D cell exactly when no other site lies in the circles of the
   cell's two end nodes: this is checked, and the 1D cells are checked to be faces.
   Background sites of one surface lying in the circumsphere ``|x - v| < |v - s|`` of a
   2D node of another surface sharing a line with it (sharp angles) would cut that
   surface's faces in 3D at any offset: they are removed and the grid rebuilt (a few
   rounds).
3. :func:`volume_grid_3d`: every 2D site is duplicated at ``+-gamma`` along the surface
   normal; a *tip site* beyond every rim edge of a 2D grid (in the plane, at distance
   ``sqrt(d^2 + gamma^2)`` from the edge, ``d`` the distance of the cell's site) makes the
   rim an edge of the 3D grid; Cartesian background sites inside a *vertex ball* (centred
   at a 2D grid node, radius ``sqrt(|v - s|^2 + gamma^2)``) are removed.  By the same
   affine argument every 2D cell is then exactly a face of the 3D grid; the balls are
   checked against every other site, and a site of another surface inside a ball (two
   surfaces meeting at a sharp angle, or too close) raises
   :class:`~pebigrid.errors.ConstraintConflictError` naming both surfaces and where.

The offsets must decrease with the dimension (the chapter uses ``gamma = ds / [1, 4, 8]``):
along a line where two surfaces meet at an angle ``theta`` the pair sites keep both
surfaces' faces only while ``tan(theta / 2) > gamma_3 / gamma_2`` (53 degrees with the
chapter's offsets).  :func:`volume_grid_3d` therefore computes, exactly, the largest
offset keeping every 2D cell a face (``D / (2 c)`` over the 2D nodes ``v`` and the other
surfaces' sites ``b``, ``D = |v - b|^2 - |v - s|^2``, ``c = |(v - b) . n_b|``) and uses
``1 / 1.25`` of it where that is below ``gamma_3``, on the surfaces joined by lines (one
offset per connected set: the sites around a line are cospherical only with equal
offsets; the offset cannot vary along a surface without making its faces power cells),
never below ``min_gamma`` (default ``gamma_3 / 4``).  Measured with the chapter's offsets
(``ds = 0.25``): two rectangles crossing along a line through both (X) or ending inside
one (T) are conformal from 90 down to 30 degrees (offset 0.0134 at 30, coverage 1,
overshoot <= 0.4 %, TPFA error 1e-12); the symmetric X down to 20.  Sharper angles (or
``min_gamma`` too large) are refused, naming both surfaces, never silently lost.  A line
crossing a rim obliquely (the chapter's vertical rectangle turned by 60 degrees or more
about the vertical) is still refused: the rim cells there are large.

One module per level: ``intersections`` (level 0), ``line_grid`` (1), ``surface_grid``
(2), ``volume_grid`` (3); :func:`fracture_grid_3d` (``pipeline``) runs them all in one
call.  (Before 0.2 this text and these names lived in ``pebigrid.hierarchy_3d``.)
"""

from __future__ import annotations

from .._lazy import lazy_exports

_NAMES = {
    "SurfaceIntersections3D": ".intersections",
    "elliptic_surface_3d": ".intersections",
    "surface_intersections_3d": ".intersections",
    "LineGrid3D": ".line_grid",
    "line_grid_3d": ".line_grid",
    "fracture_grid_3d": ".pipeline",
    "SurfaceGrid3D": ".surface_grid",
    "surface_grid_3d": ".surface_grid",
    "volume_grid_3d": ".volume_grid",
}

__all__ = list(_NAMES)
__getattr__, __dir__ = lazy_exports(__name__, _NAMES)
