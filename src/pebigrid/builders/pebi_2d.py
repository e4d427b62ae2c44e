"""High-level builders: PEBI grids that conform to faults, fractures and wells.

``composite_pebi_grid_2d`` fills the domain with a Cartesian background (optionally refined
around wells by quadtree levels); ``pebi_grid_2d`` with an unstructured background smoothed
by DistMesh.  Both place constraint sites first (:func:`~pebigrid.sites.face_sites.
surface_sites_2d`, :func:`~pebigrid.sites.cell_sites.line_sites_2d`), drop background sites
that would break conformity, build the clipped PEBI grid, label its faces and cells, and
verify that every 1D cell of every face constraint became a face — raising
:class:`~pebigrid.errors.ConstraintConflictError` otherwise, never returning a grid that
silently lost conformity.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import shapely
from scipy.spatial import cKDTree

from .._options import numbers, random_generator
from .budget import check_cells, polyline_length
from .._stages import stage
from ..errors import (ConstraintConflictError, ConvergenceWarning, InternalError,
                      InvalidGeometryError, OptionError, PebigridError)
from ..geometry.polygons import as_boundary, rectangle
from ..grid.core import Grid

__all__ = ["composite_pebi_grid_2d", "pebi_grid_2d"]

#: the DistMesh background counts as settled once no interior point moves more than this
#: fraction of its local cell size in a step: the sites' Voronoi cells no longer change
#: meaningfully (its own ``tol``, 1e-3, is far stricter than a grid needs)
_DISTMESH_SETTLED = 0.02


def _domain(domain_size, boundary, origin=(0.0, 0.0)):
    try:
        o = np.asarray(origin, dtype=float).ravel()
    except (TypeError, ValueError):
        o = np.zeros(0)
    if o.shape != (2,) or not np.all(np.isfinite(o)):
        raise InvalidGeometryError(f"origin must be two finite numbers, got {origin!r}")
    if boundary is None:
        if domain_size is None:
            raise OptionError("give domain_size=(width, height) or boundary=polygon")
        size = np.asarray(domain_size, dtype=float).ravel()
        if size.shape != (2,) or not np.all(np.isfinite(size) & (size > 0)):
            raise InvalidGeometryError(
                f"domain_size must be (width, height) with positive entries, got {domain_size!r}")
        return as_boundary(rectangle(size[0], size[1], origin=(o[0], o[1])))
    if domain_size is not None:
        raise OptionError("give either domain_size or boundary, not both")
    if np.any(o != 0):
        raise OptionError("origin places the domain_size box; a boundary polygon is already "
                          "in map coordinates")
    return as_boundary(boundary)


def _cell_size(cell_size, bnd, per_axis: bool):
    h = numbers("cell_size", cell_size)
    if h.size == 1:
        h = np.repeat(h, 2)
    if h.shape != (2,) or not per_axis and h[0] != h[1] and np.isfinite(h).all():
        raise OptionError(
            f"cell_size must be a scalar{' or (dx, dy)' if per_axis else ''}, got {cell_size!r}")
    if not np.all(np.isfinite(h) & (h > 0)):
        raise OptionError(
            f"cell_size must be finite and positive, got {cell_size!r}")
    x0, y0, x1, y1 = bnd.bounds
    if np.any(h > [x1 - x0, y1 - y0]):
        shown = f"{h[0]:.6g}" if h[0] == h[1] else f"({h[0]:.6g}, {h[1]:.6g})"
        raise OptionError(
            f"cell_size {shown} is larger than the domain ({x1 - x0:.6g} x {y1 - y0:.6g})")
    return h


def _check_optimize(optimize):
    if optimize not in (None, "cvt"):
        raise OptionError(f"optimize must be None or 'cvt', got {optimize!r}")
    return optimize


def _check_budget(bnd, hx, hy, faults, fc, wells, cc, max_cells):
    """Refuse, before allocating, a build estimated past ``max_cells`` (builders.budget)."""
    x0, y0, x1, y1 = bnd.bounds
    h = min(hx, hy)
    estimate = (bnd.polygon.area / (hx * hy) + 2.0 * polyline_length(faults) / (fc * h)
                + polyline_length(wells) / (cc * h))
    check_cells(estimate, max_cells, f"cell_size {h:g} (fc_factor {fc:g}, cc_factor "
                                     f"{cc:g}) on a {x1 - x0:g} x {y1 - y0:g} domain")


def _check_factor(name, value, lo=0.0, hi=np.inf, lo_open=True, hi_open=False):
    arr = numbers(name, value)
    if arr.size != 1:
        raise OptionError(f"{name} must be one number, got {value!r}")
    v = float(arr[0])
    ok = np.isfinite(v) and (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    if not ok:
        raise OptionError(f"{name} must lie in {'(' if lo_open else '['}{lo}, "
                                   f"{hi}{')' if hi_open else ']'}, got {value!r}")
    return v


def _node_arm_sources(V, S, own, g):
    """Sizes of 1D vertices as sources of the faults' own size field, raised along the
    arms of every node (ends, junctions) so that the field at the node is no smaller
    than the node's own size: ``own[v] >= own[n] - g |x_v - x_n|`` for the vertices ``v``
    of ``n``'s arms.  Near an acute junction the arms' vertices are small because the
    arms face each other (spacing ~ distance from the node times the sine of the angle);
    as sources they would shrink the node, hence its arms' vertices, once more at every
    placement.  A foreign fault passing the junction is not an arm: it still grades."""
    own = own.copy()
    deg = np.bincount(S.ravel(), minlength=len(V))
    nbr = [[] for _ in range(len(V))]
    for a, b in S.tolist():
        nbr[a].append(b)
        nbr[b].append(a)
    for n in np.flatnonzero((deg != 2) & (deg > 0)).tolist():
        reach = own[n] / g
        for first in nbr[n]:
            prev, v = n, first
            while True:
                d = float(np.hypot(*(V[v] - V[n])))
                if d >= reach:
                    break
                own[v] = max(own[v], own[n] - g * d)
                if deg[v] != 2:
                    break
                nxt = nbr[v][0] if nbr[v][0] != prev else nbr[v][1]
                prev, v = v, nxt
    return own


class _Constraints:
    """Face and cell constraint sites, with everything needed to label the grid."""

    def __init__(self, bnd, face_constraints, cell_constraints, h_fc, h_cc, *,
                 circle_factor, interpolate_fc, interpolate_cc, prot_layer, prot_d,
                 fc_size_function=None, cc_size_function=None, join_gaps=0.0,
                 merge_parallel=0.0, gradation=None, corner_size=None):
        from ..sites.cell_sites import line_sites_2d
        from ..sites.conflicts import conflict_mask
        from ..sites.face_sites import surface_sites_2d

        self.num_faces = len(face_constraints)
        self.num_cells = len(cell_constraints)
        self.circle_factor = circle_factor
        self.paths = list(cell_constraints)
        self.fs = None
        self.joins = []
        self.merges = []
        self.joined_lines = None
        pieces = None
        if self.num_faces and (join_gaps > 0 or merge_parallel > 0):
            face_constraints, pieces = self._resolution(face_constraints, bnd, h_fc,
                                                        fc_size_function, join_gaps,
                                                        merge_parallel)
        cs = None
        if self.num_cells:
            cs = line_sites_2d(cell_constraints, h_cc, prot_layer=prot_layer, prot_d=prot_d,
                               interpolate_cc=interpolate_cc, cc_rho=cc_size_function)
        if self.num_faces and (pieces is None or len(pieces[0])):
            # (none left where every constraint merged or was cut back to the outline)
            fc_size = fc_size_function
            if cs is not None and gradation is not None:
                # one size field: where a well (with its finer spacing) comes near a
                # fault, the fault's 1D cells grade down to the well's size
                from ..sites.size_field import SizeField

                wells = SizeField(h_fc, gradation, np.vstack([cs.sites, cs.protection]),
                                  np.concatenate([cs.spacing, cs.protection_spacing]))

                def fc_size(x, _user=fc_size_function, _wells=wells):
                    f = np.ones(len(x)) if _user is None else np.asarray(
                        _user(x), dtype=float).reshape(-1)
                    return np.minimum(f, _wells(x) / h_fc)
            self.fs = surface_sites_2d(face_constraints, h_fc, circle_factor=circle_factor,
                                       interpolate_fc=interpolate_fc, boundary=bnd.polygon,
                                       fc_rho=fc_size, pieces=pieces)
            if gradation is not None:
                self.fs = self._graded_face_sites(face_constraints, h_fc, fc_size,
                                                  gradation, circle_factor, interpolate_fc,
                                                  bnd, surface_sites_2d, pieces=pieces)
        self.cs = None
        if self.num_cells:
            import shapely

            inside = shapely.intersects_xy(bnd.polygon, cs.sites[:, 0], cs.sites[:, 1])
            for c in range(self.num_cells):
                if not inside[cs.site_constraint == c].any():
                    raise InvalidGeometryError(
                        f"cell constraint {c} lies entirely outside the domain")
            keep = inside.copy()
            pkeep = shapely.intersects_xy(bnd.polygon, cs.protection[:, 0],
                                          cs.protection[:, 1]) if len(cs.protection) else \
                np.zeros(0, bool)
            if self.fs is not None:
                # Face conformity first: well sites inside fault circles are dropped (the
                # fault's own cells carry the well there; see well_cells).
                keep &= ~conflict_mask(cs.sites, self.fs.vertices, self.fs.radii)
                if len(cs.protection):
                    pkeep &= ~conflict_mask(cs.protection, self.fs.vertices, self.fs.radii)
            if len(cs.protection):
                # protection sites must not crowd the well sites of another path
                d, j = cKDTree(cs.sites[keep]).query(cs.protection)
                pkeep &= d >= 0.5 * cs.protection_spacing
            self.cell_sites = cs.sites[keep]
            self.cell_spacing = cs.spacing[keep]
            self.cell_owner = cs.site_constraint[keep]
            self.prot_sites = cs.protection[pkeep]
            self.prot_spacing = cs.protection_spacing[pkeep]
            self.cs = cs
        else:
            self.cell_sites = np.zeros((0, 2))
            self.cell_spacing = np.zeros(0)
            self.cell_owner = np.zeros(0, np.int64)
            self.prot_sites = np.zeros((0, 2))
            self.prot_spacing = np.zeros(0)
        self.face_sites = self.fs.sites if self.fs is not None else np.zeros((0, 2))
        self.corners = None
        self.corner_sites = np.zeros((0, 2))
        if corner_size is not None:
            # convex cells at the reflex corners of the outline
            from ..sites.corner_sites import reflex_corner_sites

            avoid = [self.face_sites, self.cell_sites, self.prot_sites]
            radii = [np.zeros(len(a)) for a in avoid]
            if self.fs is not None:
                avoid.append(self.fs.vertices)
                radii.append(self.fs.radii * 1.02)
            self.corners = reflex_corner_sites(bnd, corner_size, avoid=np.vstack(avoid),
                                               avoid_radii=np.concatenate(radii))
            self.corner_sites = self.corners.sites
        self.fixed = np.vstack([self.face_sites, self.cell_sites, self.prot_sites,
                                self.corner_sites])

    def _resolution(self, lines, bnd, h_fc, fc_size_function, join_gaps, merge_parallel):
        """The face constraints with the features below the grid's resolution removed:
        near-parallel stretches merged (``merge_parallel``), then gaps at free ends joined
        (``join_gaps``), both as fractions of the local 1D cell size.  Returns the lines
        (one per constraint, for counting and options) and, where a merge split or
        dropped a constraint, its pieces as :func:`surface_sites_2d` takes them."""
        from ..geometry.gaps import join_gaps_2d
        from ..geometry.merge import merge_close_constraints_2d

        def tolerance(factor):
            def tol(x):
                f = np.ones(len(x)) if fc_size_function is None else np.asarray(
                    fc_size_function(x), dtype=float).reshape(-1)
                return factor * h_fc * f
            return tol
        parts = [[ln] for ln in lines]
        if merge_parallel > 0:
            parts, self.merges = merge_close_constraints_2d(lines, bnd,
                                                            tolerance(merge_parallel))
        flat = [p for ps in parts for p in ps]
        owner = np.repeat(np.arange(len(parts)), [len(ps) for ps in parts])
        if join_gaps > 0:
            flat, self.joins = join_gaps_2d(flat, bnd, tolerance(join_gaps), owner=owner)
        if not (self.merges or self.joins):
            return lines, None
        # a part trimmed at both ends onto one point (a stub between two crossings, or
        # between a crossing and the outline) is gone: it was below the resolution
        x0, y0, x1, y1 = bnd.bounds
        tiny = 1e-9 * float(np.hypot(x1 - x0, y1 - y0))
        keep = [float(np.sum(np.hypot(*np.diff(np.asarray(p), axis=0).T))) > tiny
                for p in flat]
        flat = [p for p, k in zip(flat, keep) if k]
        owner = owner[np.asarray(keep, bool)]
        per = [[] for _ in lines]
        for k, ln in zip(owner.tolist(), flat):
            per[k].append(np.asarray(ln))
        # the polylines the faces trace: one array per constraint, or a list of them for
        # a constraint that merging split (empty where all of it merged)
        self.joined_lines = [ps[0] if len(ps) == 1 else ps for ps in per]
        from ..geometry.polylines import split_lines

        # (a line or part now outside the domain is no error: the user's reached inside,
        # by a stub that was cut back to the outline or a stretch that merged)
        try:
            split = split_lines(flat, (), bnd.polygon, None, require_inside=False)
        except PebigridError as err:   # the input was valid: what joining made is not
            raise InternalError(
                f"the face constraints with sub-resolution gaps joined and strands merged "
                f"are not valid ({err}); please report this input. join_gaps=0 and "
                f"merge_parallel=0 trace the constraints as given") from err
        return lines, (split.pieces, owner[split.source])

    def _graded_face_sites(self, lines, h_fc, fc_size, gradation, circle_factor,
                           interpolate_fc, bnd, surface_sites_2d, slack=0.5, pieces=None):
        """The face sites again where the size field of their own 1D vertices (each
        vertex's size, graded by ``gradation``) lies below ``slack`` times a fault's
        spacing -- a fault passing a refined junction of others -- so that fault's 1D
        cells grade down too (one size field for all constraints); ``self.fs`` as it is
        otherwise, or if the second placement cannot conform."""
        from ..sites.size_field import SizeField

        fs = self.fs
        own = fs.radii / circle_factor
        own = _node_arm_sources(fs.vertices, fs.segments, own, gradation)
        field_ = SizeField(h_fc, gradation, fs.vertices, own)
        if not np.any(field_(fs.vertices) < slack * own):
            return fs

        def graded(x, _user=fc_size, _field=field_):
            f = np.ones(len(x)) if _user is None else np.asarray(
                _user(x), dtype=float).reshape(-1)
            return np.minimum(f, _field(x) / h_fc)
        try:
            return surface_sites_2d(lines, h_fc, circle_factor=circle_factor,
                                    interpolate_fc=interpolate_fc, boundary=bnd.polygon,
                                    fc_rho=graded, pieces=pieces,
                                    plain_nodes=getattr(fs, "_plain_nodes", None))
        except ConstraintConflictError:  # the first placement conforms: keep it
            return fs

    def sources(self):
        """Where the constraint sites demand a size: every 1D vertex of the face
        constraints with the size its circle stands for, every well and protection site
        with its spacing -- the sources of the grid's size field."""
        pts, hs = [np.zeros((0, 2))], [np.zeros(0)]
        if self.fs is not None:
            # the size a vertex's circle stands for: its radius over the circle factor
            # (the longer of its 1D cells; at a node, the node's size) -- background
            # cells much smaller than a circle would crowd around its rim
            pts.append(self.fs.vertices)
            hs.append(self.fs.radii / self.circle_factor)
        if len(self.cell_sites):
            pts.append(self.cell_sites)
            hs.append(self.cell_spacing)
        if len(self.prot_sites):
            pts.append(self.prot_sites)
            hs.append(self.prot_spacing)
        if len(self.corner_sites):
            c = self.corners
            pts.append(c.centres)
            hs.append(2.0 * c.radii)
        return np.vstack(pts), np.concatenate(hs)

    def remove_background_conflicts(self, bg, h_bg):
        """Background sites that keep every constraint conformal and do not crowd it
        (``h_bg``: the local size at every site, or one size for all)."""
        return bg[self.keep_background(bg, h_bg)]

    def refinements(self, field_, fraction=0.5):
        """Where the face constraints' 1D cells are below ``fraction`` of the requested
        size, one entry per cluster (its smallest 1D cell), with the likely reason."""
        from ..sites.size_field import SizeRefinement

        if self.fs is None:
            return []
        V, S, SC = self.fs.vertices, self.fs.segments, self.fs.segment_constraint
        L = np.linalg.norm(V[S[:, 1]] - V[S[:, 0]], axis=1)
        vs = np.full(len(V), np.inf)
        np.minimum.at(vs, S[:, 0], L)
        np.minimum.at(vs, S[:, 1], L)
        want = field_.requested(V)
        small = np.flatnonzero(vs < fraction * want)
        if small.size == 0:
            return []
        vcons = np.full(len(V), -1, np.int64)
        vcons[S[:, 0]] = SC
        vcons[S[:, 1]] = SC
        deg = np.bincount(S.ravel(), minlength=len(V))
        # clusters: small vertices closer than the request to one another
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        # (each joined to its nearest few within its request: the pairs within the
        # largest request of all would be quadratic in a long refined stretch)
        n = small.size
        d, j = cKDTree(V[small]).query(V[small], k=min(9, n),
                                       distance_upper_bound=float(want[small].max()))
        d, j = d.reshape(n, -1), j.reshape(n, -1)
        ok = (j < n) & (d < want[small][:, None])
        rows = np.broadcast_to(np.arange(n)[:, None], j.shape)[ok]
        _, lab = connected_components(coo_matrix(
            (np.ones(rows.size), (rows, j[ok])), shape=(n, n)))
        tree = cKDTree(V)
        out = []
        for c in np.unique(lab):
            m = small[lab == c]
            k = int(m[np.argmin(vs[m])])
            near = tree.query_ball_point(V[k], 2.0 * want[k])
            near = np.asarray(near, np.int64)
            others = sorted({int(x) for x in vcons[near] if x >= 0 and x != vcons[k]})
            if (deg[near] >= 3).any():
                cs = sorted({int(vcons[k])} | set(others))
                why = f"junction of face_constraints{cs}"
            elif others:
                why = f"face_constraints[{int(vcons[k])}] close to face_constraints{others}"
            elif (deg[near] == 1).any():
                why = f"end of face_constraints[{int(vcons[k])}] (tip or boundary)"
            else:
                why = f"bend or short piece of face_constraints[{int(vcons[k])}]"
            out.append(SizeRefinement(point=(float(V[k, 0]), float(V[k, 1])),
                                      size=float(vs[k]), requested=float(want[k]),
                                      reason=why))
        return out

    def _fixed_size(self, bg, size):
        """A size at every constraint site: that of the nearest background site."""
        if len(self.fixed) == 0 or len(bg) == 0:
            return np.zeros(len(self.fixed))
        _, j = cKDTree(bg).query(self.fixed)
        return size[j]

    def keep_background(self, bg, h_bg):
        """Mask of the background sites :meth:`remove_background_conflicts` keeps."""
        from ..sites.conflicts import conflict_mask

        keep = np.ones(len(bg), bool)
        if self.fs is not None:
            keep &= ~conflict_mask(bg, self.fs.vertices, self.fs.radii * 1.02)
            d, _ = cKDTree(self.face_sites).query(bg)
            keep &= d > 0.5 * h_bg
        if len(self.cell_sites):
            keep &= ~conflict_mask(bg, self.cell_sites, self.cell_spacing)
        if len(self.prot_sites):
            keep &= ~conflict_mask(bg, self.prot_sites, 0.75 * self.prot_spacing)
        if len(self.corner_sites):
            keep &= ~conflict_mask(bg, self.corners.centres, self.corners.radii * 1.02)
        return keep

    def forbidden_circles(self):
        """Circles no background site may enter: the fault circles (conformity), and
        around well and protection sites the radii :meth:`remove_background_conflicts`
        keeps clear."""
        cen = [np.zeros((0, 2))]
        rad = [np.zeros(0)]
        if self.fs is not None:
            cen.append(self.fs.vertices)
            rad.append(self.fs.radii)
        if len(self.cell_sites):
            cen.append(self.cell_sites)
            rad.append(self.cell_spacing)
        if len(self.prot_sites):
            cen.append(self.prot_sites)
            rad.append(0.75 * self.prot_spacing)
        if len(self.corner_sites):
            cen.append(self.corners.centres)
            rad.append(self.corners.radii)
        return np.vstack(cen), np.concatenate(rad)

    def optimize_background(self, bg, bnd, optimize, options, field_=None):
        """Background sites moved to (near) their cells' centroids by CVT energy
        minimisation (:func:`pebigrid.cpg_2d`, density ``h^-4`` of the size field
        ``field_`` unless the options give one) with every constraint site fixed and
        kept out of the constraint circles; returns ``(bg, info)``."""
        if _check_optimize(optimize) is None:
            return bg, None
        from ..optimize.cvt import cpg_2d

        if len(bg) == 0:
            return bg, None
        opts = dict(max_iter=50)
        if field_ is not None:
            opts["density"] = field_.density()
        opts.update(options or {})
        cen, rad = self.forbidden_circles()
        # background sites on the boundary (DistMesh puts some there) stay put too
        inner = np.flatnonzero(shapely.contains_xy(bnd.polygon, bg[:, 0], bg[:, 1]))
        on_bnd = np.setdiff1d(np.arange(len(bg)), inner)
        # (projected onto the boundary for the optimiser: DistMesh leaves some a
        # round-off outside)
        ring = shapely.boundary(bnd.polygon)
        near = shapely.get_coordinates(shapely.shortest_line(
            shapely.points(bg[on_bnd]), ring)).reshape(-1, 2, 2)[:, 1]
        fixed = np.vstack([self.fixed, near])
        if inner.size == 0:
            return bg, None
        g = cpg_2d(bg[inner], bnd.polygon, fixed_points=fixed if len(fixed) else None,
                   forbidden_circles=(cen, rad) if len(cen) else None, **opts)
        nfix = len(fixed)
        out = bg.copy()
        free = g.site_index >= nfix
        out[inner[g.site_index[free] - nfix]] = g.sites[free]
        return out, dict(g.info["cvt"])

    def grid(self, bg, bnd, kind, h_bg, extra_info=None, short=2e-2, rounds=6,
             lattice=None, size_field=None):
        """Clipped PEBI grid of constraint and background sites, labelled and verified.

        A background site whose cell carries a face shorter than ``short`` times the
        size of its smaller cell, or ``short * h_bg`` (a near-degenerate meeting with
        other sites or a boundary corner) is dropped, first
        on the Delaunay triangulation (cheap, away from the boundary), then on the grid,
        which is rebuilt up to ``rounds`` times; constraint sites are never touched.
        ``lattice`` (a mask of ``bg``, with the local size ``(mask, size)``): sites still
        on a regular lattice, which make no short faces among themselves -- the first
        look for short faces is then a grid of the other sites' neighbourhoods only.
        ``size_field``: a cell much larger than a neighbour and than the field asks is
        split by a background site (:meth:`_split_sites`, up to twice), taken back
        where the largest neighbour ratio around it went up.
        ``extra_info`` joins ``G.info``.
        """
        from ..voronoi.clipped_2d import clipped_pebi_2d

        stage("Voronoi cells, labels and checks", len(self.fixed) + len(bg), "sites")
        nfix = len(self.fixed)
        intrinsic = _intrinsic_short_pairs(self.fixed, short)
        if lattice is not None:
            on_lattice, size = lattice
            kept = _delaunay_kept(self.fixed, bg, bnd, short, intrinsic, h_bg)
            bg, on_lattice, size = bg[kept], on_lattice[kept], size[kept]
            dropped = int((~kept).sum())
        else:
            bg, dropped = _drop_crowding_delaunay(self.fixed, bg, bnd, short, intrinsic,
                                                  h_bg)
        sites = np.vstack([self.fixed, bg])
        g = probe = None
        if lattice is not None and (~on_lattice).sum() < 0.5 * len(bg):
            # only where the sites left the lattice (and around the constraints) can
            # faces be short: look there first, build the whole grid once at the end
            centres = np.vstack([self.fixed, bg[~on_lattice]])
            radii = 4.0 * np.concatenate([self._fixed_size(bg, size), size[~on_lattice]])
            probe = _probe_grid(sites, bnd, centres, radii)
        if probe is None:
            g = probe = clipped_pebi_2d(sites, bnd.polygon)
        split_rounds = _SPLIT_ROUNDS if size_field is not None else 0
        tried = np.zeros((0, 2))
        pending = None
        # (the rounds count the drops and the looks at the whole grid, as without
        # splits; a split and its judgement take steps of their own, at most
        # 2 * _SPLIT_ROUNDS)
        attempt = 0
        while attempt <= rounds:
            last = attempt == rounds
            if g is None and (probe is None or last):
                # the probes found nothing more to drop (or the rounds ran out): the
                # whole grid again, and its own check
                g = probe = clipped_pebi_2d(sites, bnd.polygon)
            tiny = _short_faces(probe, short, h_bg)
            if probe is not g:
                tiny = tiny[probe.info["certified_face"][tiny]]
            drop = _crowding_sites(probe, tiny, nfix, h_bg, intrinsic) \
                if tiny.size and not last else np.zeros(0, np.int64)
            if drop.size == 0 and pending is not None:
                # once the drops it caused are done, a split site is taken back where
                # the largest neighbour ratio around it went up (on crowded ground it
                # can make a small cell of its own), judged on the same balls as before
                # (where another pair's ratio stays the largest around, it stays)
                pts, before, reach, ball = pending
                pending = None
                after = _local_max_ratio(_probe_grid(sites, bnd, pts, ball), pts, reach)
                undo = after > before * (1 + 1e-9)
                if undo.any():
                    bg = _without_sites(bg, pts[undo])
                    sites = np.vstack([self.fixed, bg])
                    g = None
                    probe = _probe_grid(sites, bnd, pts[undo], ball[undo])
                    continue
            split = np.zeros((0, 2))
            if drop.size == 0 and split_rounds and not last:
                split, split_size = self._split_sites(probe, size_field, tried, bnd.polygon)
            if split.size:
                # a cell several times the volume of a neighbour, and larger than the
                # size field asks: a background site splits it (judged within two sizes
                # of the split cell, on probes that are certain there)
                split_rounds -= 1
                reach = 2.0 * split_size
                # (balls that hold every cell within reach, and its neighbours' nodes)
                ball = _certain_ball(probe, split, reach)
                before = _local_max_ratio(_probe_grid(sites, bnd, split, ball), split,
                                          reach)
                pending = (split, before, reach, ball)
                tried = np.vstack([tried, split])
                bg = np.vstack([bg, split])
                sites = np.vstack([self.fixed, bg])
                g = None
                probe = _probe_grid(sites, bnd, split, ball)
                continue
            attempt += 1
            if drop.size == 0:
                if g is not None:
                    break
                probe = None
                continue
            # only the cells around the dropped sites change: the next round looks
            # there, on a grid of the sites near them (see _probe_grid)
            around = _site_xy(probe, nfix + drop)
            size = np.sqrt(probe.geometry.cell_volumes[
                np.searchsorted(probe.site_index, nfix + drop)])
            keep = np.ones(len(bg), bool)
            keep[drop] = False
            bg = bg[keep]
            dropped += drop.size
            sites = np.vstack([self.fixed, bg])
            g = None
            probe = _probe_grid(sites, bnd, around, 3.5 * size)
        if self.fs is not None:
            g = _nodes_to_circle_centres(g, self.fs)
        nfs = len(self.face_sites)
        ncs = len(self.cell_sites)
        cell_of_site = np.full(len(sites), -1, np.int64)
        first = np.r_[True, g.site_index[1:] != g.site_index[:-1]]
        cell_of_site[g.site_index[first]] = np.flatnonzero(first)
        face_label = np.full(g.num_faces, -1, np.int64)
        if self.fs is not None:
            face_label = self._label_faces(g, cell_of_site)
        cell_label = np.full(g.num_cells, -1, np.int64)
        cells = cell_of_site[nfs:nfs + ncs]
        ok = cells >= 0
        cell_label[cells[ok]] = self.cell_owner[ok]
        info = dict(g.info)
        info.update(num_face_sites=nfs, num_cell_sites=ncs,
                    num_protection_sites=len(self.prot_sites),
                    num_corner_sites=len(self.corner_sites), num_background_sites=len(bg),
                    num_background_sites_dropped_for_short_faces=dropped,
                    num_background_sites_added_to_split_cells=len(bg) - len(
                        _without_sites(bg, tried)))
        info["joined_gaps"] = [j.as_dict() for j in self.joins]
        info["merged_face_constraints"] = [m.as_dict() for m in self.merges]
        if self.joined_lines is not None:
            # the polylines the faces trace (the user's, with the gaps joined)
            info["joined_face_constraints"] = self.joined_lines
        if self.fs is not None:
            info["face_refinements"] = self.fs.refinements
            # per face constraint, the 1D cells actually traced, (k, 2, 2): with
            # interpolate_fc corners are cut by design (within 10% of the cell size)
            info["traced_face_constraints"] = self.fs.traced
        info.update(extra_info or {})
        out = Grid(nodes=g.nodes, face_nodes=g.face_nodes, cell_faces=g.cell_faces,
                   neighbors=g.neighbors, sites=g.sites, face_constraint=face_label,
                   cell_constraint=cell_label, boundary_segment=g.boundary_segment,
                   site_index=g.site_index, kind=kind, _info=info)
        if self.num_cells:  # the well cells need the grid itself
            out = self._keep_lost_wells(out)
            out = dataclasses.replace(out, _info=dict(
                out.info, well_cells=self._well_cells(out), well_paths=self._well_paths()))
        return out

    def _split_sites(self, g, field_, tried, polygon):
        """Background sites that split the cells of ``g`` more than
        :data:`_SPLIT_RATIO` times the volume of a neighbour and more than
        :data:`_SPLIT_OVERSIZE` times a hexagon of the size field at their centroid:
        one per such cell where a background site may go (:meth:`keep_background`,
        inside ``polygon``): its site's mirror image in its centroid, else
        its inner corner farthest from its site; none within half a local size of a site
        tried before (``tried``) or of another one added now.  On a probe grid only
        its certain faces are judged.  Returns ``(sites, size)``: the new sites and the
        size (square root of the volume) of the cells they split.

        Dropping a site that crowds a constraint (near-cocircular sites) leaves a hole
        that the constraint cell beside it fills, reaching deep into the background:
        Branets, 4.1 times the volume of the junction cell next to it."""
        vol = g.geometry.cell_volumes
        nb = g.neighbors
        a, b = nb[_certain_face_ratios(g) > _SPLIT_RATIO].T
        none = np.zeros((0, 2)), np.zeros(0)
        cells = np.unique(np.where(vol[a] >= vol[b], a, b))
        if cells.size == 0:
            return none
        h = field_(g.geometry.cell_centroids[cells])
        cells = cells[vol[cells] > _SPLIT_OVERSIZE * 0.5 * np.sqrt(3.0) * h ** 2]
        if cells.size == 0:
            return none
        on_bnd = np.zeros(g.num_nodes, bool)
        on_bnd[g.face_nodes.indices.reshape(-1, 2)[(nb < 0).any(axis=1)].ravel()] = True
        cn = g.cell_nodes
        out, split_size = [], []
        taken = tried
        for c in cells:
            # the site's mirror image in the centroid (the cell's far half becomes the
            # new cell), else its inner corners, farthest from its site first
            nodes = cn.row(c)
            nodes = nodes[~on_bnd[nodes]]
            centroid = g.geometry.cell_centroids[c]
            p = g.nodes[nodes]
            d = np.linalg.norm(p - g.sites[c], axis=1)
            p = np.vstack([2.0 * centroid - g.sites[c],
                           p[np.lexsort((nodes, -d))]])
            size = field_(p)
            ok = self.keep_background(p, size)
            ok &= shapely.contains_xy(polygon, p[:, 0], p[:, 1])
            if len(taken):
                dt, _ = cKDTree(taken).query(p)
                ok &= dt > 0.5 * size
            if ok.any():
                k = int(np.flatnonzero(ok)[0])
                out.append(p[k])
                split_size.append(np.sqrt(vol[c]))
                taken = np.vstack([taken, p[k:k + 1]])
        return np.asarray(out, float).reshape(-1, 2), np.asarray(split_size, float)

    def _keep_lost_wells(self, g):
        """A well none of whose sites survived (all inside faults' conformity circles: a
        point well closer to a fault than its circles' radius) is not lost: the cells it
        lies in are labelled with it (fault cells; for a point well the cell holding the
        point, whose site is the nearest), and a warning says so
        (``G.info["wells_in_fault_cells"]``)."""
        from scipy.spatial import cKDTree

        label = g.cell_constraint.copy()
        moved = []
        for c, path in enumerate(self.paths):
            if (label == c).any():
                continue
            p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
            cells = np.zeros(0, np.int64)
            if len(p) > 1:
                from ..grid.paths import path_cells_2d

                cells = np.asarray(path_cells_2d(g, p), dtype=np.int64)
            if cells.size == 0:  # a point, or a path along faces: the cells of the
                seg = np.linalg.norm(np.diff(p, axis=0), axis=1)   # nearest sites
                step = 0.1 * float(np.sqrt(np.min(g.geometry.cell_volumes)))
                n = np.maximum(2, np.ceil(seg / step).astype(int)) \
                    if len(p) > 1 else np.zeros(0, int)
                pts = np.vstack([p[:1]] + [p[k] + np.linspace(0, 1, m)[1:, None] *
                                           (p[k + 1] - p[k]) for k, m in enumerate(n)])
                near = np.asarray(cKDTree(g.sites).query(pts)[1]).reshape(-1)
                cells = near[np.sort(np.unique(near, return_index=True)[1])]
            cells = cells[label[cells] < 0]
            if cells.size == 0:
                continue
            label[cells] = c
            moved.append(c)
            warnings.warn(
                f"cell constraint {c} (a well at ({p[0, 0]:.10g}, {p[0, 1]:.10g})) lies "
                f"too close to a face constraint for well sites of its own: its cells are "
                f"the fault cells {cells[:5].tolist()}{' ...' if cells.size > 5 else ''}, "
                f"labelled with it (G.info['wells_in_fault_cells'])", UserWarning,
                stacklevel=4)
        if not moved:
            return g
        return dataclasses.replace(g, cell_constraint=label,
                                   _info=dict(g.info, wells_in_fault_cells=moved))

    def _label_faces(self, g, cell_of_site):
        fs = self.fs
        a = cell_of_site[fs.pairs[:, 0]]
        b = cell_of_site[fs.pairs[:, 1]]
        lost = np.flatnonzero((a < 0) | (b < 0))
        nb = g.neighbors
        interior = (nb >= 0).all(axis=1)
        n = max(g.num_cells, 1)
        key = np.where(interior, np.minimum(nb[:, 0], nb[:, 1]) * n +
                       np.maximum(nb[:, 0], nb[:, 1]), -1)
        order = np.argsort(key)
        pk = np.minimum(a, b) * n + np.maximum(a, b)
        pos = np.searchsorted(key[order], pk)
        pos = np.clip(pos, 0, len(order) - 1)
        face = order[pos]
        found = (key[face] == pk) & (a >= 0) & (b >= 0)
        # the face must be the 1D cell itself
        fn = g.face_nodes.indices.reshape(-1, 2)
        seg = fs.vertices[fs.segments]
        scale = float(np.hypot(*np.ptp(g.nodes, axis=0)))
        tol = 1e-9 * scale + 64 * np.finfo(float).eps * float(np.abs(g.nodes).max())
        x = g.nodes[fn[face]]
        err = np.minimum(np.abs(x - seg).max(axis=(1, 2)),
                         np.abs(x[:, ::-1] - seg).max(axis=(1, 2)))
        good = found & (err <= tol)
        if not good.all():
            s = int(np.flatnonzero(~good)[0])
            p = seg[s].mean(axis=0)
            why = "a site of its pair was dropped" if s in set(lost.tolist()) else \
                "its two sites are not neighbours" if not found[s] else \
                f"the face is off the 1D cell by {err[s]:.3g}"
            raise ConstraintConflictError(
                f"face constraint {int(fs.segment_constraint[s])} lost conformity near "
                f"({p[0]:.10g}, {p[1]:.10g}): {why}")
        label = np.full(g.num_faces, -1, np.int64)
        label[face] = fs.segment_constraint
        return label

    def _well_paths(self):
        """The well paths as given (read-only ``(k, 2)`` arrays; a point is ``(1, 2)``)."""
        out = []
        for path in self.paths:
            p = np.array(path, dtype=np.float64).reshape(-1, 2)
            p.flags.writeable = False
            out.append(p)
        return tuple(out)

    def _well_cells(self, g):
        """Ordered cells along every well path (the cells a well model perforates)."""
        try:
            from ..grid.paths import path_cells_2d
        except ImportError:  # pragma: no cover - fallback while the walker is missing
            path_cells_2d = None
        out = []
        for c, path in enumerate(self.paths):
            cells = np.zeros(0, np.int64)
            if path_cells_2d is not None and len(path) > 1:
                cells = np.asarray(path_cells_2d(g, path), dtype=np.int64)
            if cells.size == 0:  # a point well, or a path along faces: its labelled cells,
                cells = np.flatnonzero(g.cell_constraint == c)   # in order along it
                p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
                if len(p) > 1 and cells.size > 1:
                    line = shapely.LineString(p)
                    along = shapely.line_locate_point(line, shapely.points(g.sites[cells]))
                    cells = cells[np.argsort(along, kind="stable")]
            out.append(cells)
        return out


#: A cell more than this times the volume of a neighbour ...
_SPLIT_RATIO = 3.5
#: ... and more than this times a hexagon of the size field is split (a background site
#: inside it, taken back where the ratios around go up), in up to this many rounds.
_SPLIT_OVERSIZE = 1.2
_SPLIT_ROUNDS = 2


def _without_sites(bg, points):
    """``bg`` without the rows equal to one of ``points`` (absent ones ignored)."""
    if len(points) == 0 or len(bg) == 0:
        return bg
    d, j = cKDTree(bg).query(points)
    keep = np.ones(len(bg), bool)
    keep[j[d == 0.0]] = False
    return bg[keep]


def _certain_ball(g, points, reach):
    """Radii of balls about ``points`` whose probe grid (:func:`_probe_grid`) is certain
    of every face within ``reach``: ``reach`` plus four times the largest cell size
    (square root of the volume) of ``g`` within twice ``reach``."""
    size = np.sqrt(g.geometry.cell_volumes)
    out = 4.0 * np.asarray(reach, float)
    for k, near in enumerate(cKDTree(g.geometry.cell_centroids).query_ball_point(
            points, 2.0 * np.asarray(reach, float))):
        if near:
            out[k] = max(out[k], 4.0 * float(size[near].max()))
    return np.asarray(reach, float) + out


def _certain_face_ratios(g):
    """Per face of ``g``, the neighbour volume ratio
    (:func:`pebigrid.checks.metrics.neighbour_volume_ratios`; 1 on the boundary and,
    on a probe grid, on the faces it is not certain of)."""
    from ..checks.metrics import neighbour_volume_ratios

    ratio = neighbour_volume_ratios(g)
    if "certified_face" in g.info:
        ratio = np.where(g.info["certified_face"], ratio, 1.0)
    return ratio


def _local_max_ratio(g, points, reach):
    """Per point, the largest neighbour volume ratio of the faces of ``g`` (the certain
    ones, on a probe grid) whose midpoints are within ``reach`` of it (1 if none, or if
    ``g`` is None)."""
    out = np.ones(len(points))
    if g is None or g.num_faces == 0:
        return out
    ratio = _certain_face_ratios(g)
    fn = g.face_nodes.indices.reshape(-1, 2)
    mid = 0.5 * (g.nodes[fn[:, 0]] + g.nodes[fn[:, 1]])
    for k, near in enumerate(cKDTree(mid).query_ball_point(points, reach)):
        if near:
            out[k] = float(ratio[near].max())
    return out


def _crowding_sites(g, tiny, nfix, h, intrinsic=None):
    """Background sites (index ``>= nfix``, returned minus ``nfix``) to drop for the very
    short faces ``tiny``: per face, its background site; for a face between two
    constraint sites, the background site nearest to it among the cells meeting at its
    end nodes (the near-cocircular quadruple that made it short may hold a background
    site that does not own the face), unless the face is shorter than ``1e-6 * h``
    (a round-off split of one exact vertex) or its two sites' Voronoi edge is short
    among the constraint sites alone (keys ``intrinsic``, see
    :func:`_intrinsic_short_pairs`)."""
    cells = g.neighbors[tiny]
    site = np.where(cells >= 0, g.site_index[np.maximum(cells, 0)], -1)
    # a background site owning the face (the later one if both)
    own = np.where(site >= nfix, site, -1).max(axis=1)
    drop = list(own[own >= 0])
    # faces between constraint sites, longer than round-off splits of one exact vertex
    fn = g.face_nodes.indices.reshape(-1, 2)
    ff = (own < 0) & (g.geometry.face_areas[tiny] > 1e-6 * h)
    if intrinsic is not None and ff.any():
        s0, s1 = site[ff, 0], site[ff, 1]
        ff[ff] = ~np.isin(np.minimum(s0, s1) * nfix + np.maximum(s0, s1), intrinsic)
    tiny = tiny[ff]
    bad_node = np.zeros(g.num_nodes, bool)
    bad_node[fn[tiny].ravel()] = True
    touching = np.flatnonzero(bad_node[fn].any(axis=1))
    # (node, cell) incidences of the faces at those nodes
    # every face node with every cell of the face: (n0, c0), (n1, c0), (n0, c1), (n1, c1)
    nodes = np.column_stack([fn[touching], fn[touching]]).ravel()
    cells = np.repeat(g.neighbors[touching], 2, axis=1).ravel()
    keep = (cells >= 0) & bad_node[nodes]
    nodes, cells = nodes[keep], cells[keep]
    site = g.site_index[cells]
    bg = site >= nfix
    nodes, site = nodes[bg], site[bg]
    for f in tiny:
        sel = (nodes == fn[f, 0]) | (nodes == fn[f, 1])
        if sel.any():
            cand = np.unique(site[sel])
            d = np.linalg.norm(_site_xy(g, cand) - g.nodes[fn[f]].mean(axis=0), axis=1)
            # (the lowest-numbered of those equidistant to rounding)
            drop.append(int(cand[np.flatnonzero(d <= d.min() * (1 + 1e-9))[0]]))
    return np.unique(np.asarray(drop, np.int64)) - nfix


def _nodes_to_circle_centres(g, fs):
    """``g`` with every node whose cells' sites all lie on one constraint circle moved to
    that circle's centre: the exact position of the Voronoi vertex, which the clipped
    diagram computes from the sites and, where they are close together on the circle
    (crossings and V junctions at a degree or less), only to a conditioning-amplified
    round-off.  Topology is unchanged; a node further than 1e-6 of the domain diagonal
    from its centre is left alone (it is not that vertex)."""
    fn = g.face_nodes.indices.reshape(-1, 2)
    nb = g.neighbors
    nodes = np.column_stack([fn, fn]).ravel()
    cells = np.repeat(nb, 2, axis=1).ravel()
    on_boundary = np.zeros(g.num_nodes, bool)
    on_boundary[nodes[cells < 0]] = True
    keep = cells >= 0
    nodes, cells = nodes[keep], cells[keep]
    # a node inside the domain meets each of its cells in two faces
    ncell = np.bincount(nodes, minlength=g.num_nodes) // 2
    # (node, cell) incidences of the cells of face sites, once each (only nodes all of
    # whose cells are such cells can be circle centres)
    nfs = len(fs.sites)
    face_cell = g.site_index[cells] < nfs
    key = np.unique(nodes[face_cell] * g.num_cells + cells[face_cell])
    nodes, cells = key // g.num_cells, key % g.num_cells
    site = g.site_index[cells]
    circ = fs.site_circles[site]
    # (node, circle) pairs counted over the node's cells
    pn = np.repeat(nodes, circ.shape[1])
    pc = circ.ravel()
    ok = pc >= 0
    pn, pc = pn[ok], pc[ok]
    m = len(fs.vertices)
    pairs, count = np.unique(pn * m + pc, return_counts=True)
    node, k = pairs // m, pairs % m
    common = (count == ncell[node]) & (ncell[node] >= 3) & ~on_boundary[node]
    node, k = node[common], k[common]
    if node.size == 0:
        return g
    node, first = np.unique(node, return_index=True)
    k = k[first]
    scale = float(np.hypot(*np.ptp(g.nodes, axis=0)))
    close = np.linalg.norm(g.nodes[node] - fs.vertices[k], axis=1) <= 1e-6 * scale
    node, k = node[close], k[close]
    if node.size == 0:
        return g
    xy = g.nodes.copy()
    xy[node] = fs.vertices[k]
    fn = g.face_nodes.indices.reshape(-1, 2)
    # a vertex split in two by round-off: both halves land on one point; they become one
    # node and the face of length zero between them goes
    ks, counts = np.unique(k, return_counts=True)
    if np.any(counts > 1):
        rep = np.arange(g.num_nodes)
        order = np.lexsort((node, k))
        kk, nn = k[order], node[order]
        first = np.r_[True, kk[1:] != kk[:-1]]
        rep[nn] = nn[first][np.cumsum(first) - 1]
        fn = rep[fn]
        keep = fn[:, 0] != fn[:, 1]
        if not keep.all():
            return _without_faces(g, xy, fn, keep)
    return Grid(nodes=xy, face_nodes=g.face_nodes, cell_faces=g.cell_faces,
                neighbors=g.neighbors, sites=g.sites, boundary_segment=g.boundary_segment,
                site_index=g.site_index, kind=g.kind, _info=g.info)


def _without_faces(g, xy, fn, keep):
    """``g`` with nodes ``xy``, face nodes ``fn`` and only the faces ``keep`` (faces of
    length zero removed from their cells; unused nodes dropped)."""
    from ..grid.core import Csr

    new_face = np.cumsum(keep) - 1
    cf = g.cell_faces
    entry_keep = keep[cf.indices]
    counts = np.bincount(cf.row_of_entry[entry_keep], minlength=g.num_cells)
    cell_faces = Csr(np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
                     new_face[cf.indices[entry_keep]].astype(np.int64))
    fn = fn[keep]
    used = np.unique(fn)
    renum = np.full(len(xy), -1, np.int64)
    renum[used] = np.arange(used.size)
    face_nodes = Csr(np.arange(0, 2 * len(fn) + 1, 2, dtype=np.int64),
                     renum[fn].ravel().astype(np.int64))
    return Grid(nodes=xy[used], face_nodes=face_nodes, cell_faces=cell_faces,
                neighbors=g.neighbors[keep], sites=g.sites,
                boundary_segment=g.boundary_segment[keep], site_index=g.site_index,
                kind=g.kind, _info=g.info)


def _intrinsic_short_pairs(fixed, short):
    """Keys ``a * n + b`` (``a < b``) of the constraint-site pairs whose Voronoi edge is
    shorter than ``short`` times their distance among the constraint sites alone."""
    from ..sites.spread import dual_edge_lengths

    n = len(fixed)
    a, b, _, _, L = dual_edge_lengths(fixed)
    if a.size == 0:
        return np.zeros(0, np.int64)
    r = L / np.linalg.norm(fixed[a] - fixed[b], axis=1)
    sel = r < short
    return np.unique(np.minimum(a, b)[sel] * n + np.maximum(a, b)[sel])


def _short_faces(g, short, h):
    """Faces shorter than ``short`` times the smaller of ``h`` and the size (square root
    of the area) of their smaller cell."""
    vol = g.geometry.cell_volumes
    nb = g.neighbors
    cell = np.sqrt(np.where(nb >= 0, vol[np.maximum(nb, 0)], np.inf).min(axis=1))
    return np.flatnonzero(g.geometry.face_areas < short * np.minimum(cell, h))


def _delaunay_kept(fixed, bg, bnd, short, intrinsic, h, rounds=4):
    """Mask of the background sites :func:`_drop_crowding_delaunay` keeps."""
    idx = np.column_stack([np.arange(len(bg)), np.zeros(len(bg))])
    kept, _ = _drop_crowding_delaunay(fixed, bg, bnd, short, intrinsic, h, rounds,
                                      _index=idx)
    mask = np.zeros(len(bg), bool)
    mask[kept[:, 0].astype(np.int64)] = True
    return mask


def _drop_crowding_delaunay(fixed, bg, bnd, short, intrinsic, h, rounds=4, _index=None):
    """Background sites kept after dropping, on the Delaunay triangulation of the sites
    near the constraints, those whose Voronoi edges inside the domain are shorter than
    ``short`` times the distance of their two sites (edges shorter than 1e-6 of it are
    round-off splits of one exact vertex); the rule of :func:`_crowding_sites` (the
    edge's own background site, else the nearest one of its two triangles).

    Only background sites within ``2 h`` of a constraint site are judged (triangulating
    those within ``3 h``): further away the background is a lattice or a DistMesh
    equilibrium, and the grid-level rounds of :meth:`_Constraints.grid` see the rest.
    Returns ``(bg, number dropped)``."""
    from ..sites.spread import dual_edge_lengths

    nfix = len(fixed)
    if nfix == 0 or len(bg) == 0:
        return (bg if _index is None else _index), 0
    dist, _ = cKDTree(fixed).query(bg, distance_upper_bound=3.0 * h)
    alive = np.ones(len(bg), bool)
    dropped = 0
    near = None
    for _ in range(rounds):
        sub = np.flatnonzero(alive & np.isfinite(dist))
        sites = np.vstack([fixed, bg[sub]])
        judged = np.r_[np.ones(nfix, bool), dist[sub] <= 2.0 * h]
        # after the first round only the neighbourhood of the dropped sites changed:
        # the edges there, certainly Delaunay edges of all the sites (see
        # dual_edge_lengths), are the only ones that can have become short
        a, b, c, d, L = dual_edge_lengths(sites, near)
        r = L / np.linalg.norm(sites[a] - sites[b], axis=1)
        bad = (r < short) & (r > 1e-6) & judged[a] & judged[b] & \
            ((a >= nfix) | (b >= nfix) | (c >= nfix) | (d >= nfix))
        # a short edge between two constraint sites that is short among the constraint
        # sites alone is not caused by a background site: dropping one would not help
        fixed_pair = (a < nfix) & (b < nfix)
        bad[fixed_pair] &= ~np.isin(np.minimum(a, b)[fixed_pair] * nfix +
                                    np.maximum(a, b)[fixed_pair], intrinsic)
        bad = np.flatnonzero(bad)
        if bad.size:
            mid = 0.5 * (sites[a[bad]] + sites[b[bad]])
            bad = bad[shapely.contains_xy(bnd.polygon, mid[:, 0], mid[:, 1])]
        if bad.size == 0:
            break
        own = np.maximum(np.where(a[bad] >= nfix, a[bad], -1),
                         np.where(b[bad] >= nfix, b[bad], -1))
        m = 0.5 * (sites[a[bad]] + sites[b[bad]])
        dc = np.where(c[bad] >= nfix, np.linalg.norm(sites[c[bad]] - m, axis=1), np.inf)
        dd = np.where(d[bad] >= nfix, np.linalg.norm(sites[d[bad]] - m, axis=1), np.inf)
        # (equidistant to rounding -- map coordinates, mirror-symmetric sites: the lower
        # index, whichever triangle the triangulation lists first)
        with np.errstate(invalid="ignore"):  # inf - inf: neither is a background site
            tie = np.abs(dc - dd) <= 1e-9 * np.minimum(dc, dd)
        near = np.where(np.where(tie, c[bad] < d[bad], dc < dd), c[bad], d[bad])
        near = np.where(np.isfinite(np.minimum(dc, dd)), near, -1)
        drop = np.where(own >= 0, own, near)
        drop = np.unique(drop[drop >= 0]) - nfix
        if drop.size == 0:
            break
        gone = bg[sub[drop]]
        near = (gone, np.full(len(gone), 4.0 * h))
        alive[sub[drop]] = False
        dropped += drop.size
    if _index is not None:
        return _index[alive], dropped
    return bg[alive], dropped


def _probe_grid(sites, bnd, centres, radii):
    """The clipped PEBI grid of the ``sites`` within ``radii`` of ``centres``, with
    ``site_index`` naming sites of the whole set and ``info["certified_face"]``: faces
    whose cells are certainly cells of the grid of *all* sites (every node's circle
    through the cell's site lies within one of the balls, so no other site can cut the
    cell) -- the cheap look at the neighbourhood of a few changed sites.  None when no
    site is near."""
    from ..voronoi.clipped_2d import clipped_pebi_2d

    if len(centres) == 0:  # no constraint and an undisturbed lattice: nothing to look at
        return None
    hits = cKDTree(sites).query_ball_point(centres, radii)
    sub = np.unique(np.concatenate([np.asarray(x, np.int64) for x in hits]))
    if len(sub) < 3:
        return None
    gp = clipped_pebi_2d(sites[sub], bnd.polygon)
    fn = gp.face_nodes.indices.reshape(-1, 2)
    nb = gp.neighbors
    xy = gp.sites
    # (face, side) incidences: both nodes of the face against the ball nearest the site
    cell = nb.ravel()
    face = np.repeat(np.arange(gp.num_faces), 2)
    has = cell >= 0
    cell, face = cell[has], face[has]
    dist, which = cKDTree(centres).query(xy[cell])
    ok = np.ones(len(cell), bool)
    for k in (0, 1):
        v = gp.nodes[fn[face, k]]
        ok &= (np.linalg.norm(v - centres[which], axis=1) +
               np.linalg.norm(v - xy[cell], axis=1)) < radii[which]
    good_cell = np.ones(gp.num_cells, bool)
    good_cell[cell[~ok]] = False
    certified = np.where(nb >= 0, good_cell[np.maximum(nb, 0)], True).all(axis=1)
    return Grid(nodes=gp.nodes, face_nodes=gp.face_nodes, cell_faces=gp.cell_faces,
                neighbors=gp.neighbors, sites=gp.sites,
                boundary_segment=gp.boundary_segment, site_index=sub[gp.site_index],
                kind=gp.kind, _info=dict(gp.info, certified_face=certified))


def _site_xy(g, site_ids):
    """Coordinates of input sites by their index (``g.site_index`` names each cell's)."""
    first = np.r_[True, g.site_index[1:] != g.site_index[:-1]]
    cell = np.flatnonzero(first)[np.searchsorted(g.site_index[first], site_ids)]
    return g.sites[cell]


def _thin(points, spacing):
    """A subset of ``points`` with no two closer than their ``spacing`` (greedy, in input
    order: deterministic)."""
    tree = cKDTree(points)
    near = tree.query_ball_point(points, spacing)
    gone = np.zeros(len(points), bool)
    for i, lst in enumerate(near):
        if not gone[i]:
            gone[lst] = True
            gone[i] = False
    return points[~gone]


def _lattice(bnd, h, offset=0.5):
    x0, y0, x1, y1 = bnd.bounds
    xs = x0 + (np.arange(int(np.ceil((x1 - x0) / h[0] - 1e-9))) + offset) * h[0]
    ys = y0 + (np.arange(int(np.ceil((y1 - y0) / h[1] - 1e-9))) + offset) * h[1]
    X, Y = np.meshgrid(xs, ys)
    return np.column_stack([X.ravel(), Y.ravel()])


def _quadtree_refine(points, h, targets, levels, steps):
    """Split every lattice point within ``steps[l]`` of ``targets`` into 2 x 2, per level."""
    pts = points
    hh = np.array(h, dtype=float)
    size = np.tile(hh, (len(pts), 1))
    tree = cKDTree(targets)
    for lev in range(levels):
        d, _ = tree.query(pts)
        sel = d <= steps[lev]
        if not sel.any():
            continue
        q = pts[sel]
        s = size[sel] / 4
        kids = np.vstack([q + s * [dx, dy] for dx in (-1, 1) for dy in (-1, 1)])
        pts = np.vstack([pts[~sel], kids])
        size = np.vstack([size[~sel], np.tile(size[sel] / 2, (4, 1))])
    return pts


def _sample_base(bnd, base, h, max_depth=12):
    """Sources that carry a spatially varying requested size into the size field: the
    centres of a quadtree, refined until every square is at most half the requested size
    at its centre (so the field resolves the request), where the request is below
    ``h``."""
    x0, y0, x1, y1 = bnd.bounds
    side = h
    nx, ny = max(1, int(np.ceil((x1 - x0) / side))), max(1, int(np.ceil((y1 - y0) / side)))
    X, Y = np.meshgrid(x0 + side * (np.arange(nx) + 0.5), y0 + side * (np.arange(ny) + 0.5))
    c = np.column_stack([X.ravel(), Y.ravel()])
    pts, hs = [np.zeros((0, 2))], [np.zeros(0)]
    for _ in range(max_depth):
        if len(c) == 0:
            break
        b = base(c)
        split = b < 2.0 * side
        done = ~split & (b < h)
        pts.append(c[done])
        hs.append(b[done])
        q = 0.25 * side
        c = np.vstack([c[split] + [dx, dy] for dy in (-q, q) for dx in (-q, q)]) \
            if split.any() else np.zeros((0, 2))
        side *= 0.5
    if len(c):
        pts.append(c)
        hs.append(base(c))
    p, v = np.vstack(pts), np.concatenate(hs)
    inside = shapely.intersects_xy(bnd.polygon, p[:, 0], p[:, 1])
    return p[inside], v[inside]


def _size_field(cons, bnd, h, gradation, base=None):
    """The grid's size field: ``h`` (or the callable ``base``, sizes in m, at most
    ``h``), lowered around the constraint sites' own spacing, gradation-limited."""
    from ..sites.size_field import SizeField

    pts, hs = cons.sources()
    if base is not None:
        bp, bh = _sample_base(bnd, base, h)
        pts, hs = np.vstack([pts, bp]), np.concatenate([hs, bh])
        field_base = base
    else:
        field_base = h
    # (a source at the requested size lowers nothing; "below" with a relative margin, so
    # that round-off -- map coordinates -- decides alike)
    keep = hs < h * (1.0 - 1e-9)
    return SizeField(field_base, gradation, pts[keep], hs[keep])


def _graded_background(cons, bnd, field_, spacing, *, kind, aspect=1.0, max_iter=15,
                       callback=None, origin=None):
    """Background sites from the size field (:func:`pebigrid.sites.background.
    lattice_sites`), cleared of the constraints, then moved near their cells' mass
    centroids (density ``h^-4``) where the lattice is not already centroidal: near the
    constraints, where it was thinned or changes level, and (hexagonal lattices) near
    the boundary; the optimisation sees those sites and the lattice within three cells
    of them.  Returns ``(sites, info, (on_lattice, size))``: the sites still on a
    regular lattice, and the size field at every site."""
    from ..sites.background import lattice_sites

    bg = lattice_sites(bnd.polygon, field_, spacing, kind=kind, aspect=aspect,
                       origin=origin)
    keep = cons.keep_background(bg.points, bg.size)
    bg = bg.select(keep)
    info = dict(num_lattice_sites=int(keep.size), num_dropped_for_constraints=int(
        (~keep).sum()), iterations=0)
    if max_iter <= 0 or len(bg.points) == 0:
        return bg.points, info, (bg.regular, bg.size)
    free = bg.free(cons.fixed, bnd.polygon if kind == "hex" else None)
    info["num_optimised"] = int(free.sum())
    if not free.any():
        return bg.points, info, (bg.regular, bg.size)
    from ..optimize.cvt import optimize_sites_2d

    cen, rad = cons.forbidden_circles()
    # the free sites' cells, and so their steps, depend only on the sites within a couple
    # of cells of them: the lattice sites further away are left out of the optimisation
    # (on large grids most of the work; lattice distances are round multiples of the
    # size: "within" with a relative margin, so that round-off does not decide)
    held = np.flatnonzero(~free)
    free_tree = cKDTree(bg.points[free])
    free_size = bg.size[free]
    if held.size:
        d, j = free_tree.query(bg.points[held])
        held = held[d <= 3.0 * np.maximum(bg.size[held], free_size[j]) * (1 + 1e-9)]
    fixed = np.vstack([cons.fixed, bg.points[held]])
    cb = None
    if callback is not None:
        def cb(iteration, energy, grad_norm):
            return callback(iteration, None, grad_norm)
    # the cells whose energy the free sites change: theirs and their neighbours'
    # (a fixed cell can share a face with a free one up to about the larger of their
    # sizes away)
    near = np.arange(len(fixed))
    if len(fixed):
        d, j = free_tree.query(fixed)
        own = np.concatenate([field_(cons.fixed), bg.size[held]])
        near = near[d <= 2.5 * np.maximum(own, free_size[j]) * (1 + 1e-9)]
    moved, cvt = optimize_sites_2d(bg.points[free], bnd.polygon,
                      fixed_points=fixed if len(fixed) else None,
                      density=field_.density(), max_iter=max_iter, tol=1e-4,
                      forbidden_circles=(cen, rad) if len(cen) else None, callback=cb,
                      sites_only=True, active_fixed=near)
    out = bg.points.copy()
    out[free] = moved
    info.update(iterations=int(cvt["iterations"]), converged=bool(cvt["converged"]),
                free_mean_offset=cvt["free_mean_offset"])
    return out, info, (~free, bg.size)


def _check_join(join_gaps):
    if join_gaps is True:
        return 0.25
    if join_gaps is False or join_gaps is None:
        return 0.0
    return _check_factor("join_gaps", join_gaps, 0.0, 1.0, lo_open=False)


def _mlq_base(cons, h, levels, steps):
    """The requested size of composite grids refined by quadtree levels around wells:
    ``h / 2^l`` within ``steps[l - 1]`` of a well site (MRST ``mlqMaxLevel``)."""
    tree = cKDTree(cons.cell_sites)
    steps = np.asarray(steps, dtype=float)

    def base(x):
        d, _ = tree.query(x)
        return h * 0.5 ** (d[:, None] <= steps[None, :]).sum(axis=1)
    return base


def composite_pebi_grid_2d(cell_size, domain_size=None, *, boundary=None,
                           origin=(0.0, 0.0),
                           face_constraints=(), cell_constraints=(), fc_factor: float = 1.0,
                           cc_factor: float = 1.0, circle_factor: float = 0.6,
                           interpolate_fc=False, interpolate_cc=False,
                           prot_layer: bool = False, prot_d=None, mlq_max_level: int = 0,
                           mlq_level_steps=None, optimize=None,
                           optimize_options=None, gradation: float = 0.25,
                           join_gaps: float = 0.25, merge_parallel: float = 0.25, max_iter: int = 15,
                           convex_corners: bool = True,
                           max_cells: float | None = None) -> Grid:
    """PEBI grid with a Cartesian background that conforms to faults and wells.

    The background is a quadtree of square cells, as large as ``cell_size`` where
    nothing demands smaller ones and graded (``gradation``) down to the constraints'
    own spacing near faults and wells; the sites next to the constraints and to level
    changes are moved to their cells' centroids (a few L-BFGS steps of the centroidal
    energy), the rest stay on the Cartesian lattice.

    Parameters
    ----------
    cell_size : float or (dx, dy) [m]
        Background cell size.
    domain_size : (width, height) [m], optional
        A box ``origin + [0, width] x [0, height]`` (MRST's ``pdims``, whose corner is at
        the origin); or give ``boundary``.
    boundary : (k, 2) array_like or shapely.Polygon, optional
        Any simple polygon (MRST ``polyBdr``).
    origin : (2,) array_like of float [m], default (0, 0)
        Lower corner of the ``domain_size`` box (as in the 3D builders).
    face_constraints : sequence of (k, 2) array_like [m]
        Faults, fractures: the grid's faces trace them (``G.face_constraint``).
    cell_constraints : sequence of (k, 2) array_like [m]
        Well paths (a single point is a vertical well): cells trace them
        (``G.cell_constraint``; ``G.info["well_cells"]`` lists the cells along each path).
    fc_factor, cc_factor : float, default 1.0
        1D cell size along face / cell constraints relative to ``cell_size`` (MRST
        ``FCFactor``, ``CCFactor``; MRST's code default of ``FCFactor`` is also 1).
    circle_factor : float, default 0.6
        In (0.5, 1): circle radius over 1D cell length.
    interpolate_fc, interpolate_cc : bool or sequence of bool
        Place constraint vertices/sites along curves by arc length (corners cut).
    prot_layer : bool, default False
        Protection sites along wells (cells about ``prot_d`` wide, centred on the path).
    prot_d : float [m] or callable, optional
        Protection distance (default: the well site spacing).
    mlq_max_level : int, default 0
        Levels of 2 x 2 quadtree refinement of the background around wells.
    mlq_level_steps : sequence of float [m], optional
        Outer radius of each refinement level (default ``cell_size * (levels - l + 1)``).
    optimize : {None, "cvt"}, default None
        ``"cvt"``: move every background site to its cell's centroid by CVT energy
        minimisation (:func:`pebigrid.cpg_2d`, MRST ``CPG2D``; density ``h^-4`` of the
        size field) with every constraint site fixed and kept out of the constraint
        circles, so the grid still conforms exactly.  ``G.info["cvt"]`` reports the
        iterations, energies and centroid offsets.
    optimize_options : dict, optional
        Keyword arguments of :func:`pebigrid.cpg_2d` (default ``max_iter=50``; also
        ``tol``, ``method``, ``density``, ``callback``).
    max_iter : int, default 15
        Centroidal iterations of the sites near constraints and level changes (0 keeps
        the plain quadtree centres).
    convex_corners : bool, default True
        Keep the cells at reflex corners of the outline convex: a few sites on a small
        circle around every reflex corner, so that the corner is a vertex of the
        Voronoi diagram and each cell there is a convex piece of the corner's wedge
        (:func:`pebigrid.sites.corner_sites.reflex_corner_sites`; MRST's
        ``computeGeometry`` and VTK measure non-convex cells wrongly).
    max_cells : float, optional
        Refuse (``OptionError``, before allocating anything) a build estimated to make
        more cells than this, default :data:`pebigrid.builders.budget.MAX_CELLS` (20
        million); ``float("inf")`` switches the check off.
    gradation : float, default 0.25
        Largest growth of the cell size per unit length: neighbouring cells differ in
        size by at most about ``1 + gradation``.  The size field starts from
        ``cell_size`` and is lowered wherever the constraints need smaller cells (the
        spacing of their own sites, which is refined near junctions, bends, close
        constraints and the boundary); the background grades from there (see
        :class:`pebigrid.sites.size_field.SizeField`).
    join_gaps : float, default 0.25
        Free ends of face constraints closer than this fraction of the local 1D cell size
        to another face constraint or to the boundary are joined to it (extended along
        their own direction, or cut back to a crossing they run past by less), instead of
        resolving the gap with tiny cells; 0 keeps every gap (then graded).  What was
        joined is in ``G.info["joined_gaps"]`` (:func:`pebigrid.geometry.gaps.
        join_gaps_2d`).
    merge_parallel : float, default 0.25
        Stretches of face constraints running closer than this fraction of the local 1D
        cell size to a longer one (or to the boundary), over more than 16 times their
        mean distance from it, are merged into it: a second trace of one fault, or a fault hugging
        the outline, is not resolved with a strip of tiny cells; the longer one's faces
        stand for both, and what is left of the shorter one ends on it.  0 keeps every
        near-parallel (resolved with graded cells).  What was merged is in
        ``G.info["merged_face_constraints"]``, the polylines traced in
        ``G.info["joined_face_constraints"]`` (:func:`pebigrid.geometry.merge.
        merge_close_constraints_2d`).

    Returns
    -------
    Grid
        ``kind="compositePebiGrid2D"``; ``G.info["background"]`` reports the lattice and
        its optimisation.

    Raises
    ------
    InvalidGeometryError
        Bad domain, sizes, options or constraints (messages name the constraint).
    ConstraintConflictError
        Conformity cannot be reached (names the constraints and the point).

    See Also
    --------
    MRST ``compositePebiGrid2D``.  Unlike it, the background is graded to the
    constraints (MRST keeps the Cartesian size up to them) and sub-resolution gaps are
    joined.
    """
    bnd = _domain(domain_size, boundary, origin)
    h = _cell_size(cell_size, bnd, per_axis=True)
    fc = _check_factor("fc_factor", fc_factor)
    cc = _check_factor("cc_factor", cc_factor)
    _check_budget(bnd, float(h[0]), float(h[1]), face_constraints, fc, cell_constraints, cc,
                  max_cells)
    _check_factor("circle_factor", circle_factor, 0.5, 1.0, True, True)
    _check_optimize(optimize)
    grad = _check_factor("gradation", gradation)
    gap = _check_join(join_gaps)
    merge = _check_factor("merge_parallel", merge_parallel, 0.0, 1.0, lo_open=False)
    iters = _check_iterations(max_iter)
    levels = int(mlq_max_level)
    if levels < 0:
        raise OptionError(f"mlq_max_level must be >= 0, got {mlq_max_level!r}")
    stage("fault and well sites", len(face_constraints) + len(cell_constraints),
          "faults and wells")
    cons = _make_constraints(bnd, face_constraints, cell_constraints, fc * h.min(),
                             cc * h.min(), circle_factor, interpolate_fc, interpolate_cc,
                             prot_layer, prot_d, join_gaps=gap, merge_parallel=merge,
                             gradation=grad,
                             corner_size=float(h.min()) if convex_corners else None)
    base = None
    if levels and len(cons.cell_sites):
        steps = (np.asarray(mlq_level_steps, dtype=float) if mlq_level_steps is not None
                 else h.min() * (levels - np.arange(levels) + 0.0))
        if steps.shape != (levels,):
            raise OptionError(
                f"mlq_level_steps needs {levels} radii, got {mlq_level_steps!r}")
        base = _mlq_base(cons, float(h.max()), levels, steps)
    field_ = _size_field(cons, bnd, float(h.max()), grad, base)
    stage("background sites, graded lattice")
    bg, info, lattice = _graded_background(cons, bnd, field_, float(h[0]), kind="square",
                                           aspect=float(h[1] / h[0]), max_iter=iters)
    bg, cvt = cons.optimize_background(bg, bnd, optimize, optimize_options, field_)
    if cvt is not None:
        lattice = None
    extra = {"background": info, "size_field": _field_info(field_, cons),
             "cell_size": float(h.max())}
    if cvt is not None:
        extra["cvt"] = cvt
    h_bg = float(field_(bg).min()) if len(bg) else float(h.min())
    return cons.grid(bg, bnd, "compositePebiGrid2D", min(h_bg, float(h.min())),
                     extra_info=extra, lattice=lattice, size_field=field_)


def _check_iterations(max_iter):
    if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer))             or max_iter < 0:
        raise OptionError(f"max_iter must be an integer >= 0, got {max_iter!r}")
    return int(max_iter)


