"""High-level 3D builder: :func:`composite_pebi_grid_3d`, a PEBI grid of a box with a
Cartesian background whose cells trace well paths (multilateral, crossing).

Data flow
---------
1. A Cartesian lattice of background sites (cell centres) fills the box.
2. Well sites (:func:`~pebigrid.sites.cell_sites_3d.line_sites_3d`) are placed along the
   paths; branching and crossing points are shared sites.
3. Background sites inside the sphere of any well site (radius: its spacing along the
   path) are removed (:func:`~pebigrid.sites.cell_sites_3d.line_conflict_removal_3d`),
   so consecutive well cells always share a face.
   With fault surfaces (:func:`~pebigrid.sites.face_sites_3d.surface_sites_3d`) the
   surfaces come first: their pair and tip sites are fixed, well and background sites
   inside a vertex sphere are removed, and ``face_constraint`` labels the face between
   the two sites of every triangle (checked: it exists and lies on the triangle's plane).
4. The 3D PEBI grid of all sites in the box (:func:`pebigrid.clipped_pebi_3d`;
   :func:`pebigrid.mirrored_pebi_3d` where near-cospherical sites defeat the clipping
   kernel, ``G.info["builder"]`` says which); cells are
   labelled with the path that generated them (``cell_constraint``) and
   ``G.info["well_cells"]`` lists the cells along every path, in order.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from .._options import numbers
from .budget import check_cells, polyline_length, surface_area
from .._deprecation import renamed
from .._stages import stage
from ..errors import (ConstraintConflictError, InvalidGeometryError, OptionError,
                      PebigridError)
from ..geometry.polyhedra import box_domain
from ..grid.core import Grid

__all__ = ["composite_pebi_grid_3d"]

#: Well sites closer than this fraction of their spacing to the box are not sites (a well
#: entering through the top: its first site lies on the boundary); they still clear the
#: background around them, so the next well cell reaches the boundary.
_ON_BOUNDARY = 1e-3
#: With protection sites, background sites keep this many spacings from every well site:
#: the corners of a well cell bounded by its neighbours and a ring of six (half-length
#: s/2, inradius d/2) lie about 0.76 s from its site (s = d), so background sites beyond
#: twice that cannot touch it (a heuristic for staggered rings; the tests check it).
_PROT_CLEAR = 1.6


def _cell_size_3d(cell_size, size):
    h = numbers("cell_size", cell_size, "a number or (dx, dy, dz)")
    if h.size == 1:
        h = np.repeat(h, 3)
    if h.shape != (3,) or not np.all(np.isfinite(h) & (h > 0)):
        raise OptionError(
            f"cell_size must be a positive number or (dx, dy, dz), got {cell_size!r}")
    if np.any(h > size * (1 + 1e-12)):
        raise OptionError(
            f"cell_size {tuple(h.tolist())} is larger than the domain {tuple(size.tolist())}")
    return h


def _lattice_3d(origin, size, h):
    """Cell centres of the Cartesian grid with ``round(size / h)`` cells per axis."""
    n = np.maximum(1, np.round(size / h)).astype(int)
    axes = [origin[i] + (np.arange(n[i]) + 0.5) * (size[i] / n[i]) for i in range(3)]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    return np.column_stack([X.ravel(), Y.ravel(), Z.ravel()]), n


def _check_budget_3d(size, h, faults, fc, wells, cc, max_cells):
    """Refuse, before allocating, a build estimated past ``max_cells`` (builders.budget)."""
    try:
        fc, cc = float(fc), float(cc)
    except (TypeError, ValueError):
        return   # the builder names bad factors itself
    if not (fc > 0 and cc > 0):
        return
    hm = float(np.min(h))
    estimate = (float(np.prod(size)) / float(np.prod(h))
                + 2.0 * surface_area(faults) / (fc * hm) ** 2
                + polyline_length(wells) / (cc * hm))
    check_cells(estimate, max_cells, f"cell_size {hm:g} on a "
                                     f"{' x '.join(f'{v:g}' for v in size)} box")


@renamed(cc_size_function="cc_rho", fc_offset="offset_factor")
def composite_pebi_grid_3d(cell_size: float | ArrayLike, domain_size: ArrayLike, *,
                           face_constraints: Sequence = (),
                           cell_constraints: Sequence[ArrayLike] = (),
                           cc_factor: float = 1.0,
                           cc_rho: Callable | Sequence | None = None,
                           prot_layer: bool = False, prot_d: float | None = None,
                           fc_factor: float = 1.0, fc_rho: Callable | None = None,
                           offset_factor: float = 0.3,
                           origin: ArrayLike = (0.0, 0.0, 0.0),
                           max_cells: float | None = None) -> Grid:
    """3D PEBI grid of a box with a Cartesian background whose cells trace well paths.

    Parameters
    ----------
    cell_size : float or (dx, dy, dz) [m]
        Background cell size; each axis gets ``round(size / h)`` equal cells, so the
        lattice fills the box exactly.
    domain_size : (width, height, depth) [m]
        The box ``[0, width] x [0, height] x [0, depth]`` (shifted by ``origin``).
    face_constraints : sequence, default ()
        Fault surfaces, each a planar polygon ``(k, 3)`` array_like of float [m]
        (clipped to the box and triangulated with triangles of side ``fc_factor`` times
        the smallest background cell size) or a triangulated surface ``(points (m, 3),
        triangles (t, 3))`` (used as given; triangles with a vertex outside the box are
        dropped, so such a surface stops up to one triangle short of the box).  The
        triangles become faces of the grid (:func:`pebigrid.surface_sites_3d`).
        Surfaces must not intersect or come within about a triangle size of each other
        (not supported yet: :class:`~pebigrid.errors.ConstraintConflictError`).
    cell_constraints : sequence of (k, 3) array_like of float [m]
        Well paths (a single point ``(3,)`` is a one-cell well).  A multilateral well is
        several polylines, each branch starting on a vertex or a segment of another;
        crossing paths are split at the crossing (one shared cell).  Paths must lie in the
        closed box; a well may start or end on the boundary.
    cc_factor : float, default 1.0
        Distance between well sites relative to the smallest background cell size
        (MRST ``CCFactor``; the chapter's multilateral example uses 0.5).
    cc_rho : callable or sequence of callables, optional
        ``f(xyz) -> factor`` further scaling the well-site spacing along the paths (one for
        all paths or one per path), see :func:`pebigrid.line_sites_3d`.
    prot_layer : bool, default False
        Protection sites around the wells (:func:`pebigrid.line_sites_3d`): on straight
        stretches of the paths the well cells, about ``prot_d`` across, become symmetric
        about the path, so their centroids lie on it.  The background then keeps out of spheres of radius ``1.6 max(spacing,
        prot_d)`` around well sites (so the rings alone bound the well cells) and
        ``0.75 prot_d`` around protection sites.  Protection cells are background cells
        (``cell_constraint == -1``).
    prot_d : float [m], optional
        Protection distance (default: the well-site spacing).
    fc_factor : float, default 1.0
        Triangle size on planar fault polygons relative to the smallest background cell
        size (MRST ``FCFactor``).
    fc_rho : callable, optional
        ``f(xyz) -> factor`` further scaling that triangle size (MRST ``FCRho``): a planar
        polygon is triangulated with the smallest factor at its vertices (in map
        coordinates, as given).
    offset_factor : float, default 0.3
        Distance of the fault sites from their triangle relative to its edge length (sets
        the vertex spheres, :func:`pebigrid.surface_sites_3d`'s ``offset_factor``).
    origin : (3,) float [m], default (0, 0, 0)
        Lower corner of the box (map coordinates need no shifting by the caller).
    max_cells : float, optional
        Refuse (``OptionError``, before allocating anything) a build estimated to make
        more cells than this, default :data:`pebigrid.builders.budget.MAX_CELLS` (20
        million); ``float("inf")`` switches the check off.

    Returns
    -------
    Grid
        ``kind="compositePebiGrid3D"``.  ``cell_constraint`` is the index of the path
        whose sites generated a cell (a site shared by several paths: the lowest index),
        -1 for background cells.  ``G.info["well_cells"]`` lists, per path, its cells in
        order along it, consecutive cells sharing a face (junction cells appear in every
        path through them).  ``G.info`` also records ``num_cell_sites``,
        ``num_background_sites``, ``num_background_sites_removed``,
        ``num_well_sites_on_boundary`` (well sites on the box that clear the background
        but generate no cell), ``num_junctions``, ``lattice_shape`` and the well-site
        ``cc_spacing``; ``boundary_segment`` is the box plane of a boundary face
        (``G.info["boundary_planes"]``).  With face constraints, ``face_constraint`` is
        the index of the surface a face lies on (-1 for none); ``G.info`` adds
        ``fault_faces`` (per surface triangle, its face), ``fault_triangles`` (the
        triangulated surfaces: ``(points, triangles, triangle_surface)``),
        ``num_face_sites``, ``num_tip_sites_dropped``, ``num_well_sites_removed``
        (well sites inside a fault sphere: the surface wins, as in 2D; the well cells
        either side of the fault then connect through the fault cells),
        ``fault_overreach`` (per surface, how far [m] its faces run past its outline: 0
        where they trace it; NaN for a triangulated surface, not measured),
        ``fault_overreach_faces`` and ``fault_overreach_at`` (how many faces, and the
        centroid of the farthest) and ``fault_refinements`` (times ``fc_factor`` was
        halved for that, below).

    Raises
    ------
    InvalidGeometryError
        Bad sizes, a path or surface that is malformed or leaves the box (naming it).
    ConstraintConflictError
        Fault surfaces that intersect or come too close to each other; a fault meeting a
        box face at less than about 60 degrees (the message names the face and the
        angle: the sites of the thin wedge between them cannot stay inside the box); a
        surface triangle that did not become a face (never silently).

    Notes
    -----
    The builder measures its faults' faces against their polygons
    (:func:`pebigrid.testing.face_conformity_3d`).  Where a rim's tip sites could not be
    placed, the faces there run on past the fault's outline; the build is then repeated
    with the fault triangles halved (``fc_factor / 2``, at most twice), and faces still
    running past an outline (a rim a small fraction of a cell from a box face) are
    reported with a warning.
    Centroids of well cells are not forced onto the paths: where a path runs obliquely
    through the lattice, the background sites around it are not symmetric and the well
    cells' centroids move off the path by a few per cent of the cell size (the test suite
    measures this).  Quadtree refinement around wells (MRST ``mlqt``) is not implemented.

    See Also
    --------
    pebigrid.line_sites_3d, pebigrid.mirrored_pebi_3d
    MRST ``compositePebiGrid3D``.

    Examples
    --------
    >>> well = [[0.1, 0.5, 0.5], [0.9, 0.5, 0.5]]            # a horizontal well
    >>> G = composite_pebi_grid_3d(0.2, (1, 1, 1), cell_constraints=[well])
    >>> G.info["well_cells"][0].size, int((G.cell_constraint == 0).sum())
    (5, 5)
    >>> round(float(G.geometry.cell_volumes.sum()), 12)
    1.0
    """
    args = dict(cell_size=cell_size, domain_size=domain_size,
                face_constraints=face_constraints, cell_constraints=cell_constraints,
                cc_factor=cc_factor, cc_rho=cc_rho, prot_layer=prot_layer, prot_d=prot_d,
                fc_factor=fc_factor, fc_rho=fc_rho, offset_factor=offset_factor,
                origin=origin, max_cells=max_cells)
    G = _composite_once(**args)
    kept = tried = 0
    while _worst_overreach(G) > 0 and tried < _FAULT_REFINEMENTS:
        tried += 1
        try:
            H = _composite_once(**dict(args, fc_factor=float(fc_factor) / 2 ** tried))
        except PebigridError:
            break         # finer triangles conflict (or exceed the budget): keep this one
        # (kept only if it helps: beside a box face the overreach is the gap's width)
        if _worst_overreach(H) < 0.5 * _worst_overreach(G):
            G, kept = H, tried
    if "fault_overreach" in G.info:
        G = dataclasses.replace(G, _info=dict(G.info, fault_refinements=kept))
        _warn_overreach(G, tried)
    return G


def _composite_once(cell_size, domain_size, *, face_constraints, cell_constraints,
                    cc_factor, cc_rho, prot_layer, prot_d, fc_factor, fc_rho,
                    offset_factor, origin, max_cells) -> Grid:
    """One build of :func:`composite_pebi_grid_3d` at the given ``fc_factor``."""
    from ..sites.cell_sites_3d import line_sites_3d
    from ..sites.conflicts import conflict_mask
    from ..voronoi.clipped_3d import box_pebi_3d
    from ..voronoi.mirrored_3d import mirrored_pebi_3d

    if face_constraints is None:
        face_constraints = ()
    try:
        nfc = len(face_constraints)
    except TypeError:
        raise InvalidGeometryError("face_constraints must be a sequence of surfaces") from None
    o, size = box_domain(domain_size, origin)
    h = _cell_size_3d(cell_size, size)
    _check_budget_3d(size, h, face_constraints, fc_factor, cell_constraints, cc_factor,
                     max_cells)
    fcf = float(fc_factor)
    if not (np.isfinite(fcf) and fcf > 0):
        raise OptionError(f"fc_factor must be positive, got {fc_factor!r}")
    cc = float(cc_factor)
    if not (np.isfinite(cc) and cc > 0):
        raise OptionError(f"cc_factor must be positive, got {cc_factor!r}")
    if cell_constraints is None:
        cell_constraints = ()
    bg, shape = _lattice_3d(o, size, h)
    hw = cc * float((size / shape).min())
    stage("well sites", len(cell_constraints), "wells")
    ws = line_sites_3d(cell_constraints, hw, cc_rho=cc_rho,
                       prot_layer=bool(prot_layer), prot_d=prot_d)
    npaths = len(ws.path_sites)
    lo, hi = o, o + size
    fs = None
    if nfc:
        from ..sites.face_sites_3d import surface_sites_3d

        # in a frame with the box corner at the origin: no digits lost in map coordinates
        local = [_shift_surface(sf, o, k) for k, sf in enumerate(face_constraints)]
        rho = None if fc_rho is None else (lambda x: fc_rho(np.asarray(x) + o))
        stage("fault-surface sites", nfc, "faults")
        fs = surface_sites_3d(local, fcf * float((size / shape).min()), fc_rho=rho,
                              offset_factor=offset_factor, bbox=(np.zeros(3), size))
    L = float(np.linalg.norm(size))
    tol = 1e-9 * L + 64 * np.finfo(float).eps * float(np.abs(np.r_[lo, hi]).max())
    if ws.num_sites:
        out = np.maximum(lo - ws.sites, ws.sites - hi).max(axis=1)
        bad = np.flatnonzero(out > tol)
        if bad.size:
            s = int(bad[0])
            x = ws.sites[s]
            raise InvalidGeometryError(
                f"cell_constraints[{int(ws.site_constraint[s])}] leaves the domain near "
                f"({x[0]:.10g}, {x[1]:.10g}, {x[2]:.10g}) (box {tuple(lo.tolist())} to "
                f"{tuple(hi.tolist())})")
        gap = np.minimum(ws.sites - lo, hi - ws.sites).min(axis=1)
        use = gap > np.maximum(_ON_BOUNDARY * ws.spacing, tol)
        for k, idx in enumerate(ws.path_sites):
            if not use[idx].any():
                raise InvalidGeometryError(
                    f"cell_constraints[{k}] lies on the boundary of the domain: it has no "
                    f"site inside the box")
        if prot_layer:
            r = _PROT_CLEAR * np.maximum(ws.spacing, ws.protection_spacing.max(initial=0.0)
                                         if prot_d is not None else ws.spacing)
            removed = conflict_mask(bg, ws.sites, r)
            removed |= conflict_mask(bg, ws.protection, 0.75 * ws.protection_spacing)
        else:
            removed = conflict_mask(bg, ws.sites, ws.spacing)
    else:
        use = np.zeros(0, bool)
        removed = np.zeros(len(bg), bool)
    nwell_removed = 0
    if fs is not None:
        # the surface first: well sites inside a fault sphere go, background sites too
        fr = fs.radii
        in_f = conflict_mask(ws.sites - o, fs.points, fr * (1 - 1e-6))
        nwell_removed = int((use & in_f).sum())
        use = use & ~in_f
        removed |= conflict_mask(bg - o, fs.points, fr)
    prot = ws.protection
    if len(prot):
        pgap = np.minimum(prot - lo, hi - prot).min(axis=1)
        prot = prot[pgap > _ON_BOUNDARY * ws.protection_spacing + tol]
        if fs is not None and len(prot):
            prot = prot[~conflict_mask(prot - o, fs.points, fs.radii)]
    wsite = np.flatnonzero(use)
    bg_kept = bg[~removed]
    nf = fs.num_sites if fs is not None else 0
    fsites = fs.sites + o if fs is not None else np.zeros((0, 3))
    sites = np.vstack([fsites, ws.sites[wsite], prot, bg_kept])
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    stage("3D Voronoi cells", len(sites), "sites")
    g = box_pebi_3d(sites, corners)
    stage("fault faces, well cells and checks", g.num_cells, "cells")
    for attempt in (0, 1):
        # cell of every input site (-1 for merged duplicates)
        cell_of_input = np.full(len(sites), -1, np.int64)
        cell_of_input[g.site_index] = np.arange(g.num_cells)
        fc_label, fault_faces = None, None
        if fs is None:
            break
        try:
            fc_label, fault_faces = _label_fault_faces(g, fs, cell_of_input[:nf], o, L)
            break
        except ConstraintConflictError:
            if attempt or g.info.get("builder") != "clipped_pebi_3d":
                raise
            # the clipping kernel places the vertices of near-degenerate faces to ~1e-9
            # of the domain; Qhull's vertices of the mirrored grid lie on the planes
            g = mirrored_pebi_3d(sites, corners)
            g = dataclasses.replace(g, _info=dict(g.info, builder="mirrored_pebi_3d"))
    cell_of_well = np.full(ws.num_sites, -1, np.int64)
    cell_of_well[wsite] = cell_of_input[nf:nf + wsite.size]
    label = np.full(g.num_cells, -1, np.int64)
    ok = cell_of_well >= 0
    label[cell_of_well[ok]] = ws.site_constraint[ok]
    well_cells = []
    for idx in ws.path_sites:
        c = cell_of_well[idx]
        c = c[c >= 0]
        c = c[np.r_[True, c[1:] != c[:-1]]] if c.size else c
        c.flags.writeable = False
        well_cells.append(c)
    info = dict(g.info)
    info.update(num_cell_sites=int(wsite.size), num_background_sites=int(len(bg_kept)),
                num_background_sites_removed=int(removed.sum()),
                num_well_sites_on_boundary=int(ws.num_sites - wsite.size),
                num_junctions=int(ws.junctions.size), num_protection_sites=int(len(prot)), lattice_shape=tuple(shape.tolist()),
                cc_spacing=hw, num_cell_constraints=npaths, well_cells=well_cells,
                well_paths=_read_only_paths(cell_constraints),
                num_face_constraints=nfc, num_well_sites_removed=nwell_removed)
    extra = {}
    if fs is not None:
        read_only = fs.points + o
        read_only.flags.writeable = False
        info.update(num_face_sites=nf, num_tip_sites_dropped=fs.num_tips_dropped,
                    fault_faces=fault_faces,
                    fault_triangles=(read_only, fs.triangles, fs.triangle_surface))
        extra["face_constraint"] = fc_label
    G = dataclasses.replace(g, cell_constraint=label, kind="compositePebiGrid3D",
                            _info=info, **extra)
    if fs is not None:
        G = dataclasses.replace(G, _info=dict(info, **_fault_overreach(G, face_constraints,
                                                                         lo, hi)))
    return G


#: Times the fault triangles are halved where a fault's faces run past its outline.
_FAULT_REFINEMENTS = 2


def _fault_overreach(G: Grid, face_constraints, lo, hi) -> dict:
    """Per face constraint, how far [m] its labelled faces run past its polygon (0 where
    they trace it to 1e-9 of the box diagonal; NaN for a triangulated surface, which is
    not measured), and where: ``{"fault_overreach": [...], "fault_overreach_at": ...}``.
    Where a tip site of the rim cannot be placed (beside a rim running a small fraction
    of a cell from a box face, or where the rim's triangles are too coarse for it), the
    faces there run on past the rim."""
    from ..checks.conformity import face_conformity_3d

    r = face_conformity_3d(G, face_constraints, box=(lo, hi), tol=1e-9)
    reach = np.where(r.max_offset > 1e-9, r.max_offset * r.diameter, 0.0)
    reach = np.where(np.isnan(r.max_offset), np.nan, reach)
    at = [tuple(G.geometry.face_centroids[int(r.off_faces[k][0])].tolist())
          if r.off_faces[k].size else None for k in range(len(reach))]
    return dict(fault_overreach=[float(v) for v in reach], fault_overreach_at=at,
                fault_overreach_faces=[int(v) for v in r.num_off])


def _worst_overreach(G: Grid) -> float:
    return float(np.nanmax(G.info.get("fault_overreach", [0.0]) + [0.0]))


def _warn_overreach(G: Grid, tried: int) -> None:
    reach = np.nan_to_num(np.asarray(G.info["fault_overreach"], dtype=float))
    bad = np.flatnonzero(reach > 0)
    if bad.size:
        k = int(bad[0])
        x = G.info["fault_overreach_at"][k]
        warnings.warn(
            f"face_constraints[{k}]: {G.info['fault_overreach_faces'][k]} of its faces run "
            f"up to {reach[k]:.3g} past its outline near ({x[0]:.6g}, {x[1]:.6g}, "
            f"{x[2]:.6g}), also with fc_factor halved {tried} time(s) "
            f"({bad.size} fault(s) in all, G.info['fault_overreach']): the sites that "
            f"close its rim there do not fit (a rim running a fraction of a cell from a "
            f"box face); end the fault farther from the box, extend it through the box "
            f"face, or give a smaller fc_factor", stacklevel=4)


def _shift_surface(sf, o, k):
    """A surface in the box-local frame (validation happens in surface_sites_3d)."""
    if isinstance(sf, (tuple, list)) and len(sf) == 2:
        try:
            pts = np.asarray(sf[0], dtype=float)
        except (TypeError, ValueError):
            raise InvalidGeometryError(
                f"face_constraints[{k}]: points must be numeric coordinates") from None
        return (pts - o if pts.ndim == 2 and pts.shape[-1] == 3 else pts, sf[1])
    try:
        p = np.asarray(sf, dtype=float)
    except (TypeError, ValueError):
        raise InvalidGeometryError(
            f"face_constraints[{k}] must be a (k, 3) polygon or (points, triangles)") from None
    return p - o if p.ndim == 2 and p.shape[-1] == 3 else p


def _label_fault_faces(g: Grid, fs, cells, o, L):
    """``face_constraint`` from the pair sites; every pair must share a face lying on
    its triangle's plane (raises otherwise)."""
    from ..errors import ConstraintConflictError

    nt = len(fs.triangles)
    ca = cells[fs.pairs[:, 0]]
    cb = cells[fs.pairs[:, 1]]
    lost = np.flatnonzero((ca < 0) | (cb < 0))
    if lost.size:
        raise ConstraintConflictError(
            f"{lost.size} fault site pair(s) generated no cell (merged as duplicates), "
            f"e.g. of face_constraints[{int(fs.triangle_surface[lost[0]])}]")
    nb = g.neighbors
    inner = np.flatnonzero((nb >= 0).all(axis=1))
    n = np.int64(g.num_cells)
    key_f = np.minimum(nb[inner, 0], nb[inner, 1]) * n + np.maximum(nb[inner, 0], nb[inner, 1])
    order = np.argsort(key_f)
    key_s = key_f[order]
    key_t = np.minimum(ca, cb) * n + np.maximum(ca, cb)
    pos = np.clip(np.searchsorted(key_s, key_t), 0, max(len(key_s) - 1, 0))
    found = key_s[pos] == key_t if len(key_s) else np.zeros(nt, bool)
    if not found.all():
        t = int(np.flatnonzero(~found)[0])
        x = fs.points[fs.triangles[t]].mean(axis=0) + o
        raise ConstraintConflictError(
            f"{int((~found).sum())} surface triangle(s) did not become a grid face, e.g. "
            f"of face_constraints[{int(fs.triangle_surface[t])}] near ({x[0]:.6g}, "
            f"{x[1]:.6g}, {x[2]:.6g})")
    faces = inner[order[pos]]
    # every node of a labelled face on its triangle's plane
    P, T = fs.points, fs.triangles
    nrm = np.cross(P[T[:, 1]] - P[T[:, 0]], P[T[:, 2]] - P[T[:, 0]])
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    fn = g.face_nodes
    cnt = np.diff(fn.indptr)[faces]
    rows = np.repeat(np.arange(nt), cnt)
    idx = np.concatenate([fn.indices[fn.indptr[f]:fn.indptr[f + 1]] for f in faces])
    off = np.abs(np.einsum("ij,ij->i", g.nodes[idx] - o - P[T[rows, 0]], nrm[rows]))
    worst = np.zeros(nt)
    np.maximum.at(worst, rows, off)
    if worst.max(initial=0.0) > 1e-9 * L:
        t = int(np.argmax(worst))
        raise ConstraintConflictError(
            f"a fault face of face_constraints[{int(fs.triangle_surface[t])}] leaves its "
            f"triangle's plane by {worst[t]:.3g} (tolerance {1e-9 * L:.3g})")
    label = np.full(g.num_faces, -1, np.int64)
    label[faces] = fs.triangle_surface
    faces.flags.writeable = False
    return label, faces


def _read_only_paths(paths) -> tuple:
    """The well paths as given, as read-only ``(k, 3)`` arrays (a point is ``(1, 3)``)."""
    out = []
    for path in paths:
        p = np.array(path, dtype=np.float64).reshape(-1, 3)
        p.flags.writeable = False
        out.append(p)
    return tuple(out)
