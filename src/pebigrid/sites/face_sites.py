"""Sites that make PEBI faces trace face constraints (faults, fractures): ``surface_sites_2d``.

Method (the simplex conformity of MRST's ``upr``, made exact at any angle):

* every face constraint, split at intersections and clipped to the domain, becomes a chain
  of straight *edges* between *nodes* (ends, intersections, and — unless interpolated —
  the polyline's own corners);
* each edge is tessellated into 1D cells whose vertices carry circles; the two sites where
  the circles of a 1D cell's end points intersect are mirror images across it, so their
  Voronoi face runs exactly along the 1D cell when no other site lies inside a circle;
* at a node the arms' first vertices sit on the node circle's rim at angles chosen so the
  site pairs of different arms never interleave on that circle — a shared circle through
  2·degree sites, which traces crossings at any angle, not only 90°;
* sizes follow the requested cell size, refined where constraints (or the boundary) come
  close — the local feature size — with bounded growth, and wherever a site still falls
  inside a foreign circle, the size is halved there and the tessellation redone.  If that
  cannot succeed, :class:`~pebigrid.errors.ConstraintConflictError` names the constraints
  and the point; conformity is never given up silently.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import shapely
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from .._threads import query_workers
from .._options import flags
from .._deprecation import renamed
from ..errors import ConstraintConflictError, OptionError
from ..geometry.graph import lowest_in_component
from .ladders import Arm, ladder
from .spread import circle_sites, spread_near_cocircular

__all__ = ["SurfaceSites2D", "surface_sites_2d", "EdgeNetwork", "edge_network"]


@dataclass(frozen=True, eq=False)
class EdgeNetwork:
    """Straight edges between nodes, from constraint pieces.

    Attributes
    ----------
    nodes : (num_nodes, 2) float
    edge_nodes : (num_edges, 2) int
        Start and end node of every edge.
    edge_constraint : (num_edges,) int
        Index of the user's constraint the edge comes from.
    edge_piece : (num_edges,) int
        Piece (after splitting) the edge belongs to.
    edge_curve : list of (k, 2) float
        For interpolated constraints the curve the edge follows between its nodes (a
        straight edge has its two end points).
    node_free : (num_nodes,) bool
        Nodes that end a single edge inside the domain (tips).
    node_boundary : (num_nodes,) bool
        Nodes on the domain boundary.
    node_tangents : list of (k, 2) float
        Directions of the boundary at boundary nodes (empty elsewhere).
    edge_stops : list of (m,) float
        Per edge, the arc lengths of the polyline corners inside it that must be vertices
        of the 1D cells (exact constraints whose mild corners do not make nodes; empty
        for interpolated and straight edges).
    """

    nodes: NDArray[np.float64]
    edge_nodes: NDArray[np.int64]
    edge_constraint: NDArray[np.int64]
    edge_piece: NDArray[np.int64]
    edge_curve: list
    node_free: NDArray[np.bool_]
    node_boundary: NDArray[np.bool_]
    node_tangents: list
    edge_stops: list = field(default_factory=list)


def _boundary_tangents(p, bnd, tol):
    """Unit directions, from ``p``, along the boundary edges that pass through ``p``."""
    out = []
    a = bnd.seg_start
    b = bnd.seg_end
    d = b - a
    L2 = np.einsum("ij,ij->i", d, d)
    t = np.clip(np.einsum("ij,ij->i", p - a, d) / L2, 0.0, 1.0)
    dist = np.linalg.norm(a + t[:, None] * d - p, axis=1)
    for k in np.flatnonzero(dist <= tol):
        u = d[k] / np.sqrt(L2[k])
        if np.linalg.norm(p - a[k]) > tol:
            out.append(-u)
        if np.linalg.norm(p - b[k]) > tol:
            out.append(u)
    return np.array(out).reshape(-1, 2)


#: Corners of exact constraints that turn by less than this [rad] are vertices of the 1D
#: cells inside one edge rather than nodes (a node would shrink the 1D cells near it).
MAX_CHAIN_TURN = np.deg2rad(45.0)

#: Arms of a node at angles this close [rad] start alike (the same arms' angles in map
#: coordinates differ from those in local ones by ~1e-11).
_SAME_ANGLE = 1e-8
#: Relative margin of the marching decisions (ties of round sizes and lengths go one way
#: in every frame).
_TIE = 1e-9


def _turns(poly):
    """Turning angle [rad] at every interior vertex of a polyline."""
    d = np.diff(poly, axis=0)
    a = np.arctan2(d[:, 1], d[:, 0])
    return np.abs((np.diff(a) + np.pi) % (2 * np.pi) - np.pi)


def edge_network(pieces, constraint, *, interpolate, boundary=None, tol,
                 max_turn: float = MAX_CHAIN_TURN) -> EdgeNetwork:
    """Nodes and edges of constraint pieces (see :class:`EdgeNetwork`).

    ``interpolate[c]`` true makes constraint ``c``'s pieces single edges that follow the
    curve (corners are not nodes).  Otherwise a piece is cut into edges at its corners
    that turn by ``max_turn`` or more (those are nodes); the milder corners stay inside
    an edge as stops, vertices that the 1D cells must have.
    """
    pts = []
    edges = []
    cons = []
    piece_of = []
    curves = []
    stops = []
    for k, (poly, c) in enumerate(zip(pieces, constraint)):
        poly = np.asarray(poly, dtype=float)
        if interpolate[c]:
            pts += [poly[0], poly[-1]]
            edges.append((len(pts) - 2, len(pts) - 1))
            curves.append(poly)
            cons.append(c)
            piece_of.append(k)
            stops.append(np.zeros(0))
            continue
        cuts = np.r_[0, 1 + np.flatnonzero(_turns(poly) >= max_turn), len(poly) - 1]
        for i0, i1 in zip(cuts[:-1], cuts[1:]):
            cv = poly[i0:i1 + 1]
            pts += [cv[0], cv[-1]]
            edges.append((len(pts) - 2, len(pts) - 1))
            curves.append(cv)
            cons.append(c)
            piece_of.append(k)
            stops.append(np.cumsum(np.linalg.norm(np.diff(cv, axis=0), axis=1))[:-1])
    pts = np.asarray(pts).reshape(-1, 2)
    # merge coincident end points into nodes
    tree = cKDTree(pts)
    pairs = tree.query_pairs(tol, output_type="ndarray")
    rep = lowest_in_component(len(pts), pairs[:, 0], pairs[:, 1])
    used, inv = np.unique(rep, return_inverse=True)
    nodes = pts[used]
    edge_nodes = inv[np.asarray(edges, dtype=np.int64).reshape(-1, 2)]
    keep = edge_nodes[:, 0] != edge_nodes[:, 1]
    edge_nodes = edge_nodes[keep]
    curves = [c for c, k in zip(curves, keep) if k]
    stops = [st for st, k in zip(stops, keep) if k]
    cons = np.asarray(cons, dtype=np.int64)[keep]
    piece_of = np.asarray(piece_of, dtype=np.int64)[keep]
    # curve end points snap to their nodes
    for e, cv in enumerate(curves):
        cv = cv.copy()
        cv[0] = nodes[edge_nodes[e, 0]]
        cv[-1] = nodes[edge_nodes[e, 1]]
        curves[e] = cv
    degree = np.bincount(edge_nodes.ravel(), minlength=len(nodes))
    if boundary is not None:
        on_b = shapely.distance(boundary.polygon.boundary, shapely.points(nodes)) <= tol
    else:
        on_b = np.zeros(len(nodes), bool)
    tangents = [(_boundary_tangents(nodes[i], boundary, tol) if on_b[i] else
                 np.zeros((0, 2))) for i in range(len(nodes))]
    return EdgeNetwork(nodes, edge_nodes, cons, piece_of, curves, (degree == 1) & ~on_b,
                       on_b, tangents, stops)


@dataclass(frozen=True, eq=False)
class SurfaceSites2D:
    """Sites generated for face constraints (see :func:`surface_sites_2d`).

    Attributes
    ----------
    sites : (num_sites, 2) float [m]
        Mirror pairs of every 1D cell, then tip sites.
    pairs : (num_segments, 2) int
        The two sites (rows of ``sites``) of every 1D cell: the grid face between their
        cells is the 1D cell.
    vertices : (num_vertices, 2) float [m]
        Vertices of the 1D tessellation (the circle centres; grid nodes).
    radii : (num_vertices,) float [m]
        Circle radius of every vertex.
    segments : (num_segments, 2) int
        The two vertices of every 1D cell.
    segment_constraint : (num_segments,) int
        Index of the user's face constraint each 1D cell traces.
    tips : (num_tips,) int
        Rows of ``sites`` that are tip sites (at free ends).
    site_constraint : (num_sites,) int
        Constraint each site belongs to.
    site_circles : (num_sites, 4) int
        The vertex circles each site lies on by construction (-1 pads): two for a site
        of one 1D cell, three for the site a merged acute wedge shares between two arms
        (the node's and both first vertices'), four for a ladder's rung site (two
        vertices on each arm, see :mod:`pebigrid.sites.ladders`), one for a tip site.
    traced : list of (k, 2) float
        Per user constraint, the 1D cells actually traced (corners are cut where the
        constraint was interpolated), as an array of segments (k, 2, 2).
    refinements : int
        Rounds of local refinement that conflicts needed.
    """

    sites: NDArray[np.float64]
    pairs: NDArray[np.int64]
    vertices: NDArray[np.float64]
    radii: NDArray[np.float64]
    segments: NDArray[np.int64]
    segment_constraint: NDArray[np.int64]
    tips: NDArray[np.int64]
    site_constraint: NDArray[np.int64]
    site_circles: NDArray[np.int64]
    traced: list = field(default_factory=list)
    refinements: int = 0

    @property
    def centres(self) -> NDArray[np.float64]:
        """Circle centres (MRST's ``F.c.CC``): the vertices."""
        return self.vertices


# -------------------------------------------------------------------------- size field
class _SizeField:
    """Target 1D cell size: the requested size, capped by cones around refinement points
    (``cap + grading * distance``)."""

    def __init__(self, base, grading):
        self.base = base
        self.g = grading
        self.pts = np.zeros((0, 2))
        self.caps = np.zeros(0)
        self._tree = None

    def add(self, pts, caps):
        self.pts = np.vstack([self.pts, pts])
        self.caps = np.concatenate([self.caps, caps])
        self._tree = None

    def __call__(self, x):
        h = np.asarray(self.base(x), dtype=float)
        if self.caps.size:
            if self._tree is None:
                self._tree = cKDTree(self.pts)
            tree = self._tree
            k = min(16, self.caps.size)
            d, i = tree.query(x, k=k)
            d = d.reshape(len(x), k)
            i = i.reshape(len(x), k)
            h = np.minimum(h, (self.caps[i] + self.g * d).min(axis=1))
        return h


def _curve_samples(curve, step):
    """Points along a polyline every ``step`` or closer, with their arc length."""
    seg = np.diff(curve, axis=0)
    sl = np.linalg.norm(seg, axis=1)
    out = [curve[:1]]
    s = [np.zeros(1)]
    acc = 0.0
    for k in range(len(seg)):
        # (robust at exact multiples of the step, so rounding of the input does not
        # change the number of samples)
        m = max(1, int(np.ceil(sl[k] / step * (1 - 1e-9))))
        t = np.arange(1, m + 1) / m
        out.append(curve[k] + t[:, None] * seg[k])
        s.append(acc + t * sl[k])
        acc += sl[k]
    return np.vstack(out), np.concatenate(s)


def _point_at(curve, cum, s):
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(curve) - 2)
    seg = curve[k + 1] - curve[k]
    ln = cum[k + 1] - cum[k]
    t = np.where(ln > 0, (s - cum[k]) / np.where(ln > 0, ln, 1), 0.0)
    return curve[k] + t[:, None] * seg


