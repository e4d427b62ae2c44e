"""Direct clipped 3D Voronoi (PEBI) grids: :func:`clipped_pebi_3d`.

Data flow
---------
1. Validate the domain: a convex polyhedron (vertices or half-spaces, as
   :func:`~pebigrid.geometry.polyhedra.as_convex_polyhedron`) or a prism ``(polygon,
   z_bottom, z_top)``, a simple polygon (convex or not) extruded between two depths.  The
   convex hull of the domain is a table of planes (for a prism: the hull edges of the
   polygon, then bottom and top) and a starting polyhedron.  Everything runs in a local
   frame centred on the domain's bounding box; tolerances are relative to its diagonal
   ``L``.  Sites outside the domain are an error; sites closer than ``duplicate_tol · L``
   are merged (the first listed is kept).
2. Every cell starts as the hull polyhedron and is clipped by the bisector planes of the
   other sites in increasing distance (numba, :mod:`._kernels_clip3d`: a half-edge
   polyhedron cut in place; neighbours from a grid of buckets, shell after shell, through
   a heap), until the *security radius* certifies it: the next site is farther than
   twice the farthest vertex.  No fixed neighbour count, no second pass.  Cells are
   clipped in parallel parts, each into its own reserved output region, and the parts
   put end to end in cell order, so the grid does not depend on the threads.  A cut that
   does not close (round-off) redoes the cell with a larger clipping tolerance.
3. Every vertex is named by the sorted quadruple of its generators (the cell's site and
   the three sites or planes whose planes meet there) and its coordinates are computed
   once from that name, so neighbouring cells share nodes bit for bit.  Vertices closer
   than ``snap_tol · L`` (cospherical sites, a plane through a Voronoi vertex) are one
   node; faces left with fewer than three nodes are dropped, so a cubic lattice gives
   cubes with six faces.  One clip plane gives one face, so coplanar Voronoi facets are
   always one face.  Near-degenerate vertices (sites cospherical up to round-off):
   a cut puts its new vertex on an end of an edge lying within the tolerance of the
   plane (never interpolated along a grazing edge); a name's coordinates are refined
   with compensated residuals and kept only if they lie within ``_CERT`` snapping radii
   of where the clipping put the vertex (a flat quadruple's planes may meet anywhere),
   else the clipped position is kept; if the two sides of a face still differ, the
   snapping is redone with a radius ``_SNAP_GROWTH`` times larger (at most
   ``_SNAP_RETRIES`` times), then an InvalidGeometryError names the sites.
   Vertices are named, computed, snapped and faces cleaned by
   compiled kernels (no sort of all records: a counting sort by the smallest site, a
   hash grid for the snapping).
4. Non-convex prisms: cells that reach a lid of the hull (an edge of the polygon's hull
   that is not one polygon edge) or overlap a pocket of the hull, or that see more than
   ``_MAX_CANDIDATES`` neighbours at once (they reach far into a pocket), are rebuilt as
   *pieces*, one per triangle of a constrained Delaunay triangulation of the polygon
   that meets the cell: the cell clipped by the triangle's three vertical edge planes
   first, then by the bisectors (exact, and convex; the order of the cuts does not
   change the piece, and a small piece is certified sooner).  Pieces of one cell that
   share a diagonal face are joined into
   one cell (faces on one plane merged by cancelling their common edges, nodes left in
   the middle of an edge removed); pieces that no diagonal joins stay separate cells with
   the same site (``Grid.site_index`` repeats), as in :func:`clipped_pebi_2d`.
5. Faces are matched by their two sites and smallest node (compiled: the partner is
   looked up among the faces of the other site), no floating-point face merging; faces
   are numbered cell by cell (``neighbors[:, 0]`` the lower cell), nodes in the order
   of their names.  The face keeps the cycle of the side ``neighbors[:, 0]``,
   counter-clockwise about the normal from ``neighbors[:, 0]`` to ``neighbors[:, 1]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InternalError, InvalidGeometryError, NearDegenerateSitesError, OptionError
from ..geometry.graph import lowest_in_component
from ..geometry.polygons import as_boundary, as_points
from ..geometry.polyhedra import as_convex_polyhedron
from ..grid.core import Csr, Grid, read_only

__all__ = ["clipped_pebi_3d"]

#: clipping tolerance relative to L: vertices this close to a plane are kept
_EPS = 1e-13
#: a vertex takes the intersection of the three planes that name it only if that lies
#: within this many snapping radii of where the clipping put it
_CERT = 0.25
#: when the two sides of a face differ, the assembly is redone with the snapping radius
#: this many times larger, at most this many times
_SNAP_GROWTH = 4.0
_SNAP_RETRIES = 3


def box_pebi_3d(sites, corners):
    """The PEBI grid of ``sites`` in a convex box (its 8 ``corners``) for the builders:
    :func:`clipped_pebi_3d` (about four times faster), and
    :func:`~pebigrid.voronoi.mirrored_3d.mirrored_pebi_3d` where the clipping kernel
    cannot resolve near-cospherical sites (``G.info["builder"]`` says which)."""
    import dataclasses

    try:
        g = clipped_pebi_3d(sites, corners)
        builder = "clipped_pebi_3d"
    except (NearDegenerateSitesError, InternalError):
        from .mirrored_3d import mirrored_pebi_3d

        g = mirrored_pebi_3d(sites, corners)
        builder = "mirrored_pebi_3d"
    return dataclasses.replace(g, _info=dict(g.info, builder=builder))


@dataclass
class _Domain:
    normals: NDArray[np.float64]      # plane table (hull planes, then cut planes), local
    offsets: NDArray[np.float64]
    num_hull: int
    centre: NDArray[np.float64]
    L: float
    volume: float
    hull_seg: NDArray[np.int64]       # boundary_segment of each hull plane, -1 lid/chain
    init: tuple = ()
    prism: dict = field(default_factory=dict)


# --------------------------------------------------------------------------- domains
def _start_polyhedron(normals, offsets, verts, tol):
    """Faces (CCW about the outward normal) and vertex generators of a convex polyhedron
    given by its planes and vertices (local frame)."""
    nh = len(normals)
    on = np.abs(verts @ normals.T - offsets) <= tol
    vg = np.zeros((len(verts), 3), np.int64)
    for v in range(len(verts)):
        ps = np.flatnonzero(on[v])
        pick = [ps[0]]
        for p in ps[1:]:
            if len(pick) == 1 and np.linalg.norm(np.cross(normals[pick[0]], normals[p])) > 1e-6:
                pick.append(p)
            elif len(pick) == 2 and abs(np.linalg.det(normals[[pick[0], pick[1], p]])) > 1e-6:
                pick.append(p)
                break
        if len(pick) < 3:
            raise InvalidGeometryError("degenerate domain: a vertex lies on fewer than three "
                                       "independent boundary planes")
        vg[v] = pick
    fl, fptr, fv = [], [0], []
    for p in range(nh):
        idx = np.flatnonzero(on[:, p])
        if idx.size < 3:
            continue
        c = verts[idx].mean(axis=0)
        nrm = normals[p]
        e1 = verts[idx[0]] - c
        e1 -= (e1 @ nrm) * nrm
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(nrm, e1)
        rel = verts[idx] - c
        ang = np.arctan2(rel @ e2, rel @ e1)
        fl.append(p)
        fv.extend(idx[np.argsort(ang)].tolist())
        fptr.append(len(fv))
    return (np.ascontiguousarray(verts, np.float64), vg, np.asarray(fl, np.int64),
            np.asarray(fptr, np.int64), np.asarray(fv, np.int64))


def _convex_domain(boundary) -> _Domain:
    dom = as_convex_polyhedron(boundary)
    verts = dom.vertices - dom.centre
    d = _Domain(normals=dom.normals.copy(), offsets=dom.local_offsets.copy(),
                num_hull=dom.num_planes, centre=dom.centre, L=dom.diameter,
                volume=dom.volume, hull_seg=dom.plane_index.astype(np.int64))
    d.init = _start_polyhedron(d.normals, d.offsets, verts, 1e-9 * d.L)
    d.prism = dict(kind="convex", planes=dom.planes(), dom=dom)
    return d


def _is_prism(boundary) -> bool:
    if not (isinstance(boundary, (tuple, list)) and len(boundary) == 3):
        return False
    try:
        import shapely
        if isinstance(boundary[0], shapely.Polygon):
            return True
    except ImportError:  # pragma: no cover
        pass
    try:
        a = np.asarray(boundary[0], dtype=np.float64)
    except (TypeError, ValueError):
        return False
    return a.ndim == 2 and a.shape[1] == 2 and np.ndim(boundary[1]) == 0


def _prism_domain(boundary) -> _Domain:
    import shapely

    poly, zb, zt = boundary
    try:
        zb, zt = float(zb), float(zt)
    except (TypeError, ValueError):
        raise InvalidGeometryError(f"prism depths must be numbers, got {boundary[1]!r}, "
                                   f"{boundary[2]!r}") from None
    if not (np.isfinite(zb) and np.isfinite(zt)):
        raise InvalidGeometryError(f"prism depths must be finite, got {zb!r}, {zt!r}")
    if not zt > zb:
        raise InvalidGeometryError(f"prism needs z_top > z_bottom, got z_bottom={zb!r}, "
                                   f"z_top={zt!r}")
    bnd = as_boundary(poly)
    if bnd.polygon.interiors:
        raise InvalidGeometryError("prism polygons with holes are not supported")
    E = bnd.num_segments
    x0, y0, x1, y1 = bnd.bounds
    c0 = np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * (zb + zt)])
    L = float(np.sqrt((x1 - x0) ** 2 + (y1 - y0) ** 2 + (zt - zb) ** 2))
    hz = 0.5 * (zt - zb)
    # convex hull of the polygon, counter-clockwise, collinear vertices dropped
    hull = shapely.convex_hull(bnd.polygon)
    hxy = np.asarray(hull.exterior.coords)[:-1]
    rel = hxy - c0[:2]
    a2 = np.sum(rel[:, 0] * np.roll(rel[:, 1], -1) - np.roll(rel[:, 0], -1) * rel[:, 1])
    if a2 < 0:
        hxy, rel = hxy[::-1], rel[::-1]
    m = len(hxy)
    seg = {}
    for b, (p, q) in enumerate(zip(bnd.seg_start, bnd.seg_end)):
        seg[(tuple(p), tuple(q))] = b
        seg[(tuple(q), tuple(p))] = b
    hull_seg = [seg.get((tuple(hxy[k]), tuple(hxy[(k + 1) % m])), -1) for k in range(m)]
    hull_seg += [E, E + 1]

    def line_plane(p, q):
        """Vertical plane through the (local) points p, q; normal to the right of p->q."""
        e = q - p
        nrm = np.array([e[1], -e[0], 0.0]) / np.hypot(e[0], e[1])
        return nrm, float(nrm[0] * p[0] + nrm[1] * p[1])

    normals, offsets = [], []
    for k in range(m):
        nrm, off = line_plane(rel[k], rel[(k + 1) % m])
        normals.append(nrm)
        offsets.append(off)
    normals += [np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, 1.0])]
    offsets += [hz, hz]
    nh = m + 2
    verts = np.vstack([np.column_stack([rel, np.full(m, -hz)]),
                       np.column_stack([rel, np.full(m, hz)])])
    convex = all(s >= 0 for s in hull_seg[:m]) and m == E
    info = dict(kind="prism", polygon=bnd, z=(zb, zt), num_edges=E, convex=convex,
                hull_xy=hxy)
    if not convex:
        # cut planes: every polygon edge, then the diagonals of a constrained triangulation
        sl = bnd.seg_start - c0[:2]
        el = bnd.seg_end - c0[:2]
        for e in range(E):
            nrm, off = line_plane(sl[e], el[e])
            normals.append(nrm)
            offsets.append(off)
        tri = shapely.get_parts(shapely.constrained_delaunay_triangles(bnd.polygon))
        vid = {tuple(p): k for k, p in enumerate(bnd.seg_start)}
        edge_of = {}
        for e in range(E):
            a, b = vid[tuple(bnd.seg_start[e])], vid[tuple(bnd.seg_end[e])]
            edge_of[(min(a, b), max(a, b))] = e
        diag = {}
        tri_planes, tri_signs, tri_vid = [], [], []
        pl_xy = bnd.seg_start
        for t in tri:
            xy = np.asarray(t.exterior.coords)[:-1]
            try:
                ids = [vid[tuple(p)] for p in xy]
            except KeyError:
                raise InternalError("the triangulation of the polygon added a "
                                             "vertex") from None
            r = pl_xy[ids] - c0[:2]
            if (r[1, 0] - r[0, 0]) * (r[2, 1] - r[0, 1]) - \
                    (r[1, 1] - r[0, 1]) * (r[2, 0] - r[0, 0]) < 0:
                ids = ids[::-1]
            planes, signs = [], []
            for k in range(3):
                a, b = ids[k], ids[(k + 1) % 3]
                key = (min(a, b), max(a, b))
                if key in edge_of:
                    p = nh + edge_of[key]
                else:
                    if key not in diag:
                        diag[key] = len(normals)
                        nrm, off = line_plane(pl_xy[key[0]] - c0[:2], pl_xy[key[1]] - c0[:2])
                        normals.append(nrm)
                        offsets.append(off)
                    p = diag[key]
                # outward of the triangle (counter-clockwise): to the right of a -> b
                nrm_ab, _ = line_plane(pl_xy[a], pl_xy[b])
                planes.append(p)
                signs.append(1.0 if nrm_ab @ np.asarray(normals[p]) > 0 else -1.0)
            tri_planes.append(planes)
            tri_signs.append(signs)
            tri_vid.append(ids)
        info.update(triangles=tri, tri_planes=np.asarray(tri_planes, np.int64),
                    tri_signs=np.asarray(tri_signs, np.float64),
                    first_diag=nh + E, pockets=shapely.get_parts(
                        shapely.difference(hull, bnd.polygon)))
    nrm = np.asarray(normals, np.float64)
    off = np.asarray(offsets, np.float64)
    d = _Domain(normals=nrm, offsets=off, num_hull=nh, centre=c0, L=L,
                volume=float(bnd.polygon.area) * (zt - zb),
                hull_seg=np.asarray(hull_seg, np.int64), prism=info)
    d.init = _start_polyhedron(nrm[:nh], off[:nh], verts, 1e-9 * L)
    return d


def _as_domain(boundary) -> _Domain:
    if _is_prism(boundary):
        return _prism_domain(boundary)
    return _convex_domain(boundary)


def _check_sites(dom: _Domain, xyz, pts, tol):
    if dom.prism["kind"] == "convex":
        sd = (pts @ dom.normals[:dom.num_hull].T - dom.offsets[:dom.num_hull]).max(axis=1)
        bad = np.flatnonzero(~(sd <= tol))
        dist = sd
    else:
        import shapely

        hz = 0.5 * (dom.prism["z"][1] - dom.prism["z"][0])
        poly = dom.prism["polygon"].polygon
        dz = np.abs(pts[:, 2]) - hz
        inside = shapely.intersects_xy(poly, xyz[:, 0], xyz[:, 1])
        dxy = np.zeros(len(xyz))
        out = np.flatnonzero(~inside)
        if out.size:
            dxy[out] = shapely.distance(poly, shapely.points(xyz[out, :2]))
        dist = np.maximum(dz, dxy)
        bad = np.flatnonzero(~(dist <= tol))
    if bad.size:
        k = int(bad[np.argmax(dist[bad])])
        raise InvalidGeometryError(
            f"{bad.size} site(s) lie outside the domain; site {k} at "
            f"{tuple(float(v) for v in xyz[k])} is {float(dist[k]):.6g} outside")


# --------------------------------------------------------------------------- clipping
#: sites per bucket of the neighbour grid
_PER_BUCKET = 3.0
#: non-convex prisms: a cell with more candidate neighbours at once is rebuilt from pieces
_MAX_CANDIDATES = 512
#: output records reserved per cell (vertices, faces, face entries; random sites average
#: about 27, 15.5, 81): items that do not fit are redone in a second round
_RESERVE = (32, 18, 96)


@dataclass
class Buckets:
    start: NDArray[np.int64]
    ids: NDArray[np.int64]
    grid: NDArray[np.float64]     # x0, y0, z0, h
    dims: NDArray[np.int64]


def _buckets(pts) -> Buckets:
    """A grid of cubic buckets over the sites (about ``_PER_BUCKET`` sites each)."""
    from . import _kernels_clip3d as K

    n = len(pts)
    lo = pts.min(axis=0)
    ext = pts.max(axis=0) - lo
    big = float(ext.max())
    if big <= 0:
        big = 1.0
    eff = np.maximum(ext, 1e-3 * big)
    h = float(np.prod(eff) * _PER_BUCKET / n) ** (1.0 / 3.0)
    while True:
        dims = np.maximum(np.ceil(ext / h).astype(np.int64), 1)
        if np.prod(dims.astype(np.float64)) <= 4.0 * n + 64:
            break
        h *= 1.25
    start, ids = K.bucket_sites(*(np.ascontiguousarray(pts[:, k]) for k in range(3)),
                                float(lo[0]), float(lo[1]), float(lo[2]), h,
                                int(dims[0]), int(dims[1]), int(dims[2]))
    return Buckets(start, ids, np.array([lo[0], lo[1], lo[2], h]), dims)


def _clip_all(dom, pts, n, bk: Buckets, item_site, item_pptr, item_planes, item_sign, eps,
              max_candidates=0):
    """Clip every item, certified by the security radius; returns the records (as
    :func:`_concat`) of all items and the items left unfinished because they had more
    than ``max_candidates`` (if > 0) candidate neighbours at once (their records are
    the cell clipped so far)."""
    import numba

    from . import _kernels_clip3d as K

    init_vx, init_vg, init_fl, init_fptr, init_fv = dom.init
    init_vg = init_vg + n
    init_fl = init_fl + n
    maxv, maxf = 256 + 2 * len(init_vx), 128 + len(init_fl)
    hcap = max_candidates if max_candidates > 0 else 16 * maxv
    big = K.STATUS_BIG if max_candidates > 0 else K.STATUS_OVERFLOW
    big_items = []
    px, py, pz = (np.ascontiguousarray(pts[:, k]) for k in range(3))
    pn = np.ascontiguousarray(dom.normals)
    po = np.ascontiguousarray(dom.offsets)
    per = np.array(_RESERVE, np.int64)
    chunks = []
    todo = np.arange(item_site.size)
    scale = 1
    while todo.size:
        m = todo.size
        sites = np.ascontiguousarray(item_site[todo])
        cnt = np.diff(item_pptr)[todo]
        pptr = _ptr(cnt)
        if item_planes.size:
            rows = np.repeat(item_pptr[todo] - pptr[:-1], cnt) + np.arange(pptr[-1])
            planes, signs = item_planes[rows], item_sign[rows]
        else:
            planes, signs = item_planes, item_sign
        nparts = int(max(1, min(8 * numba.get_num_threads(), m // 512)))
        bounds = np.linspace(0, m, nparts + 1).astype(np.int64)
        size = np.diff(bounds)
        vb, fb, eb = (_ptr(per[c] * size + 64) for c in range(3))
        out_vx = np.empty((vb[-1], 3))
        # generator labels, face sizes and vertex numbers fit 32 bits (memory)
        small = max(eb[-1], n + len(dom.normals)) < 2 ** 31
        itype = np.int32 if small else np.int64
        out_vg = np.empty((vb[-1], 3), itype)
        out_fl = np.empty(fb[-1], np.int64)
        out_flen = np.empty(fb[-1], itype)
        out_fv = np.empty(eb[-1], itype)
        item_nv = np.zeros(m, np.int64)
        item_nf = np.zeros(m, np.int64)
        status = np.full(m, K.STATUS_OVERFLOW, np.int64)
        used = np.zeros((nparts, 3), np.int64)
        stop = np.zeros(nparts, np.int64)
        K.clip_parts(bounds[:-1], bounds[1:], (sites, pptr, planes, signs), (px, py, pz),
                     (bk.start, bk.ids, bk.grid, bk.dims), (pn, po),
                     (init_vx, init_vg, init_fl, init_fptr, init_fv),
                     (n, eps * scale, maxv, maxf, hcap, big), (vb, fb, eb),
                     (out_vx, out_vg, out_fl, out_flen, out_fv, item_nv, item_nf, status,
                      used), stop)
        cv, cf, ce = K.compact_parts(vb, fb, eb, used, out_vx, out_vg, out_fl, out_flen,
                                     out_fv)
        fv = out_fv[:ce]
        K.globalize(item_nv, item_nf, out_flen, fv, 0)
        chunks.append(dict(vx=out_vx[:cv], vg=out_vg[:cv], fl=out_fl[:cf], flen=out_flen[:cf],
                           fv=fv, nv=item_nv, nf=item_nf, items=todo))
        left = np.zeros(m, bool)
        for p in range(nparts):
            left[stop[p]:bounds[p + 1]] = True
        ovf = ~left & (status == K.STATUS_OVERFLOW)
        big_items.append(todo[~left & (status == K.STATUS_BIG)])
        deg = ~left & (status == K.STATUS_DEGENERATE)
        if left.any():
            per *= 2
        if ovf.any():
            if maxv > 1 << 20:
                raise InternalError(f"the cell of site {int(sites[ovf][0])} is too "
                                             "complex")
            maxv, maxf, hcap = 2 * maxv, 2 * maxf, 2 * hcap
        if deg.any():
            if scale > 64:
                raise InternalError(f"the clipping of cell {int(sites[deg][0])} failed "
                                             "(degenerate configuration)")
            scale *= 4  # a slightly larger clipping tolerance settles round-off cycles
        todo = todo[left | ovf | deg]
    return _concat(chunks), np.sort(np.concatenate(big_items))


def _concat(chunks):
    """Merge the kernel outputs: vertex records (coords, generators, item) and face
    records (item, label, CSR of vertex record indices)."""
    if len(chunks) == 1:
        c = chunks[0]
        it = c["items"]
        return (c["vx"], c["vg"], np.repeat(it, c["nv"]), c["fl"], np.repeat(it, c["nf"]),
                c["flen"], c["fv"])
    vx, vg, vitem, fl, fitem, fcnt, fv = [], [], [], [], [], [], []
    vbase = 0
    for c in chunks:
        vx.append(c["vx"])
        vg.append(c["vg"])
        vitem.append(np.repeat(c["items"], c["nv"]))
        fl.append(c["fl"])
        fitem.append(np.repeat(c["items"], c["nf"]))
        fcnt.append(c["flen"])
        fv.append(c["fv"].astype(np.int64) + vbase)
        vbase += c["vx"].shape[0]
    cat = np.concatenate
    return (cat(vx), cat(vg), cat(vitem), cat(fl), cat(fitem), cat(fcnt), cat(fv))


# --------------------------------------------------------------------------- faces
def _ptr(counts):
    return np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)


def _merge_cycles(cycles):
    """Union of coplanar polygons (node cycles, same orientation) by cancelling the
    edges they share; returns the resulting cycles."""
    edges = {}
    for cyc in cycles:
        for a, b in zip(cyc, cyc[1:] + cyc[:1]):
            if (b, a) in edges:
                edges[(b, a)] -= 1
                if not edges[(b, a)]:
                    del edges[(b, a)]
            else:
                edges[(a, b)] = edges.get((a, b), 0) + 1
    nxt = {}
    for (a, b) in edges:
        if a in nxt:
            raise InternalError("merged face pinches at a node")
        nxt[a] = b
    out = []
    while nxt:
        a = min(nxt)
        cyc = [a]
        b = nxt.pop(a)
        while b != a:
            cyc.append(b)
            if b not in nxt:
                raise InternalError("merged face does not close")
            b = nxt.pop(b)
        out.append(cyc)
    return out


def _prism_candidates(dom, n, fitem_site, fl, vsite, vcoords):
    """Cells that must be rebuilt from pieces: those with a face on a hull lid (or on a
    hull plane that covers several polygon edges), and those overlapping a pocket."""
    import shapely

    from . import _kernels_clip3d as K

    cand = K.lid_sites(fl, fitem_site, n, dom.hull_seg[:dom.num_hull])
    pockets = dom.prism["pockets"]
    if len(pockets):
        # only cells whose xy bounding box meets a pocket's
        box = K.site_boxes(vsite, vcoords, n)
        pb = shapely.bounds(pockets) - np.tile(dom.centre[:2], 2)
        near = np.zeros(n, bool)
        for x0, y0, x1, y1 in pb:
            near |= (box[:, 0] <= x1) & (box[:, 2] >= x0) & (box[:, 1] <= y1) & \
                (box[:, 3] >= y0)
        sel = np.flatnonzero(near[vsite])
        vsite, vcoords = vsite[sel], vcoords[sel]
    if len(pockets) and vsite.size:
        o = np.argsort(vsite, kind="stable")
        xy = vcoords[o, :2] + dom.centre[:2]
        mp = shapely.multipoints(xy, indices=np.unique(vsite[o], return_inverse=True)[1])
        hulls = shapely.convex_hull(mp)
        cells = np.unique(vsite)
        tree = shapely.STRtree(pockets)
        q = tree.query(hulls, predicate="intersects")
        if q.size:
            inter = shapely.area(shapely.intersection(hulls[q[0]], pockets[q[1]]))
            tol = (1e-10 * dom.L) ** 2
            cand[cells[np.unique(q[0][inter > tol])]] = True
    return np.flatnonzero(cand)


def _piece_items(dom, cand, vsite, vcoords):
    """(site, triangle) items of the candidate cells: the triangles meeting the cell."""
    import shapely

    is_cand = np.zeros(int(vsite.max(initial=cand.max(initial=0))) + 1, bool)
    is_cand[cand] = True
    sel = np.flatnonzero(is_cand[vsite])
    sel = sel[np.argsort(vsite[sel], kind="stable")]
    xy = vcoords[sel, :2] + dom.centre[:2]
    mp = shapely.multipoints(xy, indices=np.searchsorted(cand, vsite[sel]))
    hulls = shapely.convex_hull(mp)
    tri = dom.prism["triangles"]
    tree = shapely.STRtree(tri)
    q = tree.query(hulls, predicate="intersects")
    order = np.lexsort((q[1], q[0]))
    ci, ti = q[0][order], q[1][order]
    return cand[ci], ti


# --------------------------------------------------------------------------- builder
def clipped_pebi_3d(sites: ArrayLike, boundary, *, duplicate_tol: float = 1e-9,
                    snap_tol: float = 1e-11) -> Grid:
    """Voronoi (PEBI) grid of ``sites`` clipped to a convex polyhedron or a prism.

    Each cell is clipped directly from the domain's convex hull by the bisectors of its
    nearest sites in a compiled kernel, certified by a security radius (no global
    Delaunay, no mirror sites).

    Parameters
    ----------
    sites : (n, 3) array_like of float [m]
        Generating points inside the domain (on its boundary is allowed), in any
        coordinates: map coordinates need no rescaling.
    boundary : see below
        One of

        * ``(k, 3)`` array_like of float [m]: the vertices of a convex polyhedron (any
          order; points on faces or edges allowed);
        * ``(normals, offsets)``, a tuple of a ``(m, 3)`` and a ``(m,)`` array_like: the
          convex polyhedron ``normals[j] . x <= offsets[j]`` for every ``j``;
        * ``(polygon, z_bottom, z_top)``: a prism, the simple polygon ``polygon`` ((k, 2)
          array_like or a shapely Polygon without holes; convex or not, either
          orientation, closed or open ring) extruded from ``z_bottom`` to ``z_top`` [m].
    duplicate_tol : float, default 1e-9
        Sites closer than ``duplicate_tol · L`` (``L`` the diagonal of the domain's
        bounding box) are merged: the one listed first is kept, the others generate no
        cell (:attr:`Grid.site_index`).
    snap_tol : float, default 1e-11
        Vertices closer than ``snap_tol · L`` (cospherical sites such as a lattice, a
        boundary plane through a Voronoi vertex) are one node; faces that shrink to
        nothing are removed, so a cubic lattice gives cubes with six faces.

    Returns
    -------
    Grid
        One cell per kept site, in the order of the input (``kind="clippedPebi3D"``),
        except that a cell which a non-convex prism cuts apart becomes one cell per piece,
        all with the same site (``Grid.site_index`` repeats; ``G.info["num_split_cells"]``).
        Faces are planar polygons, nodes counter-clockwise about the normal, which points
        from ``neighbors[:, 0]`` to ``neighbors[:, 1]`` (out of the domain on boundary
        faces).  ``boundary_segment`` of a boundary face:

        * convex polyhedron: the boundary plane (numbering of
          :mod:`pebigrid.geometry.polyhedra`; ``G.info["boundary_planes"]`` lists rows
          ``[nx, ny, nz, offset]``);
        * prism: the polygon edge ``b`` of a side wall (edge ``b`` runs from the ``b``-th
          polygon vertex given to the next, as in :func:`clipped_pebi_2d`), ``num_edges``
          for the bottom (``z = z_bottom``) and ``num_edges + 1`` for the top.

    Raises
    ------
    InvalidGeometryError
        NaN or malformed sites or boundary, a site outside the domain, a degenerate or
        non-convex polyhedron, ``z_top <= z_bottom``, a self-intersecting polygon, a
        tolerance out of range.

    Notes
    -----
    A cell of a non-convex prism that holds a reflex vertical edge is not convex (VTK's
    ``vtkCellValidator`` calls it "Nonconvex"; volumes from the divergence theorem, ours
    and VTK's ``ComputeVolume``, are right).  For a prism grid whose cells are all convex
    take the 2.5D route: :func:`clipped_pebi_2d` with ``convex_corners=True`` and
    :func:`pebigrid.make_layered_grid`.

    See Also
    --------
    mirrored_pebi_3d : the same grid of a convex polyhedron, by mirror sites and Qhull.
    clipped_pebi_2d : the 2D builder (the same vertex naming and split cells).
    MRST has no direct clipped 3D builder (``mirroredPebi3D`` only, convex domains).

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> cube = [[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)]
    >>> G = clipped_pebi_3d(rng.random((30, 3)), cube)
    >>> G.num_cells, bool(np.isclose(G.geometry.cell_volumes.sum(), 1.0))
    (30, True)
    >>> L_shape = [[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]]
    >>> s = rng.random((40, 3)) * [2, 2, 1]
    >>> s = s[(s[:, 0] < 1) | (s[:, 1] < 1)]
    >>> G = clipped_pebi_3d(s, (L_shape, 0.0, 1.0))
    >>> bool(np.isclose(G.geometry.cell_volumes.sum(), 3.0))
    True
    """
    from .._threads import serial_below

    with serial_below(len(sites) if hasattr(sites, "__len__") else 0):
        return _clipped_pebi_3d(sites, boundary, duplicate_tol, snap_tol)


def _check_tol(name, val):
    try:
        val = float(val)
    except (TypeError, ValueError):
        raise OptionError(f"{name} must be a number, got {val!r}") from None
    if not (np.isfinite(val) and 0 <= val < 1e-3):
        raise OptionError(f"{name} must lie in [0, 1e-3), got {val!r}")
    return val


def _number_cells(f_cell, item_site, kept, num_items):
    """Cell ids compact and ordered by the user's site, then by first item (the pieces of
    a split cell): the faces' new cell ids and every cell's site."""
    used_cells = np.unique(f_cell)
    cell_site = item_site[used_cells]
    order = np.lexsort((used_cells, kept[cell_site]))
    cell_new = np.full(num_items, -1, np.int64)
    cell_new[used_cells[order]] = np.arange(used_cells.size)
    return cell_new[f_cell], cell_site[order]


def _boundary_segments(dom, face_rec, face_b, f_label, f_src, fitem, item_tri, n):
    """The boundary segment of every face: the hull plane's segment, or for prisms the
    polygon edge (its triangle tells where a hull plane covers several edges, or none),
    the bottom ``E`` and top ``E + 1``; -1 for interior faces."""
    bseg = np.full(face_rec.size, -1, np.int64)
    bf = np.flatnonzero(face_b < 0)
    bnd = face_rec[bf]
    blab = f_label[bnd] - n
    nh = dom.num_hull
    if dom.prism["kind"] == "convex":
        bseg[bf] = dom.hull_seg[blab]
        return bseg
    E = dom.prism["num_edges"]
    seg = np.where(blab < nh, dom.hull_seg[np.minimum(blab, nh - 1)], blab - nh)
    fix = np.flatnonzero((blab < nh) & (seg < 0))
    for k in fix:
        src = bnd[k] if f_src is None else f_src[bnd[k]]
        t = item_tri[fitem[src]]
        seg[k] = _edge_on_hull_line(dom, t, int(blab[k]))
    if np.any(seg >= E + 2) or np.any(seg < 0):
        raise InternalError("a boundary face lies on no polygon edge")
    bseg[bf] = seg
    return bseg


def _clipped_pebi_3d(sites, boundary, duplicate_tol, snap_tol):
    from . import _kernels_clip3d as K
    from .mirrored_3d import _merge_duplicates

    duplicate_tol = _check_tol("duplicate_tol", duplicate_tol)
    snap_tol = _check_tol("snap_tol", snap_tol)
    dom = _as_domain(boundary)
    xyz = as_points(sites, dim=3)
    if xyz.shape[0] == 0:
        raise InvalidGeometryError("no sites given")
    L = dom.L
    ulp = 64.0 * np.finfo(float).eps * float(np.abs(dom.centre).max() + L)
    r_snap = max(snap_tol * L, ulp)
    eps = max(_EPS * L, 0.01 * r_snap) if snap_tol > 0 else _EPS * L
    eps = min(eps, 0.01 * r_snap) if r_snap > 0 else eps
    pts_all = xyz - dom.centre
    _check_sites(dom, xyz, pts_all, max(duplicate_tol * L, r_snap))
    kept = _merge_duplicates(pts_all, duplicate_tol * L)
    # work in Morton order (memory locality of the neighbour search and the kernel); cells go
    # back to the order of the input at the end
    kept = kept[_morton_order(pts_all[kept], L)]
    pts = np.ascontiguousarray(pts_all[kept])
    n = len(pts)
    bk = _buckets(pts)
    # 1. every cell clipped to the hull
    items = np.arange(n, dtype=np.int64)
    no_ptr = np.zeros(n + 1, np.int64)
    no_pl = np.zeros(0, np.int64)
    no_sg = np.zeros(0, np.float64)
    nonconvex = dom.prism["kind"] == "prism" and not dom.prism["convex"]
    # non-convex prisms: cells with too many candidates at once reach far into a pocket
    # of the hull; they are rebuilt from pieces below (whatever they are)
    (vx, vg, vitem, fl, fitem, fcnt, fv), big = _clip_all(
        dom, pts, n, bk, items, no_ptr, no_pl, no_sg, eps,
        max_candidates=_MAX_CANDIDATES if nonconvex else 0)
    item_site = items
    item_tri = np.full(n, -1, np.int64)
    num_pieces = 0
    # 2. non-convex prisms: rebuild cells near pockets from pieces
    if nonconvex:
        cand = np.union1d(_prism_candidates(dom, n, item_site[fitem], fl, item_site[vitem], vx),
                          big)
        if cand.size:
            psite, ptri = _piece_items(dom, cand, item_site[vitem], vx)
            tp = dom.prism["tri_planes"][ptri].ravel()
            ts = dom.prism["tri_signs"][ptri].ravel()
            pptr = np.arange(psite.size + 1, dtype=np.int64) * 3
            (pvx, pvg, pvitem, pfl, pfitem, pfcnt, pfv), _ = _clip_all(
                dom, pts, n, bk, psite.astype(np.int64), pptr, tp, ts, eps)
            # drop the candidates' whole cells, append the pieces as items n, n + 1, ...
            pvitem += n
            pfitem += n
            is_cand = np.zeros(n, bool)
            is_cand[cand] = True
            vx, vg, vitem, fl, fitem, fcnt, fv = K.merge_records(
                is_cand, vx, vg, vitem, fl, fitem, fcnt, fv, pvx, pvg, pvitem, pfl, pfitem,
                pfcnt, pfv)
            item_site = np.concatenate([items, psite])
            item_tri = np.concatenate([item_tri, ptri])
            num_pieces = psite.size
    # 3-5 (retried with a larger snapping radius when the two sides of a face differ:
    # near-degenerate vertices split above the radius, resolved differently by the
    # clipping of the two cells)
    # 3. name vertices, compute them once, merge the close ones
    vsite = item_site[vitem]
    uid, first, keys = K.name_vertices(vg, vsite, n)
    coords, ok = K.vertex_coords(keys, pts, dom.normals, dom.offsets, n,
                                 np.ascontiguousarray(vx[first]), _CERT * r_snap)
    del vx, vg, vsite, first, keys, ok
    r_snap0 = r_snap
    for attempt in range(_SNAP_RETRIES + 1):
        r_snap = r_snap0 * _SNAP_GROWTH ** attempt
        pa, pb = K.close_pairs(coords, r_snap)
        if pa.size:
            rep = lowest_in_component(len(coords), pa, pb)
            node = rep[uid[fv]]
            del rep
        else:
            node = uid[fv].astype(np.int64)  # as rep[...]: one compiled signature
        del pa, pb
        cnt, fnode = K.clean_faces(fcnt.astype(np.int64), node)  # one signature
        del node
        good = cnt >= 3
        # 4. cells: items, or pieces joined across diagonals
        num_items = item_site.size
        item_cell = np.arange(num_items)
        if num_pieces:
            fsite = item_site[fitem]
            first_diag = n + dom.prism["first_diag"]
            is_diag = fl >= first_diag
            d = np.flatnonzero(is_diag & good)
            key = fsite[d] * np.int64(fl.max() + 1) + fl[d]
            order = np.argsort(key, kind="stable")
            ks = key[order]
            same = np.flatnonzero(ks[1:] == ks[:-1])
            a, b = fitem[d[order[same]]], fitem[d[order[same + 1]]]
            comp = lowest_in_component(num_items, a, b)
            # drop items that produced nothing
            has = np.bincount(fitem[good], minlength=num_items) > 0
            comp = np.where(has, comp, -1)
            item_cell = comp
            good &= ~is_diag
        # faces: item -> cell; one record per (cell, label) unless merged pieces need union
        cptr_nodes = _ptr(cnt)
        fcell = item_cell[fitem]
        good &= fcell >= 0
        recs_cell, recs_label, recs_cnt, recs_nodes = [], [], [], []
        if num_pieces:
            piece_face = good & (fitem >= n)
            idx = np.flatnonzero(piece_face)
            groups = {}
            for f in idx:
                groups.setdefault((int(fcell[f]), int(fl[f])), []).append(f)
            # boundary labels of pieces on hull planes that are not exactly one polygon edge
            relabel = {}
            for (c, lab), fs in groups.items():
                cycles = [fnode[cptr_nodes[f]:cptr_nodes[f + 1]].tolist() for f in fs]
                merged = cycles if len(cycles) == 1 else _merge_cycles(cycles)
                for cyc in merged:
                    recs_cell.append(c)
                    recs_label.append(lab)
                    recs_cnt.append(len(cyc))
                    recs_nodes.extend(cyc)
                    relabel[len(recs_cell) - 1] = fs[0]
            good &= ~piece_face
        if not num_pieces and good.all():
            f_cell, f_label, f_cnt, f_nodes = fcell, fl, cnt, fnode
            f_src = None
        else:
            g = np.flatnonzero(good)
            rows = np.repeat(good, cnt)
            f_cell = np.concatenate([fcell[g], np.asarray(recs_cell, np.int64)])
            f_label = np.concatenate([fl[g], np.asarray(recs_label, np.int64)])
            f_cnt = np.concatenate([cnt[g], np.asarray(recs_cnt, np.int64)])
            f_nodes = np.concatenate([fnode[rows], np.asarray(recs_nodes, np.int64)])
            f_src = np.concatenate([g, np.asarray([relabel[k] for k in range(len(recs_cell))]
                                                  if num_pieces else [], np.int64)])
            del rows
        del fcell, cnt, fnode
        f_cell, cell_site = _number_cells(f_cell, item_site, kept, num_items)
        num_cells = cell_site.size
        if num_pieces:
            f_cnt, f_nodes = _remove_edge_nodes(f_cell, f_cnt, f_nodes, len(coords))
            ok = f_cnt >= 3
            if not ok.all():
                rowk = np.repeat(ok, f_cnt)
                f_cell, f_label, f_cnt, f_src = f_cell[ok], f_label[ok], f_cnt[ok], f_src[ok]
                f_nodes = f_nodes[rowk]
        # 5. match interior faces, number the faces cell by cell
        f_site = cell_site[f_cell]
        err, face_rec, face_a, face_b, cf_ptr, cf_idx = K.match_faces(
            f_cell, f_site, f_label, f_cnt, f_nodes, n, num_cells)
        if err >= 0:
            bad_pair = (int(kept[f_site[err]]), int(kept[f_label[err]]))
            bad_code = int(face_rec[0])
            continue
        break
    else:
        what = "has no partner in the other cell" if bad_code == 1 else \
            "differs between its two cells"
        raise NearDegenerateSitesError(
            f"near-degenerate sites: the face between sites {bad_pair[0]} and {bad_pair[1]} "
            f"{what} even with the vertex snapping radius raised to {r_snap:.3g} "
            "(cospherical sites perturbed by more than round-off); use mirrored_pebi_3d "
            "(convex domains), a larger snap_tol, or move the sites apart")
    del uid, fv, fcnt
    bseg = _boundary_segments(dom, face_rec, face_b, f_label, f_src, fitem, item_tri, n)
    fptr_out, fn, node_old = K.gather_faces(face_rec, f_cnt, f_nodes, len(coords))
    nodes = coords[node_old] + dom.centre
    neighbors = np.column_stack([face_a, face_b])
    cf = Csr(cf_ptr, cf_idx)
    site_index = kept[cell_site]
    sites_user = xyz[site_index]
    cnt_site = np.bincount(cell_site, minlength=n)
    info = dict(duplicate_tol=duplicate_tol, snap_tol=snap_tol, length_scale=L,
                num_sites_input=len(xyz), num_duplicate_sites=int(len(xyz) - n),
                domain_volume=dom.volume, num_pieces=int(num_pieces),
                num_split_cells=int(cnt_site[cnt_site > 1].sum()),
                num_passes=0)
    if dom.prism["kind"] == "convex":
        info["boundary_planes"] = dom.prism["planes"]
    else:
        info["num_polygon_edges"] = dom.prism["num_edges"]
    read_only(nodes, neighbors, bseg, sites_user, site_index, fptr_out, fn)
    return Grid(nodes=nodes, face_nodes=Csr(fptr_out, fn), cell_faces=cf,
                neighbors=neighbors, sites=sites_user, boundary_segment=bseg,
                site_index=site_index, kind="clippedPebi3D", _info=info)


def _morton_order(pts, L):
    """Permutation sorting points along a Morton (Z-order) curve, 10 bits per axis."""
    if len(pts) < 2:
        return np.arange(len(pts))
    lo = pts.min(axis=0)
    q = np.clip(((pts - lo) / L * 1023.0).astype(np.int64), 0, 1023)
    key = np.zeros(len(pts), np.int64)
    for bit in range(10):
        for ax in range(3):
            key |= ((q[:, ax] >> bit) & 1) << (3 * bit + ax)
    return np.argsort(key, kind="stable")


def _edge_on_hull_line(dom, t, h):
    """Polygon edge of triangle ``t`` that lies on the line of hull plane ``h``."""
    if t < 0:
        return -1
    nh = dom.num_hull
    for p in dom.prism["tri_planes"][t]:
        if nh <= p < dom.prism["first_diag"]:
            e = p - nh
            if abs(dom.normals[p] @ dom.normals[h]) > 1 - 1e-9 and \
                    abs(dom.offsets[p] * np.sign(dom.normals[p] @ dom.normals[h])
                        - dom.offsets[h]) <= 1e-9 * dom.L:
                return int(e)
    return -1


def _remove_edge_nodes(f_cell, f_cnt, f_nodes, num_nodes):
    """Remove the nodes that lie on at most two faces of every cell they belong to (left
    in the middle of an edge when pieces were joined)."""
    from . import _kernels_clip3d as K

    return K.remove_edge_nodes(f_cell, f_cnt, f_nodes, num_nodes, int(f_cell.max(initial=-1)) + 1)