def _field_info(field_, cons):
    """``G.info["size_field"]``: the gradation, the smallest size and the refinements
    (where the constraint sites' spacing fell below half the request)."""
    out = dict(gradation=field_.gradation,
               min_size=float(field_.sizes.min()) if field_.sizes.size else None,
               refinements=[r.as_dict() for r in cons.refinements(field_)])
    return out


def _make_constraints(bnd, face_constraints, cell_constraints, h_fc, h_cc, circle_factor,
                      interpolate_fc, interpolate_cc, prot_layer, prot_d, **kw):
    from ..geometry.polylines import as_polylines

    faces = as_polylines(face_constraints, "face_constraints") if len(face_constraints) else []
    cells = as_polylines(cell_constraints, "cell_constraints", allow_points=True)         if len(cell_constraints) else []
    cons = _Constraints(bnd, faces, cells, h_fc, h_cc, circle_factor=circle_factor,
                        interpolate_fc=interpolate_fc, interpolate_cc=interpolate_cc,
                        prot_layer=prot_layer, prot_d=prot_d, **kw)
    return cons


def pebi_grid_2d(cell_size, domain_size=None, *, boundary=None, origin=(0.0, 0.0),
                 face_constraints=(),
                 cell_constraints=(), fc_factor: float = 1.0, fc_rho=None,
                 fc_refinement: bool = False, fc_eps=None, cc_factor: float = 1.0,
                 cc_rho=None, cc_refinement: bool = False, cc_eps=None,
                 circle_factor: float = 0.6, interpolate_fc=False, interpolate_cc=False,
                 prot_layer: bool = False, prot_d=None, linearize: bool = False,
                 seed: int = 0, max_iter: int | None = None, callback=None, optimize=None,
                 optimize_options=None, size_function=None, gradation: float = 0.25,
                 join_gaps: float = 0.25, merge_parallel: float = 0.25, background: str = "cvt",
                 convex_corners: bool = True, max_cells: float | None = None) -> Grid:
    """PEBI grid with an unstructured, graded background that conforms to faults and
    wells.

    The background sites follow the grid's size field: a triangular lattice (hexagonal
    cells) of spacing ``cell_size`` where nothing demands smaller cells, finer lattices
    evenly thinned where the field is smaller, then moved near their cells' mass
    centroids (density ``h^-4``) where the lattice is disturbed -- next to the
    constraints, where it was thinned, and along the boundary (``background="cvt"``).
    ``background="distmesh"`` smooths the same size field with MRST's force-based
    DistMesh instead.

    Parameters
    ----------
    cell_size : float [m]
        Background cell size (distance between neighbouring background sites).
    domain_size, boundary, face_constraints, cell_constraints, circle_factor,
    interpolate_fc, interpolate_cc, prot_layer, prot_d
        As :func:`composite_pebi_grid_2d`.
    fc_factor, cc_factor : float, default 1.0
        Constraint 1D cell size relative to ``cell_size``.
    fc_rho, cc_rho : callable, optional
        ``rho(xy) -> factor``: spatial variation of the size along face / cell
        constraints (MRST ``FCRho``, ``CCRho``).
    fc_refinement, cc_refinement : bool, default False
        Grade the requested size toward the constraints (from ``*_factor * cell_size``
        at the constraint up to ``cell_size`` over a distance ``*_eps``), more gently
        than ``gradation`` alone.
    fc_eps, cc_eps : float [m], optional
        Grading distance; default ``0.25 * max(domain extent)`` (MRST's default).
    linearize : bool, default False
        DistMesh only: evaluate the size function at the points and interpolate to edge
        midpoints (MRST ``linearize``).
    seed : int, default 0
        Shifts the background lattice (``background="cvt"``) or seeds DistMesh's random
        initial points; same inputs and seed, same grid bit for bit.
    max_iter : int, optional
        Iteration cap of the background smoothing: centroidal (L-BFGS) steps, default
        15; DistMesh steps, default 75 (MRST's modified DistMesh stops at 200).
        DistMesh's state is in ``G.info["distmesh"]``; a ``ConvergenceWarning`` only
        where it is still moving (a step of more than 2% of a cell size) at the cap.
    callback : callable, optional
        ``callback(iteration, points, max_move)`` for progress (return True to stop);
        ``points`` is None and ``max_move`` the gradient norm for the centroidal
        smoothing.
    optimize : {None, "cvt"}, default None
        ``"cvt"``: then move *every* background site to its cell's centroid by CVT
        energy minimisation (:func:`pebigrid.cpg_2d`, MRST ``CPG2D``, density ``h^-4``)
        with every constraint site fixed and kept out of the constraint circles, so
        the grid still conforms exactly.  ``G.info["cvt"]`` reports the iterations,
        energies and centroid offsets.
    optimize_options : dict, optional
        Keyword arguments of :func:`pebigrid.cpg_2d` (default ``max_iter=50``; also
        ``tol``, ``method``, ``density``, ``callback``).
    size_function : callable, optional
        ``size_function(xy) -> factor``: the requested background cell size relative to
        ``cell_size`` (vectorised over ``(n, 2)`` points, values in (0, 1]), combined
        with ``fc_refinement``/``cc_refinement`` by the minimum and then
        gradation-limited; e.g. a :func:`pebigrid.geomodel.raster.raster_size_function` divided
        by ``cell_size`` for grids adapted to a property (worked example 1.6.3).
    background : {"cvt", "distmesh"}, default "cvt"
        How the background sites are smoothed (see above).
    convex_corners : bool, default True
        Keep the cells at reflex corners of the outline convex: a few sites on a small
        circle around every reflex corner, so that the corner is a vertex of the
        Voronoi diagram and each cell there is a convex piece of the corner's wedge
        (:func:`pebigrid.sites.corner_sites.reflex_corner_sites`; MRST's
        ``computeGeometry`` and VTK measure non-convex cells wrongly).
    max_cells : float, optional
        Refuse (``OptionError``, before allocating anything) a build estimated to make
        more cells than this, default :data:`pebigrid.builders.budget.MAX_CELLS` (20
        million); ``float("inf")`` switches the check off.
    gradation : float, default 0.25
        Largest growth of the cell size per unit length: neighbouring cells differ in
        size by at most about ``1 + gradation``.  The size field starts from
        ``cell_size`` and is lowered wherever the constraints need smaller cells (the
        spacing of their own sites, which is refined near junctions, bends, close
        constraints and the boundary); the background grades from there (see
        :class:`pebigrid.sites.size_field.SizeField`).
    join_gaps : float, default 0.25
        Free ends of face constraints closer than this fraction of the local 1D cell size
        to another face constraint or to the boundary are joined to it (extended along
        their own direction, or cut back to a crossing they run past by less), instead of
        resolving the gap with tiny cells; 0 keeps every gap (then graded).  What was
        joined is in ``G.info["joined_gaps"]`` (:func:`pebigrid.geometry.gaps.
        join_gaps_2d`).
    merge_parallel : float, default 0.25
        Stretches of face constraints running closer than this fraction of the local 1D
        cell size to a longer one (or to the boundary), over more than 16 times their
        mean distance from it, are merged into it: a second trace of one fault, or a fault hugging
        the outline, is not resolved with a strip of tiny cells; the longer one's faces
        stand for both, and what is left of the shorter one ends on it.  0 keeps every
        near-parallel (resolved with graded cells).  What was merged is in
        ``G.info["merged_face_constraints"]``, the polylines traced in
        ``G.info["joined_face_constraints"]`` (:func:`pebigrid.geometry.merge.
        merge_close_constraints_2d`).

    Returns
    -------
    Grid
        ``kind="pebiGrid2D"``; ``G.info["background"]`` (or ``G.info["distmesh"]``)
        reports the smoothing, ``G.info["size_field"]`` the refinements.

    See Also
    --------
    MRST ``pebiGrid2D``.  Unlike it, the background is graded to the constraints'
    spacing (MRST refines it only with ``FCRefinement``/``CCRefinement``), smoothed
    towards centroids, and sub-resolution gaps are joined.
    """
    from ..optimize.distmesh import distmesh_2d, polygon_signed_distance

    bnd = _domain(domain_size, boundary, origin)
    h = float(_cell_size(cell_size, bnd, per_axis=False)[0])
    fc = _check_factor("fc_factor", fc_factor)
    cc = _check_factor("cc_factor", cc_factor)
    _check_budget(bnd, h, h, face_constraints, fc, cell_constraints, cc, max_cells)
    _check_factor("circle_factor", circle_factor, 0.5, 1.0, True, True)
    _check_optimize(optimize)
    grad = _check_factor("gradation", gradation)
    gap = _check_join(join_gaps)
    merge = _check_factor("merge_parallel", merge_parallel, 0.0, 1.0, lo_open=False)
    if background not in ("cvt", "distmesh"):
        raise InvalidGeometryError(
            f"background must be 'cvt' or 'distmesh', got {background!r}")
    iters = _check_iterations((15 if background == "cvt" else 75) if max_iter is None
                              else max_iter)
    x0, y0, x1, y1 = bnd.bounds
    ext = max(x1 - x0, y1 - y0)
    fc_eps = _check_factor("fc_eps", fc_eps) if fc_eps is not None else 0.25 * ext
    cc_eps = _check_factor("cc_eps", cc_eps) if cc_eps is not None else 0.25 * ext
    stage("fault and well sites", len(face_constraints) + len(cell_constraints),
          "faults and wells")
    cons = _make_constraints(bnd, face_constraints, cell_constraints, fc * h, cc * h,
                             circle_factor, interpolate_fc, interpolate_cc, prot_layer,
                             prot_d, fc_size_function=fc_rho, cc_size_function=cc_rho,
                             join_gaps=gap, merge_parallel=merge, gradation=grad,
                             corner_size=h if convex_corners else None)
    refine = []
    if fc_refinement and len(cons.face_sites):
        refine.append((cKDTree(cons.face_sites), fc, fc_eps))
    if cc_refinement and len(cons.cell_sites):
        refine.append((cKDTree(cons.cell_sites), cc, cc_eps))

    if size_function is not None and not callable(size_function):
        raise OptionError(
            f"size_function must be callable, got {type(size_function).__name__}")

    def user_size(p):
        v = np.asarray(size_function(p), dtype=float).reshape(-1)
        if v.shape[0] != len(p) or not np.all(np.isfinite(v) & (v > 0)):
            raise OptionError(
                "size_function must return one finite positive value per point")
        return np.minimum(v, 1.0)

    def base(p):
        s = np.ones(len(p))
        for tree, f, eps in refine:
            d, _ = tree.query(p)
            s = np.minimum(s, f + (1 - f) * np.clip(d / eps, 0, 1))
        if size_function is not None:
            s = np.minimum(s, user_size(p))
        return h * s

    field_ = _size_field(cons, bnd, h, grad,
                         base if refine or size_function is not None else None)
    extra = {"size_field": _field_info(field_, cons), "cell_size": h}
    stage(f"background sites, {'centroidal' if background == 'cvt' else 'DistMesh'}")
    if background == "cvt":
        origin = None
        if seed:
            origin = np.array([x0, y0]) + random_generator(seed).random(2) * h
        bg, info, lattice = _graded_background(cons, bnd, field_, h, kind="hex",
                                               max_iter=iters, callback=callback,
                                               origin=origin)
        extra["background"] = info
    else:
        f_min = float(min(1.0, field_.sizes.min() / h if field_.sizes.size else 1.0))

        def rel_size(p):
            return field_(p) / (h * f_min)

        # DistMesh needs the constraints only as obstacles: sites closer together than
        # half the local size (refined 1D cells near crossings and V junctions) would
        # only give it stiff, chaotic bars
        fixed = _thin(cons.fixed, 0.5 * field_(cons.fixed)) if len(cons.fixed) else cons.fixed
        with warnings.catch_warnings():
            # the iteration cap is this builder's budget (MRST's too): judged below
            warnings.simplefilter("ignore", ConvergenceWarning)
            res = distmesh_2d(polygon_signed_distance(bnd.polygon), rel_size, h * f_min,
                              bnd.bounds, fixed_points=fixed if len(fixed) else None,
                              max_iter=iters, seed=seed, callback=callback,
                              linearize=linearize)
        bg = res.points[res.num_fixed:]
        bg = cons.remove_background_conflicts(bg, field_(bg)) if len(bg) else bg
        lattice = None
        settled = bool(res.converged) or float(res.max_move) <= _DISTMESH_SETTLED
        extra["distmesh"] = dict(converged=bool(res.converged), settled=settled,
                                 iterations=int(res.iterations), max_move=float(res.max_move))
        if not settled:
            warnings.warn(
                f"the DistMesh background was still moving after max_iter = {res.iterations} "
                f"steps (largest step {res.max_move:.3g} cell sizes, settled below "
                f"{_DISTMESH_SETTLED:g}): cells may be less regular than usual; raise "
                f"max_iter, or use background='cvt' (G.info['distmesh'])",
                ConvergenceWarning, stacklevel=2)
    bg, cvt = cons.optimize_background(bg, bnd, optimize, optimize_options, field_)
    if cvt is not None:
        extra["cvt"] = cvt
        lattice = None
    h_bg = float(field_(bg).min()) if len(bg) else h
    return cons.grid(bg, bnd, "pebiGrid2D", min(h_bg, h), extra_info=extra,
                     lattice=lattice, size_field=field_)