_FEATURE_INDEX: dict = {}

#: Interpolated constraints: the traced chords stay within this fraction of the requested
#: size of the curve (refined where they would not: sharp bends).
MAX_CHORD_DEVIATION = 0.1


def _feature_index(net: EdgeNetwork, bnd, step):
    """The geometry :func:`_feature_size` searches (every constraint and boundary segment,
    sampled every ``step``, in a KD-tree), built once per network: the conflict rounds of
    :func:`surface_sites_2d` call it with new samples on the same geometry."""
    key = (id(net), id(bnd), step)
    hit = _FEATURE_INDEX.get(key)
    if hit is not None and hit[0] is net and hit[1] is bnd:
        return hit[2]
    ne = len(net.edge_curve)
    sa, sb, sid = [], [], []
    for e, cv in enumerate(net.edge_curve):
        sa.append(cv[:-1])
        sb.append(cv[1:])
        sid.append(np.full(len(cv) - 1, e))
    if bnd is not None:
        sa.append(bnd.seg_start)
        sb.append(bnd.seg_end)
        sid.append(ne + np.arange(bnd.num_segments))
    sa = np.vstack(sa)
    sb = np.vstack(sb)
    sid = np.concatenate(sid)
    # samples along every segment, remembering their segment
    seg_len = np.linalg.norm(sb - sa, axis=1)
    m = np.maximum(1, np.ceil(seg_len / step * (1 - 1e-9)).astype(np.int64))
    seg_of = np.repeat(np.arange(len(sa)), m + 1)
    t = np.concatenate([np.arange(k + 1) / k for k in m])
    spts = sa[seg_of] + t[:, None] * (sb - sa)[seg_of]
    first_dir = np.zeros((ne, 2, 2))
    for e, cv in enumerate(net.edge_curve):
        u = cv[1] - cv[0]
        first_dir[e, 0] = u / np.linalg.norm(u)
        w = cv[-2] - cv[-1]
        first_dir[e, 1] = w / np.linalg.norm(w)
    out = (sa, sb, sid, seg_of, spts, cKDTree(spts), first_dir)
    _FEATURE_INDEX.clear()  # one network at a time: no unbounded growth
    _FEATURE_INDEX[key] = (net, bnd, out)
    return out


#: Along a fault that ends on the boundary, the boundary counts as this many times
#: farther than it is in the local feature size (the wedge between them needs room
#: for one row of sites, not for two).
BOUNDARY_FEATURE_FACTOR = 1.6


def _feature_size(net: EdgeNetwork, samples, sample_edge, bnd, tol, step):
    """Distance from every sample to the nearest *other* edge or boundary segment.

    Candidates are the segments of the 32 nearest samples of other edges (samples every
    ``step`` or closer), whose distances are then computed exactly; only distances up to
    ~8 ``step`` can be missed, and those never limit the size.  Edges sharing a node with
    the sample's edge count only where the sample lies on their side of the node (so arms
    meeting at a node constrain each other by ``t sin(angle)`` when the angle is acute,
    and not at all otherwise).  Along an edge with an end on the boundary, boundary
    distances count ``BOUNDARY_FEATURE_FACTOR`` times.
    """
    ne = len(net.edge_curve)
    idx = _feature_index(net, bnd, step)
    sa, sb, sid, seg_of, spts, tree, first_dir = idx
    k = min(32, len(spts))
    _, j = tree.query(samples, k=k, workers=query_workers(len(samples), 20000))
    j = j.reshape(len(samples), k)
    cs = seg_of[j]
    ce = sid[cs]
    a = sa[cs]
    d = sb[cs] - a
    L2 = np.maximum(np.einsum("ikj,ikj->ik", d, d), 1e-300)
    tt = np.clip(np.einsum("ikj,ikj->ik", samples[:, None, :] - a, d) / L2, 0.0, 1.0)
    dist = np.linalg.norm(a + tt[..., None] * d - samples[:, None, :], axis=-1)
    ok = ce != sample_edge[:, None]
    en = net.edge_nodes
    is_edge = ce < ne
    cen = np.where(is_edge, ce, 0)
    for side_own in (0, 1):
        node = en[sample_edge, side_own]
        rel = samples - net.nodes[node]
        for side_c in (0, 1):
            shared = is_edge & (en[cen, side_c] == node[:, None])
            if not shared.any():
                continue
            dot = np.einsum("ij,ikj->ik", rel, first_dir[cen, side_c])
            ok &= ~(shared & (dot <= tol))
    # boundary segments through an end node of the sample's edge: same rule
    if bnd is not None:
        isb = ~is_edge
        for side_own in (0, 1):
            node = net.nodes[en[sample_edge, side_own]]
            at = isb & (np.linalg.norm(a + tt[..., None] * d - node[:, None, :], axis=-1) <= tol)
            ok &= ~at
    dist = np.where(ok, dist, np.inf)
    # in the wedge between a fault and the boundary it ends on, the boundary has no
    # sites of its own: the fault's sites need only stay inside it (offset ~1/3 of the
    # 1D cell), not clear of another constraint's circles
    if bnd is not None and net.node_boundary.any():
        ends_on_bnd = net.node_boundary[en[sample_edge]].any(axis=1)
        wedge = ~is_edge & ends_on_bnd[:, None]
        dist = np.where(wedge, BOUNDARY_FEATURE_FACTOR * dist, dist)
    return dist.min(axis=1)


def _angles(v):
    return np.arctan2(v[..., 1], v[..., 0])


@renamed(lines="face_constraints", interpolate="interpolate_fc", size_function="fc_rho",
         grading="gradation")
