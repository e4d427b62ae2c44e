"""How closely a grid follows its constraints: faces along face constraints (faults,
fractures) and cell centroids along cell constraints (wells).  Measurements return
dataclasses; :func:`pebigrid.testing.assert_face_conformity` asserts on them."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NoReturn

import numpy as np
import shapely
from numpy.typing import NDArray

from .._deprecation import renamed
from ..errors import InvalidGridError
from ..geometry.polylines import as_polylines, split_lines
from ..grid.cells import gather_rows
from ..grid.core import Grid, bbox_diameter

__all__ = ["FaceConformity", "WellCellOffsets", "face_conformity_2d", "well_cell_offsets"]

_SHOW = 5


def _fail(check: str, detail: str) -> NoReturn:
    raise InvalidGridError(f"{check}: {detail}")



def _face_node_pairs(G: Grid) -> NDArray[np.int64]:
    counts = G.face_nodes.counts
    if np.any(counts != 2):
        f = int(np.flatnonzero(counts != 2)[0])
        _fail("face nodes", f"2D faces need exactly 2 nodes; face {f} has {counts[f]}")
    return G.face_nodes.indices.reshape(-1, 2)


@dataclass(frozen=True, eq=False)
class FaceConformity:
    """How well the faces of a 2D grid trace its face constraints.

    Every array has one entry per face constraint, in the user's numbering; lengths are in
    the grid's units.

    Attributes
    ----------
    length : (n,) ndarray of float [m]
        Length of each constraint inside the domain (all of it without a boundary).
    covered : (n,) ndarray of float [m]
        Length of the constraint (inside the domain) covered by the projections of the
        faces labelled with it that lie on it.
    fraction : (n,) ndarray of float
        ``covered / length``; 1 for a constraint with no length inside the domain.
    max_offset : (n,) ndarray of float
        Largest distance of a labelled face's node from the constraint, relative to the
        bounding-box diagonal of the grid (0 where no face is labelled).
    num_faces : (n,) ndarray of int
        Number of faces labelled with each constraint.
    num_off : (n,) ndarray of int
        Labelled faces that do not lie on their constraint (a node farther than ``tol``).
    off_faces : list of (k,) ndarray of int
        Those faces, farthest first.
    uncovered : list of (m, 2) ndarray of float [m]
        Stretches of each constraint inside the domain that no labelled face covers, as
        arc-length intervals from the constraint's first vertex.
    uncovered_points : list of (m, 2) ndarray of float [m]
        The midpoint of each uncovered stretch.
    bad_labels : (k,) ndarray of int
        Faces whose ``face_constraint`` is neither -1 nor the index of a given constraint.
    diameter : float [m]
        Bounding-box diagonal of the grid's nodes.
    tol : float [m]
        The absolute distance within which a node lies on a constraint.
    """

    length: NDArray[np.float64]
    covered: NDArray[np.float64]
    fraction: NDArray[np.float64]
    max_offset: NDArray[np.float64]
    num_faces: NDArray[np.int64]
    num_off: NDArray[np.int64]
    off_faces: list
    uncovered: list
    uncovered_points: list
    bad_labels: NDArray[np.int64]
    diameter: float
    tol: float


def _interval_union(lo: NDArray, hi: NDArray) -> NDArray[np.float64]:
    """Disjoint sorted intervals covering the union of ``[lo[k], hi[k]]``, ``(m, 2)``."""
    if lo.size == 0:
        return np.zeros((0, 2))
    o = np.argsort(lo, kind="stable")
    lo, hi = lo[o], hi[o]
    reach = np.maximum.accumulate(hi)
    head = np.r_[True, lo[1:] > reach[:-1]]
    starts = np.flatnonzero(head)
    return np.column_stack([lo[starts], np.maximum.reduceat(hi, starts)])


def _interval_overlap(a: NDArray, b: NDArray) -> NDArray[np.float64]:
    """Pairwise intersections of two sets of intervals (positive length only), ``(m, 2)``."""
    lo = np.maximum(a[:, None, 0], b[None, :, 0]).ravel()
    hi = np.minimum(a[:, None, 1], b[None, :, 1]).ravel()
    keep = hi > lo
    out = np.column_stack([lo[keep], hi[keep]])
    return out[np.argsort(out[:, 0], kind="stable")]


def _unwrap(iv: NDArray, total: float) -> NDArray[np.float64]:
    """Intervals of a closed line that run across its closing vertex (end < start), split
    in two."""
    wrap = iv[:, 1] < iv[:, 0]
    if not wrap.any():
        return iv
    return np.vstack([iv[~wrap], np.column_stack([iv[wrap, 0], np.full(wrap.sum(), total)]),
                      np.column_stack([np.zeros(wrap.sum()), iv[wrap, 1]])])


@renamed(G="grid")
def face_conformity_2d(grid: Grid, face_constraints, *, boundary=None,
                       tol: float = 1e-9) -> FaceConformity:
    """Measure how completely and how closely the faces of a 2D grid trace its faults.

    A face *lies on* constraint ``c`` when both its nodes are within ``tol`` (relative to
    the bounding-box diagonal of the grid) of the polyline ``c``.  The faces labelled
    ``grid.face_constraint == c`` that lie on it cover the arc-length interval between the
    projections of their two nodes onto ``c``; the covered length is the exact measure of
    the union of those intervals within the part of ``c`` inside the domain.

    Parameters
    ----------
    grid : Grid
        A 2D grid with ``face_constraint`` labels (indices into ``face_constraints``).
    face_constraints : sequence of (k, 2) array_like of float [m]
        The face constraints as given to the builder, or as traced
        (``G.info["joined_face_constraints"]``), where a constraint may be a list of
        polylines (split where a stretch of it merged into another one; arc lengths then
        run through its parts in order) or an empty list (all of it merged).
    boundary : (k, 2) array_like of float [m] or shapely.Polygon, optional
        The domain: constraints are clipped to it first (with
        :func:`~pebigrid.geometry.polylines.split_at_intersections_2d`), so the parts
        outside, and parts running along the boundary, need no faces.  Without it the
        whole of every constraint must be covered.
    tol : float, default 1e-9
        Distance, relative to the grid's bounding-box diagonal, within which a node lies on
        a constraint.

    Returns
    -------
    FaceConformity

    Raises
    ------
    InvalidGridError
        If ``grid`` is not 2D or a face does not have two nodes.
    InvalidGeometryError
        Malformed constraints or boundary.

    See Also
    --------
    assert_face_conformity : raise when a constraint is not traced.

    Examples
    --------
    >>> import dataclasses
    >>> from pebigrid.testing import example_grid_2d
    >>> grid = example_grid_2d(4, 3)              # unit squares on [0, 4] x [0, 3]
    >>> on_y1 = np.flatnonzero(np.all(grid.nodes[grid.face_nodes.indices.reshape(-1, 2), 1] == 1,
    ...                               axis=1))
    >>> labels = np.full(grid.num_faces, -1)
    >>> labels[on_y1[:3]] = 0                  # three of the four faces on y = 1
    >>> r = face_conformity_2d(dataclasses.replace(grid, face_constraint=labels),
    ...                        [[[0, 1], [4, 1]]])
    >>> r.fraction.tolist(), r.uncovered[0].tolist(), r.uncovered_points[0].tolist()
    ([0.75], [[3.0, 4.0]], [[3.5, 1.0]])
    """
    if grid.dim != 2:
        raise InvalidGridError(f"face_conformity_2d needs a 2D grid, got dim={grid.dim}")
    lines, parts_of = _parts(face_constraints)
    n = len(parts_of)
    diam = bbox_diameter(grid)
    atol = float(tol) * diam
    labels = grid.face_constraint
    bad_labels = np.flatnonzero((labels < -1) | (labels >= n))
    fn = _face_node_pairs(grid)
    part_length = np.array([float(np.sum(np.hypot(*np.diff(a, axis=0).T))) for a in lines])
    # a constraint's arc length runs through its parts in order
    start = np.r_[0.0, np.cumsum(part_length)]
    total = np.array([part_length[p].sum() for p in parts_of])
    if boundary is not None:
        split = split_lines(lines, (), boundary, None, require_inside=False)
        inside = [_interval_union(*np.vstack(
            [np.zeros((0, 2))] + [_unwrap(split.spans_of("face", k), part_length[k])
                                  + (start[k] - start[p[0]]) for k in p]).T)
                  if p else np.zeros((0, 2)) for p in parts_of]
    else:
        inside = [np.array([[0.0, t]]) if t > 0 else np.zeros((0, 2)) for t in total]
    length = np.array([float(np.sum(iv[:, 1] - iv[:, 0])) for iv in inside])

    covered = np.zeros(n)
    max_offset = np.zeros(n)
    num_faces = np.zeros(n, dtype=np.int64)
    num_off = np.zeros(n, dtype=np.int64)
    off_faces, uncovered, uncovered_points = [], [], []
    order = np.argsort(labels, kind="stable")
    bounds = np.searchsorted(labels[order], np.arange(n + 1))
    for c in range(n):
        faces = order[bounds[c]:bounds[c + 1]]
        if not parts_of[c]:
            num_faces[c] = num_off[c] = faces.size
            off_faces.append(faces)
            max_offset[c] = 1.0 if faces.size else 0.0
            uncovered.append(np.zeros((0, 2)))
            uncovered_points.append(np.zeros((0, 2)))
            continue
        own = [lines[k] for k in parts_of[c]]
        line = shapely.LineString(own[0]) if len(own) == 1 else \
            shapely.MultiLineString(own)
        a = shapely.points(grid.nodes[fn[faces, 0]])
        b = shapely.points(grid.nodes[fn[faces, 1]])
        dist = np.maximum(shapely.distance(line, a), shapely.distance(line, b))
        if len(own) > 1:   # a face bridging the gap between two parts is not on either
            mid = shapely.points(0.5 * (grid.nodes[fn[faces, 0]] + grid.nodes[fn[faces, 1]]))
            dist = np.maximum(dist, shapely.distance(line, mid))
        on = dist <= atol
        num_faces[c] = faces.size
        num_off[c] = int((~on).sum())
        worst = np.argsort(-dist[~on], kind="stable")
        off_faces.append(faces[~on][worst])
        max_offset[c] = float(dist.max()) / diam if faces.size and diam > 0 else 0.0
        sa = shapely.line_locate_point(line, a[on])
        sb = shapely.line_locate_point(line, b[on])
        iv = np.column_stack([np.minimum(sa, sb), np.maximum(sa, sb)])
        if len(own) == 1 and np.array_equal(own[0][0], own[0][-1]):
            # closed: the short way round
            wrap = iv[:, 1] - iv[:, 0] > 0.5 * total[c]
            iv[wrap] = iv[wrap][:, ::-1]
            iv = _unwrap(iv, total[c])
        union = _interval_union(iv[:, 0], iv[:, 1])
        got = _interval_overlap(union, inside[c])
        covered[c] = float(np.sum(got[:, 1] - got[:, 0]))
        gaps = np.column_stack([np.r_[-np.inf, union[:, 1]], np.r_[union[:, 0], np.inf]])
        miss = _interval_overlap(gaps, inside[c])
        uncovered.append(miss)
        mid = shapely.line_interpolate_point(line, miss.mean(axis=1)) if miss.size else []
        uncovered_points.append(shapely.get_coordinates(mid).reshape(-1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        fraction = np.where(length > 0, covered / length, 1.0)
    return FaceConformity(
        length=length, covered=covered, fraction=np.minimum(fraction, 1.0),
        max_offset=max_offset, num_faces=num_faces, num_off=num_off, off_faces=off_faces,
        uncovered=uncovered, uncovered_points=uncovered_points, bad_labels=bad_labels,
        diameter=diam, tol=atol)


def _parts(face_constraints):
    """The polylines of every constraint, flat, and per constraint the indices of its
    parts: an entry is one polyline, or (a constraint split by merging, see
    :func:`pebigrid.geometry.merge.merge_close_constraints_2d`) a list of polylines,
    possibly empty."""
    flat, parts_of = [], []
    for c, entry in enumerate(face_constraints):
        multi = isinstance(entry, (list, tuple)) and (
            len(entry) == 0 or all(np.ndim(e) == 2 for e in entry))
        own = list(entry) if multi else [entry]
        got = as_polylines(own, f"face_constraints[{c}]") if own else []
        parts_of.append(list(range(len(flat), len(flat) + len(got))))
        flat.extend(got)
    return flat, parts_of


@dataclass(frozen=True, eq=False)
class WellCellOffsets:
    """Distances of the centroids of well cells from their well paths.

    Attributes
    ----------
    cells : (m,) ndarray of int
        Every cell with ``G.cell_constraint >= 0``, sorted by well, then cell.
    well : (m,) ndarray of int
        Its cell constraint (well) index.
    offset : (m,) ndarray of float [m]
        Distance of its centroid from the well's polyline (or point).
    ratio : (m,) ndarray of float
        ``offset`` over the cell's size (square root of its area in 2D, cube root of its
        volume in 3D).
    num_cells : (n,) ndarray of int
        Cells of each well.
    median_offset, max_offset, median_ratio, max_ratio : (n,) ndarray of float
        Per well; NaN for a well without cells.
    """

    cells: NDArray[np.int64]
    well: NDArray[np.int64]
    offset: NDArray[np.float64]
    ratio: NDArray[np.float64]
    num_cells: NDArray[np.int64]
    median_offset: NDArray[np.float64]
    max_offset: NDArray[np.float64]
    median_ratio: NDArray[np.float64]
    max_ratio: NDArray[np.float64]


def _point_polyline_distance(p: NDArray, v: NDArray) -> NDArray[np.float64]:
    """Distance of each point ``p`` (m, d) to the polyline (or single point) ``v`` (k, d)."""
    if v.shape[0] == 1:
        return np.linalg.norm(p - v[0], axis=1)
    a, e = v[:-1], np.diff(v, axis=0)
    ee = np.einsum("ij,ij->i", e, e)
    out = np.empty(p.shape[0])
    step = max(1, 2_000_000 // a.shape[0])
    for k in range(0, p.shape[0], step):
        w = p[k:k + step, None, :] - a[None]
        t = np.clip(np.einsum("mij,ij->mi", w, e) / ee, 0.0, 1.0)
        out[k:k + step] = np.linalg.norm(w - t[..., None] * e, axis=2).min(axis=1)
    return out


@renamed(G="grid")
def well_cell_offsets(grid: Grid, cell_constraints) -> WellCellOffsets:
    """How far the centroids of the cells that trace each well lie from the well path.

    Parameters
    ----------
    grid : Grid
        A 2D or 3D grid with ``cell_constraint`` labels (indices into ``cell_constraints``).
    cell_constraints : sequence of (k, dim) array_like of float [m]
        The well paths as given to the builder; a single point is a vertical well.

    Returns
    -------
    WellCellOffsets
        Per cell: centroid distance from its well (``grid.geometry.cell_centroids``) and its
        ratio to the local cell size; per well: median and max of both.

    Raises
    ------
    InvalidGridError
        A cell labelled with a well index that was not given.

    Examples
    --------
    >>> import dataclasses
    >>> from pebigrid.testing import example_grid_2d
    >>> grid = example_grid_2d(4, 3)
    >>> labels = np.full(grid.num_cells, -1)
    >>> labels[4:8] = 0                        # the middle row, centroids at y = 1.5
    >>> H = dataclasses.replace(grid, cell_constraint=labels)
    >>> r = well_cell_offsets(H, [[[0, 1.5], [4, 1.75]]])
    >>> r.num_cells.tolist(), r.cells.tolist(), round(float(r.max_offset[0]), 4)
    ([4], [4, 5, 6, 7], 0.2183)
    """
    wells = as_polylines(cell_constraints, "cell_constraints", allow_points=True, dim=grid.dim)
    n = len(wells)
    labels = grid.cell_constraint
    bad = np.flatnonzero((labels < -1) | (labels >= n))
    if bad.size:
        shown = ", ".join(f"cell {k} ({labels[k]})" for k in bad[:_SHOW])
        _fail("well cells", f"{bad.size} cells are labelled with a cell constraint that does "
              f"not exist (expected -1 or 0..{n - 1}, {n} given): {shown}")
    cells = np.flatnonzero(labels >= 0)
    cells = cells[np.lexsort((cells, labels[cells]))]
    well = labels[cells]
    offset = np.empty(cells.size)
    geo = grid.geometry
    bounds = np.searchsorted(well, np.arange(n + 1))
    for k in range(n):
        sel = slice(bounds[k], bounds[k + 1])
        offset[sel] = _point_polyline_distance(geo.cell_centroids[cells[sel]], wells[k])
    size = np.abs(geo.cell_volumes[cells]) ** (1.0 / grid.dim)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = offset / size
    stats = np.full((4, n), np.nan)
    for k in range(n):
        sel = slice(bounds[k], bounds[k + 1])
        if bounds[k + 1] > bounds[k]:
            stats[:, k] = (np.median(offset[sel]), offset[sel].max(),
                           np.median(ratio[sel]), ratio[sel].max())
    return WellCellOffsets(cells=cells, well=well, offset=offset, ratio=ratio,
                           num_cells=np.diff(bounds), median_offset=stats[0],
                           max_offset=stats[1], median_ratio=stats[2], max_ratio=stats[3])


# ------------------------------------------------------------------------- 3D faults
@dataclass(frozen=True)
class FaceConformity3D:
    """How well the faces of a 3D grid trace planar face constraints (faults, fractures).

    Every array has one entry per face constraint, in the user's numbering.

    Attributes
    ----------
    area : (n,) ndarray of float [m^2]
        Area of each constraint polygon inside the box (all of it without a box).
    covered : (n,) ndarray of float [m^2]
        Total area of the faces labelled with it that lie on it.
    fraction : (n,) ndarray of float
        ``covered / area``; 1 for a constraint with no area inside the box.  Labelled
        faces do not overlap, so a fraction below 1 is a hole in the fault's faces.
    max_offset : (n,) ndarray of float
        Largest distance of a labelled face's node from the polygon (off its plane or
        outside its outline), relative to the bounding-box diagonal of the grid.
    num_faces, num_off : (n,) ndarray of int
        Faces labelled with each constraint, and those with a node farther than ``tol``.
    off_faces : list of (k,) ndarray of int
        Those faces, farthest first.
    bad_labels : (k,) ndarray of int
        Faces whose ``face_constraint`` is neither -1 nor a given constraint's index.
    diameter : float [m]
        Bounding-box diagonal of the grid's nodes.
    """

    area: NDArray[np.float64]
    covered: NDArray[np.float64]
    fraction: NDArray[np.float64]
    max_offset: NDArray[np.float64]
    num_faces: NDArray[np.int64]
    num_off: NDArray[np.int64]
    off_faces: list
    bad_labels: NDArray[np.int64]
    diameter: float


def _planar_polygon(p):
    """``p`` as a ``(k, 3)`` array if it is a polygon, else None (a triangulated surface)."""
    if isinstance(p, (tuple, list)) and len(p) == 2 and np.ndim(p[1]) == 2:
        return None
    a = np.asarray(p, dtype=float)
    return a if a.ndim == 2 and a.shape[1] == 3 and len(a) >= 3 else None


def _plane_frame(poly: NDArray[np.float64]):
    """Centre, unit normal and two in-plane axes of a planar polygon (its best-fit plane)."""
    c = poly.mean(axis=0)
    _, _, vt = np.linalg.svd(poly - c)
    return c, vt[2], vt[0], vt[1]


def _clip_to_box(poly: NDArray[np.float64], lo, hi) -> NDArray[np.float64]:
    """The convex polygon ``poly`` (3D, planar) clipped to the box ``[lo, hi]``."""
    for axis in range(3):
        for bound, sign in ((lo[axis], 1.0), (hi[axis], -1.0)):
            if len(poly) == 0:
                return poly
            s = sign * (poly[:, axis] - bound)      # >= 0 inside
            out = []
            for k in range(len(poly)):
                p, q, sp, sq = poly[k], poly[(k + 1) % len(poly)], s[k], s[(k + 1) % len(poly)]
                if sp >= 0:
                    out.append(p)
                if (sp >= 0) != (sq >= 0):
                    out.append(p + (q - p) * (sp / (sp - sq)))
            poly = np.asarray(out).reshape(-1, 3)
    return poly


def face_conformity_3d(grid: Grid, face_constraints, *, box=None,
                       tol: float = 1e-9) -> FaceConformity3D:
    """Measure how completely and how closely the faces of a 3D grid trace planar faults.

    A face *lies on* constraint ``c`` when every node of it is within ``tol`` (relative
    to the bounding-box diagonal of the grid) of the polygon ``c``: of its plane and,
    projected onto it, of its outline.  The area of the faces labelled
    ``grid.face_constraint == c`` that lie on it, against the polygon's area inside the
    box, is the covered fraction (faces do not overlap).

    Parameters
    ----------
    grid : Grid
        A 3D grid with ``face_constraint`` labels.
    face_constraints : sequence of (k, 3) array_like of float [m]
        Planar polygons, as given to the builder (convex, as the 3D builders take them).
        Other surfaces (``(points, triangles)``) are not measured: their entries are NaN
        (``num_faces`` still counts their faces).
    box : ((3,), (3,)) array_like of float [m], optional
        ``(lo, hi)`` corners of the domain: the polygons are clipped to it first.
    tol : float, default 1e-9

    Returns
    -------
    FaceConformity3D

    Raises
    ------
    InvalidGridError
        If ``grid`` is not 3D.

    Examples
    --------
    >>> import pebigrid
    >>> fault = [[0.5, -1, -1], [0.5, 2, -1], [0.5, 2, 2], [0.5, -1, 2]]
    >>> G = pebigrid.composite_pebi_grid_3d(0.25, (1, 1, 1), face_constraints=[fault])
    >>> r = face_conformity_3d(G, [fault], box=((0, 0, 0), (1, 1, 1)))
    >>> float(r.fraction[0]) > 1 - 1e-9, int(r.num_off[0])
    (True, 0)
    """
    if grid.dim != 3:
        _fail("face conformity", f"face_conformity_3d needs a 3D grid, got {grid.dim}D")
    polys = [_planar_polygon(p) for p in face_constraints]
    n = len(polys)
    diam = bbox_diameter(grid)
    lab = np.asarray(grid.face_constraint)
    bad = np.flatnonzero((lab < -1) | (lab >= n))
    area = np.zeros(n)
    covered = np.zeros(n)
    offset = np.zeros(n)
    num_faces = np.zeros(n, np.int64)
    num_off = np.zeros(n, np.int64)
    off_faces = []
    face_area = grid.geometry.face_areas
    fn = grid.face_nodes
    for c, poly in enumerate(polys):
        if poly is None:
            area[c] = covered[c] = offset[c] = np.nan
            num_faces[c] = int(np.sum(lab == c))
            off_faces.append(np.zeros(0, np.int64))
            continue
        centre, normal, e1, e2 = _plane_frame(poly)
        inside = poly if box is None else _clip_to_box(poly, *(np.asarray(b, float)
                                                               for b in box))
        if len(inside) >= 3:
            ring = np.column_stack([(inside - centre) @ e1, (inside - centre) @ e2])
            area[c] = shapely.Polygon(ring).area
        outline = shapely.Polygon(np.column_stack([(poly - centre) @ e1,
                                                   (poly - centre) @ e2]))
        faces = np.flatnonzero(lab == c)
        num_faces[c] = faces.size
        if faces.size == 0:
            off_faces.append(np.zeros(0, np.int64))
            continue
        counts, nodes = gather_rows(fn, faces)
        x = grid.nodes[nodes] - centre
        out_plane = np.abs(x @ normal)
        out_line = shapely.distance(outline, shapely.points(np.column_stack([x @ e1,
                                                                             x @ e2])))
        d = np.hypot(out_plane, out_line)
        per_face = np.maximum.reduceat(d, np.concatenate([[0], np.cumsum(counts)[:-1]]))
        rel = per_face / diam if diam > 0 else per_face
        offset[c] = float(rel.max())
        off = rel > tol
        num_off[c] = int(off.sum())
        off_faces.append(faces[off][np.argsort(-rel[off], kind="stable")])
        covered[c] = float(face_area[faces[~off]].sum())
    with np.errstate(invalid="ignore"):
        fraction = np.where(np.isnan(area), np.nan,
                            np.where(area > 0, covered / np.where(area > 0, area, 1.0), 1.0))
    return FaceConformity3D(area=area, covered=covered, fraction=fraction,
                            max_offset=offset, num_faces=num_faces, num_off=num_off,
                            off_faces=off_faces, bad_labels=bad, diameter=diam)


__all__ += ["FaceConformity3D", "face_conformity_3d"]
