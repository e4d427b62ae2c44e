"""The 3D grid conforming to the surface grids (hierarchy level 3).

See :mod:`pebigrid.hierarchy` for the method."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from .._deprecation import renamed
from .._options import positive
from ..errors import ConstraintConflictError, InvalidGeometryError, OptionError
from ..geometry.polyhedra import box_domain
from ..grid.core import Grid
from .intersections import _CLEAR, _STRICT, _TOL, _as_polygon
from .surface_grid import (
    SurfaceGrid3D,
    _empty_pairs,
    _face_between,
    _near_balls,
    _surface_sites_3d,
)


def _lattice(o, size, h):
    n = np.maximum(1, np.round(size / h)).astype(int)
    axes = [o[i] + (np.arange(n[i]) + 0.5) * (size[i] / n[i]) for i in range(3)]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    return np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])


@renamed(ds="cell_size")
def volume_grid_3d(domain_size: ArrayLike, surfaces: Sequence[ArrayLike],
                   grids_2d: Sequence[SurfaceGrid3D], cell_size: float, gamma: float, *,
                   origin: ArrayLike = (0.0, 0.0, 0.0),
                   min_gamma: float | None = None) -> Grid:
    """3D PEBI grid of a box whose faces trace the surfaces' 2D grids.

    Parameters
    ----------
    domain_size : (width, height, depth) [m]
        The box ``origin + [0, width] x [0, height] x [0, depth]``.
    surfaces : sequence of (k, 3) array_like of float [m]
        The surfaces (as given to :func:`surface_intersections_3d`); each must lie in the
        closed box.
    grids_2d : sequence of SurfaceGrid3D
        From :func:`surface_grid_3d`, one per surface.
    cell_size : float [m]
        Spacing of the Cartesian background sites (cell centres, ``round(size / ds)`` per
        axis).
    gamma : float [m]
        Offset of the 2D sites from their plane (the chapter's ``gamma(3) = ds / 8``);
        must be smaller than the ``gamma`` of :func:`surface_grid_3d`.  Where surfaces
        meet at a sharp angle it is lowered, on the surfaces joined by lines, to ``0.8``
        of the largest offset keeping every 2D cell a face (about
        ``gamma_2 tan(theta / 2)``), see ``G.info["surface_gamma"]``.
    origin : (3,) array_like of float [m], default (0, 0, 0)
        Lower corner of the box (map coordinates need no shifting).
    min_gamma : float [m], optional
        Smallest offset allowed near sharp angles; default ``gamma / 4`` (with the
        chapter's offsets: angles down to about 18 degrees).  ``min_gamma = gamma`` keeps
        the offset fixed.

    Returns
    -------
    Grid
        ``kind="volumeGrid3D"``, built by :func:`pebigrid.clipped_pebi_3d`
        (:func:`pebigrid.mirrored_pebi_3d` where its kernel cannot resolve the
        cospherical sites along the lines; ``G.info["builder"]`` says which).
        ``face_constraint`` is the index of the surface a face lies on, -1 otherwise; every
        2D cell of every surface is exactly one face (its two sites are the 2D site moved
        ``+-gamma`` along the normal), lying on the plane to ``1e-9`` of the domain size.
        ``G.info`` adds ``surface_gamma`` (per surface, the offset used),
        ``surface_faces`` (per surface, the face of each 2D cell),
        ``surface_area_ratio`` (per surface, labelled face area over 2D grid area: above 1
        where a rim corner face runs past the rim), ``num_surface_sites``,
        ``num_tip_sites``, ``num_tip_sites_dropped`` and ``num_background_sites``.

    Raises
    ------
    InvalidGeometryError
        Bad sizes, a surface leaving the box, mismatched inputs.
    ConstraintConflictError
        A site of one surface inside a vertex ball of another: the surfaces meet at too
        sharp an angle (with the chapter's offsets ``ds / [1, 4, 8]``: measured fine
        down to 30 degrees for X and T crossings, refused at 10) or come too close;
        also a 2D cell that did not become a 3D face.  The message names the two
        surfaces and where.

    Notes
    -----
    Tip sites that fall outside the box or inside a vertex ball (a surface ending on
    another) are dropped; there the labelled faces may run past the rim by a fraction of
    a cell, which ``surface_area_ratio`` shows.

    See Also
    --------
    surface_grid_3d, pebigrid.mirrored_pebi_3d
    MRST ``volumeGrid3D``.

    Examples
    --------
    >>> from pebigrid import line_grid_3d, surface_grid_3d, surface_intersections_3d
    >>> surf = [[[0.5, 0.2, 0.2], [0.5, 0.8, 0.2], [0.5, 0.8, 0.8], [0.5, 0.2, 0.8]]]
    >>> I = surface_intersections_3d(surf)
    >>> g2 = surface_grid_3d(surf, line_grid_3d(I, 0.1), I, 0.1, 0.025)
    >>> G = volume_grid_3d([1, 1, 1], surf, g2, 0.1, 0.0125)
    >>> bool(np.isclose(G.geometry.cell_volumes.sum(), 1.0))
    True
    >>> bool(np.isclose(G.geometry.face_areas[G.face_constraint == 0].sum(), 0.36))
    True
    """
    import dataclasses

    from ..voronoi.clipped_3d import box_pebi_3d

    o, size = box_domain(domain_size, origin)
    h = positive("cell_size", cell_size)
    g = positive("gamma", gamma)
    g_min = g / 4 if min_gamma is None else positive("min_gamma", min_gamma)
    if g_min > g:
        raise OptionError(f"min_gamma = {g_min!r} exceeds gamma = {g!r}")
    try:
        ns = len(surfaces)
    except TypeError:
        raise InvalidGeometryError("surfaces must be a sequence of polygons") from None
    if len(grids_2d) != ns:
        raise InvalidGeometryError(
            f"grids_2d has {len(grids_2d)} grids, surfaces has {ns} polygons")
    L = float(np.linalg.norm(size))
    tol = _TOL * L
    for k in range(ns):
        p, _, _ = _as_polygon(surfaces[k], k)
        out = np.maximum(o - p, p - (o + size)).max()
        if out > tol:
            raise InvalidGeometryError(
                f"surfaces[{k}] leaves the domain (a vertex lies {out:.3g} outside the box): "
                f"the hierarchy takes fractures inside the box; end it inside, or use "
                f"pebigrid.composite_pebi_grid_3d, which clips faults to the box (but "
                f"takes no intersecting ones)")
        if not isinstance(grids_2d[k], SurfaceGrid3D) or grids_2d[k].surface != k:
            raise InvalidGeometryError(f"grids_2d[{k}] is not the surface grid of surfaces[{k}]")
    gam, g_need = _component_gammas(grids_2d, g, g_min, o, tol)
    ups, dns, tips, tip_s, V, R2, V_s = [], [], [], [], [], [], []
    for k in range(ns):
        up, dn, tp, v, r2, _ = _surface_sites_3d(grids_2d[k], float(gam[k]), o)
        ups.append(up)
        dns.append(dn)
        tips.append(tp)
        tip_s.append(np.full(len(tp), k))
        V.append(v)
        R2.append(r2)
        V_s.append(np.full(len(v), k))
    npairs = [len(u) for u in ups]
    pair_surf = np.repeat(np.arange(ns), npairs)
    P = np.vstack(ups + dns) if ns else np.zeros((0, 3))
    psurf = np.concatenate([pair_surf, pair_surf]) if ns else np.zeros(0, np.int64)
    T = np.vstack(tips) if ns else np.zeros((0, 3))
    tsurf = np.concatenate(tip_s) if ns else np.zeros(0, np.int64)
    V = np.vstack(V) if ns else np.zeros((0, 3))
    R2 = np.concatenate(R2) if ns else np.zeros(0)
    vsurf = np.concatenate(V_s) if ns else np.zeros(0, np.int64)
    # pair sites of another surface inside a vertex ball: refused
    bad = _empty_pairs(V, R2, P, None, _STRICT)
    bad = [(c, p) for c, p in bad if vsurf[c] != psurf[p]] or bad
    if bad:
        c, p = max(bad, key=lambda cp: R2[cp[0]] - np.sum((P[cp[1]] - V[cp[0]]) ** 2))
        a, b = sorted((int(vsurf[c]), int(psurf[p])))
        x = V[c] + o
        ga = float(gam[int(vsurf[c])])
        need = float(min(g_need[a], g_need[b]))
        hint = (f"the faces need gamma <= {need:.3g}, below min_gamma = {g_min:.3g}"
                if 0 < need < g_min else "the 2D grids cross each other")
        raise ConstraintConflictError(
            f"surfaces[{a}] and surfaces[{b}] meet at too sharp an angle or come too close "
            f"near ({x[0]:.6g}, {x[1]:.6g}, {x[2]:.6g}): the 3D sites of one break the faces "
            f"of the other at gamma = {ga:.3g} ({hint}; pass a smaller min_gamma, or a "
            f"larger gamma to surface_grid_3d)")
    # tips: inside the box, outside every ball
    keep = np.all((T > tol) & (T < size - tol), axis=1)
    for c, p in _empty_pairs(V, R2, T, None, _STRICT):
        keep[p] = False
    T, tsurf = T[keep], tsurf[keep]
    # background lattice outside every (slightly enlarged) ball
    bg = _lattice(np.zeros(3), size, h)
    drop = np.zeros(len(bg), bool)
    if len(V):
        for lst in cKDTree(bg).query_ball_point(V, np.sqrt(R2 * (1 + _CLEAR))):
            drop[lst] = True
    bg = bg[~drop]
    sites = np.vstack([P, T, bg]) + o
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)]) * size + o
    G = box_pebi_3d(sites, corners)
    cell_of = np.full(len(sites), -1, np.int64)
    cell_of[G.site_index] = np.arange(G.num_cells)
    label = np.full(G.num_faces, -1, np.int64)
    surface_faces, ratio = [], []
    start = 0
    half = len(P) // 2
    fa = G.geometry.face_areas
    for k in range(ns):
        idx = start + np.arange(npairs[k])
        start += npairs[k]
        f = _face_between(G, cell_of[idx], cell_of[idx + half])
        _check_surface_faces(G, grids_2d[k], f, k, o, tol)
        label[f] = k
        f.flags.writeable = False
        surface_faces.append(f)
        ratio.append(float(fa[f].sum() / grids_2d[k].grid.geometry.cell_volumes.sum()))
    info = dict(G.info)
    info.update(surface_gamma=tuple(float(x) for x in gam),
                surface_faces=tuple(surface_faces), surface_area_ratio=tuple(ratio),
                num_surface_sites=int(len(P)), num_tip_sites=int(len(T)),
                num_tip_sites_dropped=int((~keep).sum()), num_background_sites=int(len(bg)),
                num_background_sites_removed=int(drop.sum()))
    return dataclasses.replace(G, face_constraint=label, kind="volumeGrid3D", _info=info)


#: The offset chosen near a sharp line keeps this factor below the largest that keeps
#: every 2D cell a face (``2 |v - b| c > ...``, see :func:`_component_gammas`).
_GAMMA_MARGIN = 1.25


def _component_gammas(grids_2d, gamma, gamma_min, o, tol):
    """The 3D offset of every surface: ``gamma``, reduced on the surfaces joined by
    intersection lines (one offset per connected set: the sites around a line are
    cospherical only with equal offsets) to ``1 / _GAMMA_MARGIN`` of the largest offset
    that keeps every 2D cell of the set a face, never below ``gamma_min``.

    For a vertex ``v`` of a 2D cell of surface ``k`` (site ``s``) and a 2D site ``b`` of
    surface ``j`` with normal ``n``, the 3D sites ``b +- g n`` stay out of the ball
    ``|x - v|^2 < |v - s|^2 + g^2`` exactly when ``D = |v - b|^2 - |v - s|^2 > 2 g c``,
    ``c = |(v - b) . n|``: the bound is ``D / (2 c)``.  Near a line where the surfaces
    meet at ``theta``, the pair sites give ``g < gamma_2 tan(theta / 2)``.  Also returns
    the bound per surface (0 where none applies or a 2D site already lies in a ball:
    the exact check that follows refuses those)."""
    ns = len(grids_2d)
    parent = list(range(ns))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    owner: dict[int, int] = {}
    for k, g2 in enumerate(grids_2d):
        for li in np.asarray(g2.lines).tolist():
            if li in owner:
                parent[find(k)] = find(owner[li])
            else:
                owner[li] = k
    comp = np.array([find(k) for k in range(ns)], np.int64)
    need = np.full(ns, np.inf)
    data = []
    for g2 in grids_2d:
        _, _, _, v, r2, _ = _surface_sites_3d(g2, 0.0, o)
        data.append((v, r2, g2.to_3d(g2.grid.sites) - o, g2.normal))
    for k in range(ns):
        v, r2, _, _ = data[k]
        for j in range(ns):
            if j == k or comp[j] != comp[k] or not len(v):
                continue
            b, n = data[j][2], data[j][3]
            ci, bi, w, D = _near_balls(v, r2, b, 2 * gamma)
            if not len(ci):
                continue
            c = np.abs(w @ n)
            lim = np.where(c > tol, D / (2 * np.maximum(c, tol)), np.inf)
            lim = np.where(D < -r2[ci] * _STRICT - tol * tol, 0.0, lim)
            lo = float(lim.min())
            need[k] = min(need[k], lo)
            need[j] = min(need[j], lo)
    gam = np.full(ns, float(gamma))
    for r in np.unique(comp):
        m = comp == r
        lo = float(need[m].min())
        if lo < gamma * _GAMMA_MARGIN:
            gam[m] = max(gamma_min, lo / _GAMMA_MARGIN) if lo > 0 else gamma
    return gam, np.where(np.isfinite(need), need, 0.0)


def _check_surface_faces(G: Grid, g2: SurfaceGrid3D, f, k, o, tol):
    """Every 2D cell is a face whose nodes lie on the plane and whose area is at least the
    cell's (never less: a site of something else cut it)."""
    if np.any(f < 0):
        i = int(np.flatnonzero(f < 0)[0])
        x = g2.to_3d(g2.grid.sites[i])[0]
        raise ConstraintConflictError(
            f"surfaces[{k}]: 2D cell {i} near ({x[0]:.6g}, {x[1]:.6g}, {x[2]:.6g}) did not "
            f"become a face of the 3D grid")
    fn = G.face_nodes
    cnt = fn.counts[f]
    start = np.repeat(fn.indptr[f], cnt)
    within = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    nodes = G.nodes[fn.indices[start + within]]
    off = np.abs((nodes - g2.centre) @ g2.normal)
    if off.max(initial=0.0) > tol:
        raise ConstraintConflictError(
            f"surfaces[{k}]: a labelled face leaves the plane by {off.max():.3g} "
            f"(tolerance {tol:.3g})")
    a3 = G.geometry.face_areas[f]
    a2 = g2.grid.geometry.cell_volumes
    short = np.flatnonzero(a3 < a2 * (1 - 1e-7) - tol * tol)
    if short.size:
        i = int(short[0])
        x = g2.to_3d(g2.grid.sites[i])[0]
        raise ConstraintConflictError(
            f"surfaces[{k}]: the face of 2D cell {i} near ({x[0]:.6g}, {x[1]:.6g}, "
            f"{x[2]:.6g}) is smaller than the cell ({a3[i]:.6g} < {a2[i]:.6g}): another "
            f"site cut it")