def surface_sites_2d(face_constraints, cell_size, *, circle_factor: float = 0.6,
                     interpolate_fc=False, fc_rho=None, boundary=None,
                     feature_factor: float = 0.9, gradation: float = 0.3,
                     max_refinements: int = 16, spread: bool = True,
                     pieces=None, plain_nodes=None) -> SurfaceSites2D:
    """Sites whose PEBI faces trace the face constraints ``lines`` exactly.

    Parameters
    ----------
    face_constraints : sequence of (k, 2) array_like of float [m]
        Face constraints (faults, fractures), in the user's numbering.
    cell_size : float [m]
        Target length of the 1D cells along the constraints.
    circle_factor : float, default 0.6
        Circle radius over 1D cell length, strictly inside (0.5, 1): smaller puts the
        sites closer to the constraint.
    interpolate_fc : bool or sequence of bool, default False
        Per constraint: place vertices along the curve by arc length (corners are cut,
        suited to curves made of many short segments) instead of keeping every corner.
        This is the equilibrium of MRST's force-balance smoothing along the curve with
        the size function, solved directly.  The traced chords (``SurfaceSites2D.traced``)
        stay within 10% of the requested local cell size of the input curve: where they
        would not (sharp bends), the size is refined there.
    fc_rho : callable, optional
        ``size_function(xy) -> factor`` multiplying ``cell_size`` (MRST ``distFun``/
        ``FCRho``), vectorised over ``(n, 2)`` points.
    boundary : (k, 2) array_like or shapely.Polygon, optional
        Domain: constraints are clipped to it and sites kept inside it.
    feature_factor : float, default 0.9
        1D cells are at most this fraction of the distance to the nearest other
        constraint or the boundary (the local feature size).
    gradation : float, default 0.3
        Largest growth of the 1D cell size per unit length along a constraint.
    max_refinements : int, default 16
        Rounds of local halving of the size where a site falls in a foreign circle.
    spread : bool, default True
        Where sites of different constraints (or of one constraint bending back) are
        nearly but not exactly cocircular -- a Voronoi face shorter than 2% of the local
        cell size -- change the radius of one vertex circle by a few percent (the
        vertices, hence the traced constraint, do not move; conformity is re-checked).

    plain_nodes : (k, 2) array_like of float [m], optional
        Nodes (junctions) whose acute wedges get one site per arm from the start instead
        of a shared site: where an earlier placement of the same network had to give the
        shared site up (the builders' graded second placement passes the first's).

    Returns
    -------
    SurfaceSites2D

    Raises
    ------
    InvalidGeometryError
        Bad constraints or options (the message names the constraint index).
    ConstraintConflictError
        Conformity is impossible within ``max_refinements`` (names constraints, point).

    See Also
    --------
    MRST ``surfaceSites2D``.  Unlike it, intersections at any angle are traced by one
    shared circle through all arms' sites, and sizes adapt automatically where constraints
    come close (no hand-placed refinement points).
    """
    from ..geometry.polygons import as_boundary
    from ..geometry.polylines import as_polylines, split_at_intersections_2d

    if not (np.isfinite(circle_factor) and 0.5 < circle_factor < 1.0):
        raise OptionError(
            f"circle_factor must lie strictly between 0.5 and 1, got {circle_factor!r}")
    h0 = float(cell_size)
    if not (np.isfinite(h0) and h0 > 0):
        raise OptionError(f"cell_size must be a positive number, got {cell_size!r}")
    face_constraints = as_polylines(face_constraints, "face_constraints")
    nlines = len(face_constraints)
    interp = flags("interpolate_fc", interpolate_fc, nlines)
    bnd = as_boundary(boundary) if boundary is not None else None
    if pieces is None:
        split = split_at_intersections_2d(face_constraints, (), boundary=boundary)
        pieces = (split.pieces, split.source)
    piece_lines, piece_source = pieces
    allpts = np.vstack([np.vstack(piece_lines)] +
                       ([bnd.seg_start] if bnd is not None else []))
    scale = float(np.hypot(*np.ptp(allpts, axis=0))) or 1.0
    tol = 1e-10 * scale + 16 * np.finfo(float).eps * float(np.abs(allpts).max())
    net = edge_network(piece_lines, piece_source, interpolate=interp, boundary=bnd, tol=tol)

    if fc_rho is None:
        def base(x):
            return np.full(len(x), h0)
    else:
        def base(x):
            v = np.asarray(fc_rho(x), dtype=float).reshape(-1)
            if v.shape[0] != len(x) or not np.all(np.isfinite(v) & (v > 0)):
                raise OptionError(
                    "size_function must return one finite positive value per point")
            return h0 * v
    field_ = _SizeField(base, gradation)
    cf = circle_factor
    alpha_u = float(np.arccos(1.0 / (2.0 * cf)))

    # Local feature size along every edge (fixed: depends only on the geometry).
    step = h0 / 4.0
    samp, samp_s, samp_e = [], [], []
    for e, cv in enumerate(net.edge_curve):
        p, s = _curve_samples(cv, step)
        samp.append(p)
        samp_s.append(s)
        samp_e.append(np.full(len(p), e))
    samp_e_all = np.concatenate(samp_e)
    lfs_all = _feature_size(net, np.vstack(samp), samp_e_all, bnd, tol, step)
    lfs = np.split(lfs_all, np.cumsum([len(p) for p in samp])[:-1])

    fine_cache: dict = {}
    # nodes whose merged wedges keep conflicting next to them get one site per arm again
    # (a conflict that follows a node down every refinement is the node's arrangement)
    node_tree = cKDTree(net.nodes)
    # the last resort: everything again with one site per arm everywhere (the
    # refinements the merged wedges caused are forgotten)
    options = _PlaceOptions(cf, alpha_u, feature_factor, gradation, bnd, tol, nlines, step)
    fs = conflicts = None
    for merging in (True, False):
        near_count = np.zeros(len(net.nodes), np.int64)
        no_merge = np.full(len(net.nodes), not merging)
        no_ladder = np.zeros(len(net.nodes), bool)
        if plain_nodes is not None and len(plain_nodes):
            # nodes where an earlier placement of the same network had to give up the
            # merged wedges: plain from the start (the merged arrangement conflicts there
            # at any size, and each conflict halves the size once more)
            d_, n_ = node_tree.query(np.asarray(plain_nodes, float).reshape(-1, 2))
            no_merge[n_[d_ <= tol]] = True
        if not merging:
            field_ = _SizeField(base, gradation)
        # (merged wedges get a few rounds only: what they cannot settle quickly the
        # plain arrangement does, with the whole budget)
        budget = min(max_refinements, 6) if merging else max_refinements
        attempt = -1
        while attempt < budget:
            attempt += 1
            try:
                fs = _place(net, (samp, samp_s, lfs), field_, options,
                            fine_cache=fine_cache, no_merge=no_merge, no_ladder=no_ladder)
            except _Retry as r:
                field_.add(r.where[None], 0.5 * field_(r.where[None]))
                continue
            conflicts = _conflicts(fs, bnd, tol)
            if conflicts is None:
                if spread:
                    fs = _spread(fs, len(net.nodes), cf, bnd, tol, base)
                out = fs if attempt == 0 else _with_refinements(fs, attempt)
                object.__setattr__(out, "_plain_nodes", net.nodes[no_merge] if merging
                                   else net.nodes)
                return out
            where, local_h = conflicts
            d, n = node_tree.query(where)
            hit = np.zeros(len(net.nodes), bool)
            hit[n[d <= 4.0 * local_h]] = True
            # a ladder next to a conflict: its wedge's one shared site again, at the same
            # sizes (before anything is halved)
            lad_pts, lad_node = getattr(fs, "_ladders", (np.zeros((0, 2)), None))
            if len(lad_pts):
                d_l, k_l = cKDTree(lad_pts).query(where)
                lad = np.unique(lad_node[k_l[d_l <= tol]])
                if lad.size:   # (not a refinement: no attempt spent, once per node)
                    no_ladder[lad] = True
                    attempt -= 1
                    continue
            if merging:
                # a merged wedge next to a conflict for the second time: the plain
                # arrangement there at the same sizes (a wedge whose arrangement still
                # conflicts after one halving conflicts at any size; halving again would
                # only shrink the cells around it)
                wedge = np.zeros(len(net.nodes), bool)
                circ = fs.site_circles[fs.site_circles[:, 2] >= 0].ravel()
                wedge[circ[(circ >= 0) & (circ < len(net.nodes))]] = True
                switch = hit & wedge & ~no_merge & (near_count >= 1)
                if switch.any():
                    no_merge |= switch
                    near_count = np.where(hit, near_count + 1, 0)
                    continue
            field_.add(where, 0.5 * local_h)
            near_count = np.where(hit, near_count + 1, 0)
            no_merge |= near_count >= 2
        merged_any = fs is not None and bool(np.any(fs.site_circles[:, 2] >= 0))
        if not merged_any:
            break   # no merged wedge took part: nothing to retry without them
    # still conflicting: report
    if conflicts is None:  # the last attempts could not even place the vertices
        raise ConstraintConflictError(
            "face constraints are too close to each other to be tessellated; refine "
            "cell_size or move them apart")
    where, _ = conflicts
    p = where[0]
    near = np.flatnonzero(np.linalg.norm(fs.vertices[fs.segments[:, 0]] - p, axis=1)
                          <= 2 * fs.radii.max())
    names = sorted(set(int(c) for c in fs.segment_constraint[near]))
    raise ConstraintConflictError(
        f"face constraints {names} cannot be traced conformally near "
        f"({p[0]:.10g}, {p[1]:.10g}) after {max_refinements} local refinements; refine "
        "cell_size there or move the constraints apart")


def _spread(fs, num_nodes, cf, bnd, tol, base):
    """``fs`` with radii changed where face sites are nearly cocircular (see
    :func:`pebigrid.sites.spread.spread_near_cocircular`); ``fs`` itself if that would
    break conformity."""
    V, R, S = fs.vertices, fs.radii, fs.segments
    deg = np.bincount(S.ravel(), minlength=len(V))
    movable = (np.arange(len(V)) >= num_nodes) & (deg == 2)
    sc = fs.site_circles
    shared = sc[:, 2] >= 0      # a merged wedge's or a ladder's site: its circles stay
    fixed = sc[shared].ravel()
    movable[fixed[fixed >= 0]] = False
    r_site = np.where(sc >= 0, R[np.maximum(sc, 0)], np.inf).min(axis=1)
    inside = None if bnd is None else \
        (lambda p: shapely.intersects_xy(bnd.polygon, p[:, 0], p[:, 1]))
    R2, X2, changed = spread_near_cocircular(fs.sites, V, R, S, sc, movable, r_site / cf,
                                             requested_size=base(fs.sites), inside=inside,
                                             tol=tol, pairs=fs.pairs)
    if changed == 0:
        return fs
    out = SurfaceSites2D(X2, fs.pairs, V, R2, S, fs.segment_constraint, fs.tips,
                    fs.site_constraint, sc, fs.traced, fs.refinements)
    if _conflicts(out, bnd, tol) is not None:  # pragma: no cover - safety net
        return fs
    return out


def _with_refinements(fs, k):
    return SurfaceSites2D(fs.sites, fs.pairs, fs.vertices, fs.radii, fs.segments,
                     fs.segment_constraint, fs.tips, fs.site_constraint, fs.site_circles,
                     fs.traced, k)


class _PlaceOptions(NamedTuple):
    """The fixed inputs of :func:`_place`: circle factor ``cf``, the largest half-angle
    of a node's sites ``alpha_u``, the feature factor ``kappa``, the gradation ``g``, the
    domain ``bnd`` and tolerance ``tol``, the number of constraints, the feature-index
    step ``g_step``; ``symmetric`` arms mirror each other, ``merge_wedges`` gives acute
    wedges one shared site, ``ladders`` gives those still narrower than a cell beyond it
    one row of cells spanning them (see :mod:`pebigrid.sites.ladders`)."""

    cf: float
    alpha_u: float
    kappa: float
    g: float
    bnd: object
    tol: float
    nlines: int
    g_step: float
    symmetric: bool = True
    merge_wedges: bool = True
    ladders: bool = True


def _place(net, samples, field_, opt: _PlaceOptions, *, fine_cache=None, no_merge=None,
           no_ladder=None):
    """Tessellate every edge and place the sites (one attempt).

    ``samples`` are the edges' sample points, their arc lengths and feature sizes;
    ``fine_cache`` (a dict, edge -> sorted arc lengths and their feature sizes) carries
    the feature sizes of the fine evaluation points from one attempt to the next: a
    point at the same arc length of the same edge is the same point, so its value is
    reused exactly (the attempts differ only near the refinements).

    ``opt.merge_wedges``: an acute wedge between two arms of a node gets one site on its
    bisector, shared by both arms' first 1D cells (see :func:`_merged_wedges`), instead
    of one site per arm -- one cell spanning the wedge instead of two needles; not at
    the nodes flagged in ``no_merge``; ``opt.ladders``: such a wedge still narrower
    than a cell beyond its first vertices gets a ladder (not at the nodes flagged in
    ``no_ladder``).
    """
    samp, samp_s, lfs = samples
    cf, alpha_u, kappa, g, bnd, tol, nlines, g_step, symmetric = opt[:9]
    nodes = net.nodes
    en = net.edge_nodes
    ne = len(en)
    nn = len(nodes)
    elen = np.array([np.linalg.norm(np.diff(c, axis=0), axis=1).sum() for c in net.edge_curve])
    stops = net.edge_stops if net.edge_stops else [np.zeros(0)] * ne
    h_node, first_stop = _node_sizes(net, samp, lfs, field_, kappa, elen, stops)
    first_dir, alpha, merged = _node_arms(net, h_node, elen, first_stop, alpha_u,
                                          opt.merge_wedges, no_merge)
    # faults meeting the boundary at 4-25 degrees: the node's sites on the wedge's
    # bisector, a ladder beyond them
    edge_wedges = [w for w in _boundary_wedges(net, first_dir) if no_ladder is None or
                   not no_ladder[en[w[0], w[1]]]] if opt.ladders and bnd is not None else []
    for e, side, _, theta in edge_wedges:
        alpha[e, side] = 0.5 * theta
    h_node = _graded_first_vertices(h_node, alpha, alpha_u, cf, g, en, elen)
    laddered = [w for w in _ladder_candidates(merged, alpha) if no_ladder is None or
                not no_ladder[en[w[0][0], w[0][1]]]] if opt.ladders else []
    if laddered:
        h_node = _graded_first_vertices(_ladder_apex_sizes(net, laddered, alpha, alpha_u, cf,
                                                           h_node), alpha, alpha_u, cf, g,
                                        en, elen)
    R_node = cf * h_node
    ladders = _wedge_ladders(net, laddered, alpha, alpha_u, R_node, elen, first_stop,
                             field_) if laddered else {}
    if edge_wedges:
        ladders.update(_boundary_ladders(net, edge_wedges, bnd, alpha_u, R_node, elen,
                                         first_stop, field_))
    # first vertices next to the nodes, then fine evaluation points along every edge
    plan = []
    fine_pts, fine_edge, fine_known = [], [], []
    for e in range(ne):
        cv = net.edge_curve[e]
        cum = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(cv, axis=0), axis=1))])
        A, B = en[e]
        RA, RB = R_node[A], R_node[B]
        aA, aB = alpha[e]
        R1A = RA * np.sin(aA) / np.sin(alpha_u)
        R1B = RB * np.sin(aB) / np.sin(alpha_u)
        d1A = RA * np.cos(aA) + R1A * np.cos(alpha_u)
        d1B = RB * np.cos(aB) + R1B * np.cos(alpha_u)
        L = elen[e]
        # a first vertex just short of the first stop goes onto it (no sliver 1D cell);
        # its circle still passes through the node circle's sites at angle aA ("short"
        # with a relative margin: a stop at L / 2 and a node size of L / 3 tie exactly,
        # and round-off -- map coordinates -- must not break the tie)
        if (e, 0) in ladders:   # the arm's 1D cells start where its wedge's ladder ends
            d1A, R1A = ladders[e, 0][0][-1], ladders[e, 0][1][-1]
        elif first_stop[e, 0] - d1A < 0.5 * R1A / cf * (1 + 1e-9):
            d1A = first_stop[e, 0]
            R1A = float(np.sqrt(RA * RA + d1A * d1A - 2 * RA * d1A * np.cos(aA)))
        if (e, 1) in ladders:
            d1B, R1B = ladders[e, 1][0][-1], ladders[e, 1][1][-1]
        elif first_stop[e, 1] - d1B < 0.5 * R1B / cf * (1 + 1e-9):
            d1B = first_stop[e, 1]
            R1B = float(np.sqrt(RB * RB + d1B * d1B - 2 * RB * d1B * np.cos(aB)))
        sA, sB = d1A, L - d1B
        if sB - sA <= 1e-9 * L:
            # (the end whose first vertex lies farther: A on a tie, as round-off falls)
            raise _Retry(nodes[A] if d1A >= d1B * (1 - _TIE) else nodes[B])
        step = max(samp_s[e][1] - samp_s[e][0], 1e-300) if len(samp_s[e]) > 1 else L
        # the geometry's own samples between the first vertices (their feature size is
        # known), the first vertices, and finer samples near them
        su = samp_s[e]
        mid = (su > sA) & (su < sB)
        st = stops[e][(stops[e] > sA) & (stops[e] < sB)]
        # stops and the middle of every piece between them carry the pieces' lengths
        cut = np.r_[sA, st, sB]
        sf = [su[mid], [sA, sB], st, 0.5 * (cut[1:] + cut[:-1])]
        for s0, hend, sgn in ((sA, R1A / cf, 1.0), (sB, R1B / cf, -1.0)):
            dsp = 0.25 * hend * 1.2 ** np.arange(64)
            dsp = dsp[np.cumsum(dsp) < min(8 * step, 0.5 * (sB - sA))]
            sf.append(s0 + sgn * np.cumsum(dsp))
        # around every refinement point near the edge, samples as fine as its cone, so
        # the sizes see its dip from both sides
        sf += _cap_samples(field_, cv, cum, sA, sB, step)
        known = np.r_[lfs[e][mid], np.full(sum(len(x) for x in sf[1:]), np.nan)]
        sf, first = _unique_positions(np.concatenate(sf), 1e-9 * L)
        known = known[first]
        if fine_cache is not None and e in fine_cache:
            old_s, old_lfs = fine_cache[e]
            at = np.minimum(np.searchsorted(old_s, sf), len(old_s) - 1)
            hit = (old_s[at] == sf) & np.isnan(known)
            known[hit] = old_lfs[at[hit]]
        plan.append((cv, cum, A, B, R1A, R1B, sA, sB, sf))
        fine_pts.append(_point_at(cv, cum, sf))
        fine_edge.append(np.full(len(sf), e))
        fine_known.append(known)
    fp = np.vstack(fine_pts)
    fe = np.concatenate(fine_edge)
    flfs = np.concatenate(fine_known)
    todo = np.isnan(flfs)
    if todo.any():
        flfs[todo] = _feature_size(net, fp[todo], fe[todo], bnd, tol, g_step)
    if fine_cache is not None:
        for e, (part, (*_, sf)) in enumerate(zip(
                np.split(flfs, np.cumsum([len(x) for x in fine_pts])[:-1]), plan)):
            fine_cache[e] = (sf, part)
    fine_h = np.minimum(field_(fp), kappa * flfs)
    fine_h = np.split(fine_h, np.cumsum([len(x) for x in fine_pts])[:-1])
    # tessellate
    dev_pts, dev_h = [], []
    verts = [nodes]
    vrad = [R_node]
    segs = []
    seg_con = []
    edge_segs = np.zeros((ne, 2), np.int64)  # first and last 1D cell of every edge
    lad_pts, lad_node = [np.zeros((0, 2))], [np.zeros(0, np.int64)]   # ladders' vertices
    nv = nn
    # sizes along every edge: cones from both first vertices, then graded
    sizes = []
    for e in range(ne):
        cv, cum, A, B, R1A, R1B, sA, sB, s = plan[e]
        h = fine_h[e].copy()
        h = np.minimum(h, R1A / cf + g * np.abs(s - sA))
        h = np.minimum(h, R1B / cf + g * np.abs(sB - s))
        st = stops[e][(stops[e] > sA) & (stops[e] < sB)]
        if st.size:  # no 1D cell longer than the piece between two stops it lies in
            cut = np.r_[sA, st, sB]
            k = np.clip(np.searchsorted(cut, s, side="right") - 1, 0, len(cut) - 2)
            piece = np.diff(cut)
            cap = piece[k]
            at = np.isin(s, st)  # a stop: the shorter of its two pieces
            cap[at] = np.minimum(cap[at], piece[k[at] - 1])
            h = np.minimum(h, cap)
        sizes.append(_graded(s, h, g))
    lock = [[None, None] for _ in range(ne)]
    if symmetric:
        lock = _symmetrise(plan, sizes, en, elen, nn, g, alpha, first_dir, field_.base(nodes))
    for e in range(ne):
        cv, cum, A, B, R1A, R1B, sA, sB, s = plan[e]
        st = stops[e][(stops[e] > sA) & (stops[e] < sB)]
        if st.size:
            pos = _march_stops(s, sizes[e], sA, sB, st, lock[e][0], lock[e][1], elen[e])
        elif symmetric:
            pos = _march(s, sizes[e], sA, sB, lock[e][0], lock[e][1], elen[e])
        else:
            pos = _equidistribute(s, sizes[e], sA, sB)
        n_lad = [0, 0]     # ladder vertices before the march's first vertex, per end
        if (e, 0) in ladders:
            d_l = ladders[e, 0][0][:-1]
            pos = np.r_[d_l, pos]
            n_lad[0] = len(d_l)
        if (e, 1) in ladders:
            d_l = ladders[e, 1][0][:-1]
            pos = np.r_[pos, (elen[e] - d_l)[::-1]]
            n_lad[1] = len(d_l)
        if n_lad[0] + n_lad[1] and len(stops[e]):
            # (a ladder vertex on a corner is on it exactly: distances from end B
            # round-trip through ``elen - s``)
            k = np.clip(np.searchsorted(stops[e], pos), 1, len(stops[e])) - 1
            for kk in (k, np.minimum(k + 1, len(stops[e]) - 1)):
                snap = np.abs(pos - stops[e][kk]) <= 1e-9 * elen[e]
                pos = np.where(snap, stops[e][kk], pos)
        m = len(pos) - 1
        pts = _point_at(cv, cum, pos)
        if len(cv) > 2 and not len(stops[e]):
            # interpolated curve: the traced chords must stay close to it
            chain = np.vstack([nodes[A], pts, nodes[B]])
            dev, near_len = _deviation(cv[1:-1], chain)
            bad = dev > MAX_CHORD_DEVIATION * field_.base(cv[1:-1])
            if bad.any():
                dev_pts.append(cv[1:-1][bad])
                dev_h.append(near_len[bad])
        ids = np.concatenate([[A], nv + np.arange(m + 1), [B]])
        seglen = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        r = np.empty(m + 1)
        r[1:-1] = cf * np.maximum(seglen[:-1], seglen[1:])
        if (e, 0) in ladders:
            r[:n_lad[0] + 1] = ladders[e, 0][1]
        else:
            r[0] = R1A
        if (e, 1) in ladders:
            r[m - n_lad[1]:] = ladders[e, 1][1][::-1]
        else:
            r[-1] = R1B
        for side, k in ((0, n_lad[0]), (1, n_lad[1])):
            if (e, side) in ladders:
                lad_pts.append(pts[:k + 1] if side == 0 else pts[m - k:])
                lad_node.append(np.full(k + 1, en[e, side]))
        verts.append(pts)
        vrad.append(r)
        nv += m + 1
        first = sum(len(x) for x in segs)
        edge_segs[e] = (first, first + m + 1)
        segs.append(np.column_stack([ids[:-1], ids[1:]]))
        seg_con.append(np.full(m + 2, net.edge_constraint[e]))
    V = np.vstack(verts)
    R = np.concatenate(vrad)
    S = np.vstack(segs)
    SC = np.concatenate(seg_con)
    if merged:
        R = _wedge_radii([w for w in merged if w[0] not in ladders], edge_segs, V, R, S, en)
    # sites at circle intersections
    left, right, ok = circle_sites(V, R, S)
    ns = len(S)
    sites = [left, right]
    pairs = np.column_stack([np.arange(ns), ns + np.arange(ns)])
    circles = np.column_stack([np.vstack([S, S]), np.full((2 * ns, 2), -1)])
    # tips
    tips = []
    tip_circ = []
    for n in np.flatnonzero(net.node_free):
        e, side = np.argwhere(en == n)[0]
        tips.append(nodes[n] - R[n] * first_dir[e, side])
        tip_circ.append([n, -1, -1, -1])
    tips = np.array(tips).reshape(-1, 2)
    allsites = np.vstack(sites + [tips])
    site_con = np.concatenate([SC, SC, [net.edge_constraint[np.argwhere(en == n)[0][0]]
                                        for n in np.flatnonzero(net.node_free)]]).astype(np.int64)
    site_circ = np.vstack([circles, np.array(tip_circ, dtype=np.int64).reshape(-1, 4)])
    num_tips = len(tips)
    if merged:
        allsites, pairs, site_con, site_circ, tip_rows = _share_wedge_sites(
            _wedge_cells(merged, ladders, edge_segs), allsites, pairs, site_con, site_circ,
            S, 2 * ns)
    else:
        tip_rows = 2 * ns + np.arange(num_tips)
    traced = []
    for c in range(nlines):
        sel = SC == c
        traced.append(np.stack([V[S[sel, 0]], V[S[sel, 1]]], axis=1))
    fs = SurfaceSites2D(allsites, pairs, V, R, S, SC, tip_rows, site_con, site_circ, traced, 0)
    if not ok.all():
        object.__setattr__(fs, "_bad_pairs", np.flatnonzero(~ok))
    if dev_pts:
        object.__setattr__(fs, "_deviation", (np.vstack(dev_pts), np.concatenate(dev_h)))
    object.__setattr__(fs, "_ladders", (np.vstack(lad_pts), np.concatenate(lad_node)))
    return fs


def _unique_positions(s, tol):
    """Sorted distinct arc lengths of ``s`` and the index in ``s`` each comes from:
    values within ``tol`` of each other are one (the first listed), so that rounding --
    map coordinates -- does not decide how many evaluation points an edge gets."""
    o = np.argsort(s, kind="stable")
    v = s[o]
    start = np.flatnonzero(np.r_[True, np.diff(v) > tol])
    first = np.minimum.reduceat(o, start) if len(o) else o
    return s[first], first


def _node_sizes(net, samp, lfs, field_, kappa, elen, stops):
    """The size at every node (the field there and along its arms, at most a third of
    an arm, no more than the distance to an arm's first stop), and that distance."""
    en = net.edge_nodes
    # distance from each end to its first stop (the first vertex may not lie beyond it)
    first_stop = np.array([[st[0], elen[e] - st[-1]] if len(st) else [np.inf, np.inf]
                           for e, st in enumerate(stops)]).reshape(-1, 2)
    # sizes along edges (the field evaluated once for all samples)
    all_h = field_(np.vstack(samp))
    hs = [np.minimum(part, kappa * lfs[e]) for e, part in
          enumerate(np.split(all_h, np.cumsum([len(p) for p in samp])[:-1]))]
    h_node = np.full(len(net.nodes), np.inf)
    for e in range(len(en)):
        for side, idx in ((0, 0), (1, -1)):
            n = en[e, side]
            h_node[n] = min(h_node[n], hs[e][idx] if np.isfinite(hs[e][idx]) else np.inf,
                            elen[e] / 3.0, first_stop[e, side])
    return np.minimum(h_node, field_(net.nodes)), first_stop


def _node_arms(net, h_node, elen, first_stop, alpha_u, merge_wedges, no_merge):
    """Arm directions at every node (toward the curve at about the node's size), the
    half-angle each arm end's sites may take (``alpha``: less where arms are close), and
    the acute wedges that share one site (``merged``: pairs of (edge, side))."""
    en = net.edge_nodes
    ne = len(en)
    first_dir = np.zeros((ne, 2, 2))
    for e, cv in enumerate(net.edge_curve):
        for side in (0, 1):
            a = cv[0] if side == 0 else cv[-1]
            # direction from the node toward the curve at distance ~h_node
            s_target = min(h_node[en[e, side]], elen[e] / 2, first_stop[e, side])
            cum = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(cv, axis=0), axis=1))])
            s = s_target if side == 0 else elen[e] - s_target
            q = _point_at(cv, cum, np.array([s]))[0]
            u = q - a
            if not np.linalg.norm(u) > 0:
                u = (cv[1] - cv[0]) if side == 0 else (cv[-2] - cv[-1])
            first_dir[e, side] = u / np.linalg.norm(u)
    alpha = np.full((ne, 2), alpha_u)
    merged = []   # acute wedges with one shared site: ((e1, side1), (e2, side2))
    for n in range(len(net.nodes)):
        inc = np.argwhere(en == n)
        dirs = [first_dir[e, s] for e, s in inc]
        extra = list(net.node_tangents[n])
        if net.node_free[n]:
            extra.append(-first_dir[inc[0][0], inc[0][1]])  # tip site direction
        allv = np.array(dirs + extra).reshape(-1, 2)
        ang = _angles(allv)
        for k, (e, s) in enumerate(inc):
            diff = np.abs((ang - ang[k] + np.pi) % (2 * np.pi) - np.pi)
            diff[k] = np.inf
            gap = diff.min() if diff.size > 1 else 2 * np.pi
            if k >= len(dirs) or gap == np.inf:
                continue
            # other arms need room for their own sites (half the gap each); the boundary
            # and the tip direction need only a margin
            alpha[e, s] = min(alpha_u, 0.4 * gap)
        if merge_wedges and len(dirs) >= 2 and not (no_merge is not None and no_merge[n]):
            for k, l, a in _merged_wedges(ang, len(dirs), alpha_u):
                (e1, s1), (e2, s2) = inc[k], inc[l]
                alpha[e1, s1] = alpha[e2, s2] = a
                merged.append(((int(e1), int(s1)), (int(e2), int(s2))))
    return first_dir, alpha, merged


#: Wedges between two arms of a node narrower than this [rad] but at least
#: ``MIN_MERGE_WEDGE`` share one site (see :func:`_merged_wedges`), and those narrower
#: than ``LADDER_MAX_WEDGE`` a ladder beyond it; narrower wedges are refined instead (the
#: first vertices' circles there are too tight for one shared site).
MERGE_WEDGE = np.deg2rad(60.0)
MIN_MERGE_WEDGE = np.deg2rad(4.0)


def _merged_wedges(ang, num_arms, alpha_u):
    """Acute wedges at a node that get one shared site on their bisector.

    ``ang``: directions [rad] of the node's arms (the first ``num_arms``) and of its
    other directions (boundary tangents, the tip).  Consecutive arms ``k, l`` at angle
    ``MIN_MERGE_WEDGE <= theta <= MERGE_WEDGE`` qualify when ``theta / 2`` also fits both arms' other side
    (at most 40% of the gap there) and neither arm shares a site with another wedge of
    a different angle; narrowest wedges first.  Returns ``(k, l, theta / 2)`` triples:
    the half-angle is both arms' site angle, so their wedge sites coincide.
    """
    n = len(ang)
    order = np.argsort(ang, kind="stable")
    a = ang[order]
    gaps = (np.roll(a, -1) - a) % (2 * np.pi)   # gap i: from item order[i] to the next
    if n == 2:
        gaps = np.array([gaps[0], 2 * np.pi - gaps[0]])
    out = []
    used = {}
    # (equal wedges -- to rounding: map coordinates -- in the order of their arms)
    for i in np.argsort(np.round(gaps, 8), kind="stable"):
        k, l = int(order[i]), int(order[(i + 1) % n])
        theta = float(gaps[i])
        if not MIN_MERGE_WEDGE <= theta <= MERGE_WEDGE or k >= num_arms or l >= num_arms \
                or k == l:
            continue
        half = 0.5 * theta
        if half > alpha_u:
            continue
        ok = True
        for arm, other_gap in ((k, gaps[(i - 1) % n]), (l, gaps[(i + 1) % n])):
            if n == 2:
                other_gap = 2 * np.pi - theta
            if arm in used and abs(used[arm] - half) > _SAME_ANGLE:
                ok = False
            if half > 0.4 * other_gap and not (arm in used and
                                               abs(used[arm] - half) <= _SAME_ANGLE):
                ok = False
        if ok:
            used[k] = used[l] = half
            out.append((k, l, half))
    return out


def _arm_from_node(net, e, side):
    """Edge ``e``'s curve and arc lengths measured from its end ``side``."""
    cv = net.edge_curve[e]
    cum = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(cv, axis=0), axis=1))])
    if side == 1:
        cv, cum = cv[::-1], cum[-1] - cum[::-1]
    return cv, cum


def _edge_arm(net, e, side, elen):
    """Edge ``e`` as a ladder's arm from its end ``side``: its curve, arc lengths and
    mandatory vertices measured from that end; ladder vertices stay within 0.4 of the
    edge (the other end keeps room for its own first vertex)."""
    cv, cum = _arm_from_node(net, e, side)
    st = net.edge_stops[e] if net.edge_stops else np.zeros(0)
    st = st if side == 0 else (elen[e] - st)[::-1]
    return Arm(cv, cum, 0.4 * elen[e], st)


def _first_distance(R, a, alpha_u):
    """Distance from a node (circle radius ``R``) of the first vertex of an arm whose
    node sites lie at angle ``a``."""
    return R * np.cos(a) + R * np.sin(a) / np.sin(alpha_u) * np.cos(alpha_u)


def _elongation(poly):
    """Diameter^2 / area of a polygon, a regular hexagon being 1 (as
    :func:`pebigrid.checks.metrics.cell_elongations`)."""
    x, y = poly[:, 0], poly[:, 1]
    area = 0.5 * abs(float(x @ np.roll(y, -1) - y @ np.roll(x, -1)))
    diam2 = float((((poly[:, None, :] - poly[None]) ** 2).sum(-1)).max())
    return diam2 / max(area, 1e-300) / (8.0 / (3.0 * np.sqrt(3.0)))


def _ladder_apex_sizes(net, merged, alpha, alpha_u, cf, h_node, shrink=0.75, rounds=4):
    """Node sizes lowered where a narrow wedge's apex cell (the triangle between the node
    and the arms' first vertices, which a ladder closes with a straight face) would reach
    past a bend that narrows the wedge: while its elongation exceeds that of the
    wedge's first stretches (30% of the way) by more than 10%, the node's size shrinks by
    ``shrink`` (at most ``rounds`` times).  A straight wedge of angle theta gives about
    ``1.3 / sin(theta)`` at any size."""
    h = h_node.copy()
    for (e1, s1), (e2, s2) in merged:
        n = int(net.edge_nodes[e1, s1])
        arms = [_arm_from_node(net, e, side) for e, side in ((e1, s1), (e2, s2))]
        angles = (alpha[e1, s1], alpha[e2, s2])
        for _ in range(rounds):
            d = [_first_distance(cf * h[n], a, alpha_u) for a in angles]
            if not all(di < cum[-1] for di, (_, cum) in zip(d, arms)):
                break
            # (the traced faces are the chords from the node to the first vertices)
            apex = np.vstack([net.nodes[n]] + [_point_at(cv, cum, np.array([di]))
                                               for di, (cv, cum) in zip(d, arms)])
            near = [_point_at(cv, cum, np.array([0.3 * di]))[0] - cv[0]
                    for di, (cv, cum) in zip(d, arms)]
            sin_t = abs(near[0][0] * near[1][1] - near[0][1] * near[1][0]) / (
                np.linalg.norm(near[0]) * np.linalg.norm(near[1]))
            if not _elongation(apex) > 1.1 * 1.3 / max(sin_t, 1e-3):
                break
            h[n] *= shrink
    return h


#: Merged wedges narrower than this [rad] may get a ladder; wider ones have room for two
#: rows of cells soon after their shared site.
LADDER_MAX_WEDGE = np.deg2rad(25.0)


def _ladder_candidates(merged, alpha):
    """The merged wedges that may get a ladder: narrower than ``LADDER_MAX_WEDGE``,
    between two edges, neither arm in another merged wedge."""
    arms = [w for pair in merged for w in pair]
    return [((e1, s1), (e2, s2)) for (e1, s1), (e2, s2) in merged
            if e1 != e2 and arms.count((e1, s1)) == 1 and arms.count((e2, s2)) == 1
            and alpha[e1, s1] + alpha[e2, s2] <= LADDER_MAX_WEDGE]


def _wedge_ladders(net, merged, alpha, alpha_u, R_node, elen, first_stop, field_):
    """The ladders of the candidate wedges (:func:`_ladder_candidates`) that are
    narrower than a cell beyond their first vertices (see :mod:`pebigrid.sites.ladders`),
    as ``{(edge, side): (distances from the node, circle radii)}`` of the ladder's 1D
    vertices on that arm; the last one is where the arm's ordinary 1D cells start.
    Wedges whose arms stop (meet another constraint) right after their first vertex keep
    their one shared site."""
    out = {}
    for (e1, s1), (e2, s2) in merged:
        n = int(net.edge_nodes[e1, s1])
        firsts, sides = [], []
        for e, side in ((e1, s1), (e2, s2)):
            firsts.append(_first_distance(R_node[n], alpha[e, side], alpha_u))
            sides.append(_edge_arm(net, e, side, elen))
        # (the first vertices stay well short of the first stops)
        if not all(d < min(arm.limit, 0.8 * first_stop[e, side]) for d, arm, (e, side) in
                   zip(firsts, sides, ((e1, s1), (e2, s2)))):
            continue
        lad = ladder(net.nodes[n], sides[0], sides[1], firsts[0], firsts[1], R_node[n],
                     lambda x: float(field_(np.asarray(x, float)[None])[0]))
        if lad is None:
            continue
        out[e1, s1] = (lad.dist_a, lad.radius_a)
        out[e2, s2] = (lad.dist_b, lad.radius_b)
    return out


def _boundary_wedges(net, first_dir):
    """Faults ending on the boundary at an acute angle: ``(edge, side, tangent, theta)``
    for every node on the boundary with one arm whose angle ``theta`` to a boundary
    direction there lies between ``MIN_MERGE_WEDGE`` and ``LADDER_MAX_WEDGE``."""
    out = []
    en = net.edge_nodes
    for n in np.flatnonzero(net.node_boundary):
        inc = np.argwhere(en == n)
        tang = np.asarray(net.node_tangents[n]).reshape(-1, 2)
        if len(inc) != 1 or not len(tang):
            continue
        e, side = (int(v) for v in inc[0])
        u = first_dir[e, side]
        theta = np.arccos(np.clip(tang @ u, -1.0, 1.0))
        k = int(np.argmin(theta))
        if MIN_MERGE_WEDGE <= theta[k] <= LADDER_MAX_WEDGE:
            out.append((e, side, tang[k], float(theta[k])))
    return out


def _boundary_arm(bnd, node, tangent, length):
    """The boundary from ``node`` along ``tangent`` for ``length`` (at most its ring), as
    an :class:`~pebigrid.sites.ladders.Arm` a ladder's rung lines may cross anywhere."""
    from shapely.ops import substring

    poly = bnd.polygon
    rings = [poly.exterior] + list(poly.interiors)
    pt = shapely.Point(node)
    ring = min(rings, key=lambda r: r.distance(pt))
    c = np.asarray(ring.coords)
    L = float(ring.length)
    s0 = float(ring.project(pt)) + L
    tri = shapely.LineString(np.vstack([c, c[1:], c[1:]]))
    length = min(float(length), L)
    rev = shapely.LineString(np.asarray(tri.coords)[::-1])
    ways = [np.asarray(substring(tri, s0, s0 + length).coords),
            np.asarray(substring(rev, 3 * L - s0, 3 * L - s0 + length).coords)]

    def along(w):   # how well the way's first stretch follows the tangent
        if len(w) < 2:
            return -np.inf
        d = w[1] - w[0]
        return float(d @ tangent) / max(float(np.linalg.norm(d)), 1e-300)
    fwd = max(ways, key=along)
    fwd[0] = node
    cum = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(fwd, axis=0), axis=1))])
    return Arm(fwd, cum, float(cum[-1]))


def _boundary_ladders(net, wedges, bnd, alpha_u, R_node, elen, first_stop, field_):
    """Ladders of faults meeting the boundary at an acute angle (``wedges`` from
    :func:`_boundary_wedges`), as :func:`_wedge_ladders` gives them, for the fault's
    arm only: the rung sites are the fault's own sites on the wedge's side."""
    out = {}
    for e, side, tangent, theta in wedges:
        n = int(net.edge_nodes[e, side])
        arm = _edge_arm(net, e, side, elen)
        cv, cum = arm.curve, arm.cum
        d1 = _first_distance(R_node[n], 0.5 * theta, alpha_u)
        if not d1 < min(arm.limit, 0.8 * first_stop[e, side]):
            continue
        node = net.nodes[n]
        a1 = _point_at(cv, cum, np.array([d1]))[0]
        u = (a1 - node) / np.linalg.norm(a1 - node)
        turn = 0.5 * theta * np.sign(u[0] * tangent[1] - u[1] * tangent[0])
        c, s_ = np.cos(turn), np.sin(turn)
        p0 = node + R_node[n] * np.array([c * u[0] - s_ * u[1], s_ * u[0] + c * u[1]])
        lad = ladder(node, arm, _boundary_arm(bnd, node, tangent, arm.limit / np.cos(theta)
                                              + d1), d1, d1, R_node[n],
                     lambda x: float(field_(np.asarray(x, float)[None])[0]), first_site=p0)
        if lad is not None:
            out[e, side] = (lad.dist_a, lad.radius_a)
    return out


def _wedge_radii(merged, edge_segs, V, R, S, en):
    """Radii of the first vertices of merged wedges' arms set so that both arms' wedge
    sites are one point: on the node circle, on the bisector of the two first 1D cells
    as placed (curved arms start a little off their initial direction)."""
    R = R.copy()
    for (e1, s1), (e2, s2) in merged:
        n = en[e1, s1]
        c1, c2 = edge_segs[e1, s1], edge_segs[e2, s2]
        v1 = S[c1, 1] if S[c1, 0] == n else S[c1, 0]
        v2 = S[c2, 1] if S[c2, 0] == n else S[c2, 0]
        u1 = V[v1] - V[n]
        u2 = V[v2] - V[n]
        b = u1 / np.linalg.norm(u1) + u2 / np.linalg.norm(u2)
        w = V[n] + R[n] * b / np.linalg.norm(b)
        R[v1] = np.linalg.norm(w - V[v1])
        R[v2] = np.linalg.norm(w - V[v2])
    return R


def _wedge_cells(merged, ladders, edge_segs):
    """The pairs of 1D cells (one on each arm) whose sites in the wedge are one site:
    the arms' first 1D cells of every merged wedge, and of a wedge with a ladder its
    first ``K + 1`` (one per rung site)."""
    out = []
    for (e1, s1), (e2, s2) in merged:
        rungs = len(ladders[e1, s1][0]) if (e1, s1) in ladders else 1
        for k in range(rungs):
            out.append((edge_segs[e1, s1] + (k if s1 == 0 else -k),
                        edge_segs[e2, s2] + (k if s2 == 0 else -k)))
    return out


def _share_wedge_sites(cell_pairs, sites, pairs, site_con, site_circ, S, num_pair_sites):
    """One site per pair of 1D cells in ``cell_pairs``: of the two cells' sites, the two in
    the wedge (they coincide to round-off) become the first one; the site lies on three
    circles (the node's and both first vertices') or, a ladder's rung site, on four.
    Returns the compacted ``sites, pairs, site_con, site_circ`` and the rows of the tip
    sites."""
    pairs = pairs.copy()
    site_circ = site_circ.copy()
    gone = np.zeros(len(sites), bool)
    for c1, c2 in cell_pairs:
        a, b = pairs[c1], pairs[c2]
        d = np.linalg.norm(sites[a][:, None, :] - sites[b][None, :, :], axis=-1)
        i, j = np.unravel_index(np.argmin(d), d.shape)
        keep, drop = int(a[i]), int(b[j])
        if keep == drop or gone[drop]:
            continue
        pairs[c2, j] = keep
        gone[drop] = True
        own = set(int(v) for v in S[c1]) | set(int(v) for v in S[c2])
        site_circ[keep] = sorted(own)[:4] + [-1] * (4 - min(4, len(own)))
    new = np.cumsum(~gone) - 1
    rows = np.flatnonzero(~gone)
    tips = new[np.arange(num_pair_sites, len(sites))]
    return sites[rows], new[pairs], site_con[rows], site_circ[rows], tips


def _cap_samples(field_, cv, cum, sA, sB, step):
    """Arc lengths in ``(sA, sB)`` around the projections onto the curve ``cv`` of the
    refinement points of ``field_`` that lower the size there: steps growing from a
    quarter of the cone's value at the curve, out to where the cone no longer matters."""
    if field_.caps.size == 0:
        return []
    lo, hi = cv.min(axis=0), cv.max(axis=0)
    reach = 8.0 * step
    near = np.all((field_.pts >= lo - reach) & (field_.pts <= hi + reach), axis=1)
    if not near.any():
        return []
    P, C = field_.pts[near], field_.caps[near]
    a, b = cv[:-1], cv[1:]
    d = b - a
    L2 = np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
    t = np.clip(np.einsum("pij,ij->pi", P[:, None, :] - a[None], d) / L2[None], 0.0, 1.0)
    x = a[None] + t[..., None] * d[None]
    dist = np.linalg.norm(x - P[:, None, :], axis=-1)
    k = dist.argmin(axis=1)
    dmin = dist[np.arange(len(P)), k]
    s_c = cum[k] + t[np.arange(len(P)), k] * np.sqrt(L2[k])
    v = C + field_.g * dmin
    out = []
    for sc, vc in zip(s_c, v):
        if vc >= reach:
            continue
        dsp = np.cumsum(0.25 * vc * 1.2 ** np.arange(64))
        dsp = dsp[dsp < reach]
        pts = np.concatenate([[sc], sc + dsp, sc - dsp])
        # (strictly inside by a relative margin: a refinement point at a first vertex is
        # not a sample in one frame and one more in the other)
        eps = 1e-9 * float(cum[-1])
        out.append(pts[(pts > sA + eps) & (pts < sB - eps)])
    return out


def _graded(s, h, g):
    """``h`` limited to grow by at most ``g`` per unit length in both directions:
    ``h_k = min_j (h_j + g |s_k - s_j|)``, by two running minima."""
    fwd = np.minimum.accumulate(h - g * s) + g * s
    bwd = (np.minimum.accumulate((h + g * s)[::-1]))[::-1] - g * s
    return np.minimum(fwd, bwd)


def _symmetrise(plan, sizes, en, elen, nn, g, alpha, first_dir, h_base, reach_factor=2.0):
    """Give the arms of every node that start alike (same angle ``alpha`` of their sites
    on the node circle, hence the same first vertex) one size profile and the same vertex
    positions (measured from the node) as far as they face each other, so wedges between
    straight arms are mirror-symmetric: their site quadruples are then exactly cocircular
    (one grid node) instead of nearly so (a very short face).

    Two arms at angle ``theta`` face each other until the wedge between them is
    ``2 * reach_factor`` requested cell sizes wide: ``reach_factor * h / sin(theta / 2)``
    along them, and at most the length of the shortest arm of the group.  Returns, per
    (edge, side), None or ``(reach, t, size)``: the group's profile as a function of the
    distance ``t`` from the node, which :func:`_march` follows from that end."""
    lock = [[None, None] for _ in range(len(en))]
    for n in range(nn):
        inc_all = np.argwhere(en == n)
        al = np.array([alpha[e, side] for e, side in inc_all])
        # arms whose angles agree to 1e-8 rad start alike (angles of the same arms in
        # map coordinates differ by ~1e-11 from those in local ones)
        o = np.argsort(al, kind="stable")
        group = np.empty(len(al), np.int64)
        group[o] = np.cumsum(np.r_[0, np.diff(al[o]) > _SAME_ANGLE])
        for gi in range(int(group.max()) + 1 if len(al) else 0):
            inc = inc_all[group == gi]
            if len(inc) < 2:
                continue
            d = np.array([first_dir[e, side] for e, side in inc])
            cosang = np.clip(d @ d.T, -1.0, 1.0)
            np.fill_diagonal(cosang, -1.0)
            theta = np.arccos(cosang.max())  # the closest pair of arms in the group
            reach = min(min(elen[e] for e, _ in inc),
                        reach_factor * h_base[n] / max(np.sin(0.5 * theta), 1e-3))
            prof = _symmetrise_arms(plan, sizes, elen, g, inc, reach,
                                    2.0 * np.sin(0.5 * theta) / (2.0 * reach_factor))
            if prof is not None:
                for e, side in inc:
                    lock[e][side] = prof
    return lock


def _symmetrise_arms(plan, sizes, elen, g, inc, reach, width_factor):
    """Arms ``inc`` (edge, side) of one node get the smallest of their (graded) size
    profiles up to ``reach`` from the node, and no further than where the wedge between
    them (``t * 2 sin(theta / 2)``) is wider than ``2 reach_factor`` times that profile
    (there the arms' sites no longer see each other; ``width_factor`` is the ratio of
    the two), so a refinement along one arm beyond that is not copied onto the others.
    Returns ``(reach, t, size)`` or None."""
    ts = [(plan[e][8] if side == 0 else elen[e] - plan[e][8]) for e, side in inc]
    grid_t = _unique_positions(np.concatenate(ts), 1e-9 * reach)[0]
    grid_t = grid_t[grid_t <= reach * (1.0 + 1e-9)]
    if grid_t.size < 2:
        return None
    prof = np.full(grid_t.size, np.inf)
    for (e, side), t in zip(inc, ts):
        o = np.argsort(t)
        prof = np.minimum(prof, np.interp(grid_t, t[o], sizes[e][o]))
    apart = np.flatnonzero(grid_t * width_factor > prof)
    if apart.size:
        reach = float(grid_t[apart[0]])
        grid_t, prof = grid_t[:apart[0] + 1], prof[:apart[0] + 1]
        if grid_t.size < 2:
            return None
    for (e, side), t in zip(inc, ts):
        near = t <= reach
        sizes[e][near] = np.minimum(sizes[e][near], np.interp(t[near], grid_t, prof))
        sizes[e] = _graded(plan[e][8], sizes[e], g)
    return reach, grid_t, prof


def _equidistribute(s, h, sA, sB):
    """Vertex positions from sA to sB with spacing following ``h`` (equidistribution)."""
    w = np.concatenate([[0], np.cumsum(np.diff(s) * 0.5 * (1 / h[1:] + 1 / h[:-1]))])
    m = max(1, int(np.ceil(w[-1] - 1e-9)))
    pos = np.interp(np.arange(m + 1) * w[-1] / m, w, s)
    pos[0], pos[-1] = sA, sB
    return pos


def _graded_first_vertices(h_node, alpha, alpha_u, cf, g, en, elen):
    """Node sizes lowered until, along every edge, the first vertex next to one node is
    no larger than the first vertex next to the other plus ``g`` times the distance
    between them (else the march between them jumps in size and the vertex circles
    there swallow their neighbours' sites).

    The first vertex at an end with node size ``h`` and half-angle ``a`` has size
    ``h sin(a) / sin(alpha_u)`` and lies ``cf h (cos a + sin(a) cot(alpha_u))`` from
    the node (``alpha``: (ne, 2), per edge end).  Sizes only decrease, so the loop ends.
    """
    sa = np.sin(alpha) / np.sin(alpha_u)
    dist = cf * (np.cos(alpha) + sa * np.cos(alpha_u))
    A, B = en[:, 0], en[:, 1]
    h = h_node.copy()
    for _ in range(64):
        hA, hB = h[A], h[B]
        sizeA, sizeB = hA * sa[:, 0], hB * sa[:, 1]
        gap = np.maximum(elen - hA * dist[:, 0] - hB * dist[:, 1], 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            fA = np.minimum(1.0, (sizeB + g * gap) / sizeA)
            fB = np.minimum(1.0, (sizeA + g * gap) / sizeB)
        fA = np.where(np.isfinite(fA), fA, 1.0)
        fB = np.where(np.isfinite(fB), fB, 1.0)
        if fA.min() >= 1 - 1e-9 and fB.min() >= 1 - 1e-9:
            break
        np.minimum.at(h, A, hA * fA)
        np.minimum.at(h, B, hB * fB)
    return h


#: a march whose two walks stop less than this fraction of the local size apart takes
#: one step back, so the middle 1D cell is no sliver beside full-size neighbours
MIN_MARCH_GAP = 0.3


def _march(s, h, sA, sB, lock_a=None, lock_b=None, length=None):
    """Vertex positions from ``sA`` to ``sB``: stepping by the local size from both ends
    (positions near a node depend only on the sizes near it), evenly in the middle.

    An end with a lock ``(reach, t, size)`` (an arm mirroring other arms of its node, see
    :func:`_symmetrise`) steps by the shared profile, in the distance from its node, up to
    ``reach``; the walks meet halfway or beyond the locked stretches.  ``length`` is the
    edge length (distances from the end node B are ``length - s``)."""
    L = float(length) if length is not None else sB  # edge length (t = L - s from B)
    ra = min(lock_a[0], sB - sA) if lock_a is not None else 0.0
    rb = min(lock_b[0], sB - sA) if lock_b is not None else 0.0
    if ra + rb <= sB - sA:
        mid = float(np.clip(0.5 * (sA + sB), sA + ra, sB - rb))
    else:
        mid = sA + (sB - sA) * ra / (ra + rb)

    def walk(t0, lock, to_s, t_mid):
        # walk in the distance t from the node (bit-identical on mirrored arms)
        if lock is not None:
            reach, tg, pg = lock

            def size(t):
                return np.interp(t, tg, pg) if t <= reach else np.interp(to_s(t), s, h)
        else:
            def size(t):
                return np.interp(to_s(t), s, h)
        out = [t0]
        while True:
            hx = size(out[-1])
            # step with the size at the middle of the step (implicit midpoint, 2 passes)
            t = out[-1] + hx
            t = out[-1] + 0.5 * (hx + size(t))
            if t - t_mid >= -0.25 * hx * (1 + _TIE):
                return out
            out.append(t)

    fwd = walk(sA, lock_a, lambda t: t, mid)
    bwd = [L - t for t in walk(L - sB, lock_b, lambda t: L - t, L - mid)]
    bwd[0] = sB
    f, b = fwd[-1], bwd[-1]
    hm = 0.5 * (np.interp(f, s, h) + np.interp(b, s, h))
    if b - f < MIN_MARCH_GAP * hm * (1 + _TIE) and max(len(fwd), len(bwd)) > 1:
        # the walks stopped a sliver apart (a locked walk runs up to a stop, say): the
        # longer walk gives back its last step and the middle spans both
        (fwd if len(fwd) >= len(bwd) else bwd).pop()
        f, b = fwd[-1], bwd[-1]
        hm = 0.5 * (np.interp(f, s, h) + np.interp(b, s, h))
    # (a half rounds up, also where round-off puts it a hair below: map coordinates)
    k = max(1, int(np.floor((b - f) / hm + 0.5 + _TIE)))
    middle = f + (b - f) * np.arange(1, k) / k
    return np.concatenate([fwd, middle, bwd[::-1]])


def _march_stops(s, h, sA, sB, stops, lock_a, lock_b, length):
    """:func:`_march` through mandatory vertices ``stops`` (sorted, inside ``(sA, sB)``):
    the pieces next to the nodes are marched from their node, the others spaced evenly
    by the size."""
    cut = np.r_[sA, stops, sB]
    parts = []
    for k in range(len(cut) - 1):
        lo, hi = cut[k], cut[k + 1]
        if k == 0 or k == len(cut) - 2:
            la = lock_a if k == 0 else None
            lb = lock_b if k == len(cut) - 2 else None
            p = _march(s, h, lo, hi, la, lb, length)
        else:
            inner = (s > lo) & (s < hi)
            ss = np.r_[lo, s[inner], hi]
            p = _equidistribute(ss, np.interp(ss, s, h), lo, hi)
        p[0], p[-1] = lo, hi
        parts.append(p if k == 0 else p[1:])
    return np.concatenate(parts)


def _deviation(points, chain):
    """Distance of ``points`` to the polyline ``chain`` and the length of the nearest
    chord (the local 1D cell size there)."""
    a = chain[:-1]
    d = chain[1:] - a
    L2 = np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
    t = np.clip(((points[:, None, :] - a[None]) * d[None]).sum(-1) / L2[None], 0.0, 1.0)
    dist = np.linalg.norm(a[None] + t[..., None] * d[None] - points[:, None, :], axis=-1)
    k = dist.argmin(axis=1)
    return dist[np.arange(len(points)), k], np.sqrt(L2[k])


class _Retry(Exception):
    def __init__(self, where):
        self.where = where


def _conflicts(fs: SurfaceSites2D, bnd, tol):
    """Points needing refinement, with the local size there; None when conformal."""
    bad_pts = []
    bad_h = []
    V, R, S = fs.vertices, fs.radii, fs.segments
    seglen = np.linalg.norm(V[S[:, 1]] - V[S[:, 0]], axis=1)
    vh = np.full(len(V), np.inf)
    np.minimum.at(vh, S[:, 0], seglen)
    np.minimum.at(vh, S[:, 1], seglen)
    dv = getattr(fs, "_deviation", None)
    if dv is not None:
        bad_pts += list(dv[0])
        bad_h += list(dv[1])
    bp = getattr(fs, "_bad_pairs", None)
    if bp is not None and bp.size:
        for s in bp:
            bad_pts += [V[S[s, 0]], V[S[s, 1]]]
            bad_h += [seglen[s], seglen[s]]
    # 1. a site inside (or on) a circle it does not belong to
    tree = cKDTree(fs.sites)
    hits = tree.query_ball_point(V, R * (1 + 1e-9) + tol)
    lens = np.fromiter((len(x) for x in hits), np.int64, len(hits))
    if lens.sum():
        site = np.concatenate([np.asarray(x, np.int64) for x in hits if len(x)])
        vert = np.repeat(np.arange(len(V)), lens)
        own = (fs.site_circles[site] == vert[:, None]).any(axis=1)
        foreign = ~own
        if foreign.any():
            v_bad = np.unique(vert[foreign])
            bad_pts += list(V[v_bad])
            bad_h += list(vh[v_bad])
            circ = fs.site_circles[site[foreign]].ravel()
            circ = np.unique(circ[circ >= 0])
            bad_pts += list(V[circ])
            bad_h += list(vh[circ])
    # 2. at every vertex, the sites of each incident 1D cell must be angular neighbours
    inc_v = np.concatenate([S[:, 0], S[:, 1]])
    inc_s = np.concatenate([np.arange(len(S)), np.arange(len(S))])
    order = np.argsort(inc_v, kind="stable")
    inc_v, inc_s = inc_v[order], inc_s[order]
    starts = np.flatnonzero(np.r_[True, inc_v[1:] != inc_v[:-1]])
    ends = np.r_[starts[1:], len(inc_v)]
    # vertices with two 1D cells (all but nodes): vectorised, 4 sites each
    two = (ends - starts) == 2
    if two.any():
        a = starts[two]
        v2 = inc_v[a]
        s1, s2 = inc_s[a], inc_s[a + 1]
        four = np.column_stack([fs.pairs[s1], fs.pairs[s2]])       # (k, 4)
        ang = _angles(fs.sites[four] - V[v2][:, None, :])
        o = np.argsort(ang, axis=1)
        grp = (o >= 2).astype(int)                                  # 0: cell s1, 1: s2
        # adjacent cyclically <=> the pattern is not alternating (0101 / 1010)
        alt = (grp[:, 0] != grp[:, 1]) & (grp[:, 1] != grp[:, 2]) & (grp[:, 2] != grp[:, 3])
        bad_pts += list(V[v2[alt]])
        bad_h += list(vh[v2[alt]])
    for a, z in zip(starts[~two], ends[~two]):
        if z - a < 2:
            continue
        v = inc_v[a]
        segs = inc_s[a:z]
        # the sites around the node in angular order (a site shared by two arms' first
        # cells, in a merged wedge, once)
        uniq = np.unique(fs.pairs[segs].ravel())
        ang = _angles(fs.sites[uniq] - V[v])
        pos_of = dict(zip(uniq[np.argsort(ang)].tolist(), range(len(uniq))))
        m = len(uniq)
        # each segment's two sites must be cyclically adjacent
        for sgm in segs:
            i, j = sorted((pos_of[int(fs.pairs[sgm, 0])], pos_of[int(fs.pairs[sgm, 1])]))
            if not (j - i == 1 or (i == 0 and j == m - 1)):
                bad_pts.append(V[v])
                bad_h.append(vh[v])
                break
    # 3. no two sites nearly coincident (a face between them would carry their
    # distance's round-off amplified): closer than 1e-3 of the smaller 1D cell at them
    site_h = np.where(fs.site_circles >= 0, vh[np.maximum(fs.site_circles, 0)],
                      np.inf).min(axis=1)
    site_h = np.where(np.isfinite(site_h), site_h, 0.0)
    close = tree.query_pairs(1e-3 * float(site_h.max()), output_type="ndarray") \
        if len(fs.sites) > 1 and site_h.max() > 0 else np.zeros((0, 2), np.int64)
    if len(close):
        d = np.linalg.norm(fs.sites[close[:, 0]] - fs.sites[close[:, 1]], axis=1)
        close = close[d < 1e-3 * np.minimum(site_h[close[:, 0]], site_h[close[:, 1]])]
        for a_, b_ in close:
            for w in np.r_[fs.site_circles[a_], fs.site_circles[b_]]:
                if w >= 0:
                    bad_pts.append(V[w])
                    bad_h.append(vh[w])
    # 4. sites must lie inside the domain
    if bnd is not None:
        inside = shapely.intersects_xy(bnd.polygon, fs.sites[:, 0], fs.sites[:, 1])
        for s in np.flatnonzero(~inside):
            c = fs.site_circles[s]
            for w in c[c >= 0]:
                bad_pts.append(V[w])
                bad_h.append(vh[w])
    if not bad_pts:
        return None
    return np.array(bad_pts), np.array(bad_h)


#: the name before 0.2 (kept as an alias)
FaceSites = SurfaceSites2D
