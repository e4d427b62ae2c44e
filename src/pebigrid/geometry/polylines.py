"""Polyline constraints in 2D: validation, splitting at intersections, clipping to a domain.

Face constraints (faults, fractures) and cell constraints (well paths, a well may be a
single point) arrive as sequences of polylines.  :func:`as_polylines` validates them;
:func:`split_at_intersections_2d` splits all of them at their mutual intersections (and at
the domain boundary), so that the conforming-grid builders see a set of pieces that meet
only at their end points, each mapped back to the constraint the user gave.

Numbering
---------
Constraints keep the user's numbering within their kind: ``kind == 0`` (:data:`FACE`) and
``source == i`` is ``face_lines[i]``; ``kind == 1`` (:data:`CELL`) and ``source == j`` is
``cell_lines[j]``.  Where one number for both kinds is needed (``SplitLines.constraint_pieces``),
face constraints come first: constraint ``i`` is face constraint ``i`` and constraint
``num_face_constraints + j`` is cell constraint ``j``.  Where a rule prefers the
"lower-numbered" constraint, it is in this combined numbering (faces before cells).

Tolerance
---------
Every decision (does a vertex lie on a segment, do two points coincide) uses one length
``tol``; by default ``1e-12`` times the diagonal of the bounding box of all the input
(constraints and boundary), so the result is the same for input in map coordinates, shifted
or scaled.  Whether two segments cross is decided by the signs of orientation determinants
only when every end point is farther than ``tol`` from the other segment, where those signs
are certain.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..errors import InvalidGeometryError, OptionError
from ..grid.arrays import Csr
from .polygons import Boundary, as_boundary

__all__ = ["CELL", "FACE", "SplitLines", "as_polylines", "split_at_intersections_2d"]

#: ``SplitLines.kind`` of a piece of a face constraint (fault, fracture).
FACE = 0
#: ``SplitLines.kind`` of a piece of a cell constraint (well path or well point).
CELL = 1
_KIND_NAME = ("face_constraints", "cell_constraints")
_EPS = float(np.finfo(np.float64).eps)


# --------------------------------------------------------------------------- validation
def as_polylines(lines, name: str = "face_constraints", *, allow_points: bool = False,
                 dim: int = 2) -> list[NDArray[np.float64]]:
    """Validate a sequence of polylines.

    Parameters
    ----------
    lines : sequence of (k, dim) array_like of float [m]
        The polylines, each as its vertices in order.  A shapely ``LineString`` (or, with
        ``allow_points``, a ``Point``) is accepted in place of an array.
    name : str, default "face_constraints"
        What the lines are, for error messages (``"face_constraints[3] ..."``).
    allow_points : bool, default False
        Accept a single point, given as ``(dim,)`` or ``(1, dim)`` (a vertical well), or a
        polyline whose vertices all coincide; it is returned as a ``(1, dim)`` array.
    dim : int, default 2
        Spatial dimension; the self-intersection check is made in 2D only.

    Returns
    -------
    list of (k, dim) ndarray of float
        New arrays (the input is never modified), with repeated consecutive vertices
        (zero-length segments) removed.  Every other vertex is kept bit for bit.  A closed
        polyline (last vertex equal to the first) is allowed and stays closed.

    Raises
    ------
    InvalidGeometryError
        Naming the constraint index and the problem: not a sequence of polylines, a
        non-numeric or wrongly shaped entry, NaN or infinity (naming the vertex), fewer than
        two distinct vertices where a line is required, or (in 2D) a polyline that
        crosses, touches or overlaps itself (naming the point).

    See Also
    --------
    split_at_intersections_2d

    Examples
    --------
    >>> lines = as_polylines([[[0, 0], [1, 0], [1, 0], [1, 1]], [[0, 1], [1, 2]]])
    >>> [line.shape for line in lines]
    [(3, 2), (2, 2)]
    >>> as_polylines([[0.5, 0.5]], "cell_constraints", allow_points=True)[0].shape
    (1, 2)
    >>> as_polylines([[[0, 0], [2, 0], [1, 1], [1, -1]]])  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    pebigrid.errors.InvalidGeometryError: face_constraints[0] crosses itself near (1, 0) ...
    """
    if lines is None or isinstance(lines, (str, bytes)):
        raise InvalidGeometryError(
            f"{name} must be a sequence of polylines, got {type(lines).__name__}")
    if isinstance(lines, shapely.Geometry):
        raise InvalidGeometryError(
            f"{name} must be a sequence of polylines, got one {lines.geom_type}; "
            f"wrap a single polyline in a list: [line]")
    if isinstance(lines, np.ndarray) and lines.dtype != object and lines.ndim == 2:
        raise InvalidGeometryError(
            f"{name} must be a sequence of polylines, got one array of shape {lines.shape}; "
            f"wrap a single polyline in a list: [line]")
    try:
        items = list(lines)
    except TypeError:
        raise InvalidGeometryError(
            f"{name} must be a sequence of polylines, got {type(lines).__name__}") from None
    out = []
    for k, line in enumerate(items):
        out.append(_as_polyline(line, f"{name}[{k}]", allow_points, dim))
    if dim == 2:
        _check_simple(out, name)
    return out


def _as_polyline(line, what: str, allow_points: bool, dim: int) -> NDArray[np.float64]:
    if isinstance(line, shapely.Geometry):
        if shapely.get_type_id(line) not in (0, 1, 2) or line.is_empty:  # point, line, ring
            raise InvalidGeometryError(
                f"{what} must be a polyline, got a {'empty ' if line.is_empty else ''}"
                f"{line.geom_type}")
        line = np.asarray(line.coords)
    try:
        arr = np.array(line, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidGeometryError(
            f"{what} must be a ({'k' if not allow_points else 'k >= 1'}, {dim}) array of "
            f"vertex coordinates: {exc}") from None
    if arr.shape == (dim,):
        if not allow_points:
            raise InvalidGeometryError(
                f"{what} must be a (k, {dim}) array of at least two vertices, got a single "
                f"point of shape {arr.shape} (did you pass one polyline instead of a list of "
                f"polylines?)")
        arr = arr.reshape(1, dim)
    if arr.ndim != 2 or arr.shape[1] != dim or arr.shape[0] == 0:
        raise InvalidGeometryError(
            f"{what} must be a (k, {dim}) array of vertex coordinates, got shape {arr.shape}")
    bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
    if bad.size:
        i = int(bad[0])
        raise InvalidGeometryError(
            f"{what} must have finite coordinates; vertex {i} is {tuple(arr[i].tolist())}"
            f"{f' (and {bad.size - 1} more)' if bad.size > 1 else ''}")
    keep = np.ones(arr.shape[0], dtype=bool)
    keep[1:] = np.any(arr[1:] != arr[:-1], axis=1)
    out = arr[keep]
    if out.shape[0] < 2:
        if allow_points:
            return out[:1].copy()
        where = ", ".join(f"{v:.6g}" for v in arr[0])
        raise InvalidGeometryError(
            f"{what} needs at least two distinct vertices, got {arr.shape[0]} vertex(es), "
            f"all at ({where})")
    return out


def _check_simple(lines: list[NDArray], name: str) -> None:
    """Raise on the first 2D polyline that crosses, touches or overlaps itself."""
    multi = [k for k, a in enumerate(lines) if a.shape[0] >= 3]
    if not multi:
        return
    counts = np.array([lines[k].shape[0] for k in multi])
    geoms = shapely.linestrings(np.vstack([lines[k] for k in multi]),
                                indices=np.repeat(np.arange(len(multi)), counts))
    for m in np.flatnonzero(~shapely.is_simple(geoms)):
        k = multi[m]
        raise InvalidGeometryError(_self_intersection_message(lines[k], f"{name}[{k}]"))


def _self_intersection_message(a: NDArray, what: str) -> str:
    """Locate where a non-simple polyline meets itself (only to write the message)."""
    n = a.shape[0] - 1
    closed = bool(np.array_equal(a[0], a[-1]))
    segs = shapely.linestrings(np.stack([a[:-1], a[1:]], axis=1))
    i, j = shapely.STRtree(segs).query(segs, predicate="intersects")
    keep = j > i
    i, j = i[keep], j[keep]
    adjacent = (j == i + 1) | (closed & (i == 0) & (j == n - 1))
    inter = shapely.intersection(segs[i], segs[j])
    # adjacent segments may share their common vertex, nothing more
    bad = ~adjacent | (shapely.get_type_id(inter) != 0)
    if not bad.any():  # pragma: no cover - GEOS said not simple but we found nothing
        return f"{what} is not a simple polyline (it meets itself)"
    k = int(np.flatnonzero(bad)[0])
    x, y = shapely.get_coordinates(inter[k])[0]
    if shapely.get_type_id(inter[k]) != 0:
        how = "overlaps itself"
    elif adjacent[k]:
        how = "turns back on itself"
    else:
        ends = (a[i[k]], a[i[k] + 1], a[j[k]], a[j[k] + 1])
        how = "touches itself" if any(p[0] == x and p[1] == y for p in ends) else \
            "crosses itself"
    return (f"{what} {how} near ({x:.6g}, {y:.6g}) (segments {i[k]} and {j[k]}); "
            f"a constraint must be a simple polyline")


# --------------------------------------------------------------------------- result
@dataclass(frozen=True, eq=False)
class SplitLines:
    """Constraints split at their intersections: pieces that meet only at their ends.

    Attributes
    ----------
    pieces : list of (k, 2) ndarray of float [m]
        The pieces, in the direction of the constraint they come from, ordered by kind,
        source and position along the source.  A piece's first and last point are
        ``nodes[piece_nodes[p]]`` exactly; its interior vertices are the source's vertices
        bit for bit.  A cell constraint given as a single point is one piece of one vertex.
    kind : (num_pieces,) ndarray of int64
        :data:`FACE` (0) for a piece of a face constraint, :data:`CELL` (1) for a cell
        constraint.
    source : (num_pieces,) ndarray of int64
        Index of the piece's constraint in the user's list of that kind (``face_lines`` or
        ``cell_lines``), whatever splitting happened.
    nodes : (num_nodes, 2) ndarray of float [m]
        The distinct end points of all pieces, numbered in order of first appearance in
        ``piece_nodes``.  Where points within ``tol`` are merged, a node takes the
        coordinates of an original constraint vertex if one is among them (the
        lowest-numbered), else of a boundary vertex, else of the best-conditioned
        intersection (the pair of segments closest to perpendicular).
    piece_nodes : (num_pieces, 2) ndarray of int64
        Node of the first and last point of each piece (equal for a closed loop and for a
        point).
    node_on_boundary : (num_nodes,) ndarray of bool
        Node within ``tol`` of the boundary (all False without a boundary).
    node_degree : (num_nodes,) ndarray of int64
        Number of piece ends at each node (a point piece counts once, a loop twice).
    cut : (num_pieces, 2) ndarray of bool
        Whether the first / last point of the piece is where its constraint was cut (at an
        intersection with another constraint or the boundary) rather than an end point of
        the constraint as the user gave it.  MRST's ``fCut``/``cCut`` code is
        ``cut[:, 0] + 2 * cut[:, 1]``.
    piece_span : (num_pieces, 2) ndarray of float [m]
        Arc length along the source constraint (from its first vertex) of the piece's first
        and last point.  A piece running across the closing vertex of a closed constraint has
        ``piece_span[p, 1] < piece_span[p, 0]``.
    overlaps : (num_overlaps, 3) ndarray of int64
        Rows ``(piece, kind, source)``: the piece also lies on that constraint.  Collinear
        overlapping constraints give one piece for the shared stretch, attributed to the
        lower-numbered constraint (faces before cells); the others are recorded here.
    overlap_span : (num_overlaps, 2) ndarray of float [m]
        Arc length of the overlap along the constraint named in ``overlaps`` (in that
        constraint's direction).
    constraint_pieces : Csr
        Row ``c`` (combined numbering: face constraints, then cell constraints) lists the
        pieces that make up constraint ``c`` inside the domain, in order along it, including
        shared pieces attributed to another constraint.
    constraint_piece_reversed : (constraint_pieces.indices.size,) ndarray of bool
        For each entry of ``constraint_pieces``, whether the piece runs against the
        constraint's direction (only shared pieces can).
    constraint_piece_span : (constraint_pieces.indices.size, 2) ndarray of float [m]
        For each entry of ``constraint_pieces``, the arc length along that row's constraint
        where the piece starts and ends (in the constraint's direction).
    num_face_constraints, num_cell_constraints : int
        Length of the user's lists.
    tol : float [m]
        The merge tolerance used.

    See Also
    --------
    split_at_intersections_2d
    """

    pieces: list[NDArray[np.float64]]
    kind: NDArray[np.int64]
    source: NDArray[np.int64]
    nodes: NDArray[np.float64]
    piece_nodes: NDArray[np.int64]
    node_on_boundary: NDArray[np.bool_]
    node_degree: NDArray[np.int64]
    cut: NDArray[np.bool_]
    piece_span: NDArray[np.float64]
    overlaps: NDArray[np.int64]
    overlap_span: NDArray[np.float64]
    constraint_pieces: Csr
    constraint_piece_reversed: NDArray[np.bool_]
    constraint_piece_span: NDArray[np.float64]
    num_face_constraints: int
    num_cell_constraints: int
    tol: float

    def __repr__(self) -> str:
        return (f"SplitLines(num_pieces={self.num_pieces}, num_nodes={self.num_nodes}, "
                f"num_face_constraints={self.num_face_constraints}, "
                f"num_cell_constraints={self.num_cell_constraints}, "
                f"num_overlaps={self.overlaps.shape[0]}, tol={self.tol:.3g})")

    @property
    def num_pieces(self) -> int:
        return len(self.pieces)

    @property
    def num_nodes(self) -> int:
        return int(self.nodes.shape[0])

    @property
    def constraint(self) -> NDArray[np.int64]:
        """Combined constraint number of each piece (``source``, plus
        ``num_face_constraints`` for cell constraints)."""
        return self.source + self.kind * self.num_face_constraints

    def pieces_of(self, kind: int | str, index: int) -> NDArray[np.int64]:
        """Pieces of constraint ``index`` of ``kind`` (0/"face" or 1/"cell"), in order along
        it, including shared pieces attributed to another constraint."""
        return self.constraint_pieces.row(self._row(kind, index))

    def spans_of(self, kind: int | str, index: int) -> NDArray[np.float64]:
        """Arc-length interval along constraint ``index`` of ``kind`` of each of its pieces
        (as :meth:`pieces_of` lists them), ``(num, 2)`` [m]; an interval across the closing
        vertex of a closed constraint ends before it starts."""
        r = self._row(kind, index)
        ptr = self.constraint_pieces.indptr
        return self.constraint_piece_span[ptr[r]:ptr[r + 1]]

    def _row(self, kind: int | str, index: int) -> int:
        k = {"face": FACE, "cell": CELL}.get(kind, kind) if isinstance(kind, str) else kind
        if k not in (FACE, CELL):
            raise ValueError(f"kind must be 0 ('face') or 1 ('cell'), got {kind!r}")
        n = self.num_face_constraints if k == FACE else self.num_cell_constraints
        if not 0 <= int(index) < n:
            raise IndexError(f"{_KIND_NAME[k]} has {n} entries, got index {index}")
        return int(index) + k * self.num_face_constraints


# --------------------------------------------------------------------------- arithmetic
_SPLITTER = 134217729.0  # 2**27 + 1 (Dekker)


def _two_diff(a, b):
    s = a - b
    bb = s - a
    return s, (a - (s - bb)) - (b + bb)


def _two_prod(a, b):
    p = a * b
    c = _SPLITTER * a
    ah = c - (c - a)
    al = a - ah
    c = _SPLITTER * b
    bh = c - (c - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


def _orient(c: NDArray, d: NDArray, v: NDArray) -> NDArray:
    """``cross(d - c, v - c)`` (twice the signed area of ``c, d, v``) to about one rounding.

    Differences and products are carried in double-double, so the value keeps its relative
    accuracy even for nearly collinear points (where plain doubles lose all of it).
    """
    ux, uxe = _two_diff(d[:, 0], c[:, 0])
    uy, uye = _two_diff(d[:, 1], c[:, 1])
    wx, wxe = _two_diff(v[:, 0], c[:, 0])
    wy, wye = _two_diff(v[:, 1], c[:, 1])
    p1, p1e = _two_prod(ux, wy)
    p2, p2e = _two_prod(uy, wx)
    s, se = _two_diff(p1, p2)
    corr = (se + (p1e - p2e)) + ((ux * wye + uxe * wy) - (uy * wxe + uye * wx)) \
        + (uxe * wye - uye * wxe)
    return s + corr


def _on_segment(v: NDArray, c: NDArray, d: NDArray, area: NDArray):
    """Distance from points ``v`` to segments ``c-d`` and the parameter of the nearest point.

    ``area`` is ``_orient(c, d, v)``; the distance to a segment's interior is
    ``|area| / length``, accurate even where ``v`` is far from ``c``.
    """
    e = d - c
    ll = np.einsum("ij,ij->i", e, e)
    w = v - c
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(ll > 0, np.einsum("ij,ij->i", w, e) / ll, 0.0)
        inner = np.abs(area) / np.sqrt(ll)
    dist = np.where(u <= 0, np.hypot(w[:, 0], w[:, 1]),
                    np.where(u >= 1, np.hypot(v[:, 0] - d[:, 0], v[:, 1] - d[:, 1]), inner))
    return dist, np.clip(u, 0.0, 1.0)


def _components(num: int, a: NDArray, b: NDArray) -> NDArray[np.int64]:
    if a.size == 0:
        return np.arange(num)
    g = coo_matrix((np.ones(a.size, np.int8), (a, b)), shape=(num, num))
    return connected_components(g, directed=False)[1].astype(np.int64)


# --------------------------------------------------------------------------- splitting
def split_at_intersections_2d(face_lines: Sequence[ArrayLike],
                              cell_lines: Sequence[ArrayLike] = (), *, boundary=None,
                              tol: float | None = None) -> SplitLines:
    """Split face and cell constraints at their mutual intersections (and clip to a domain).

    Every constraint is cut wherever another one crosses it, touches it or ends on it
    (X and T junctions, lines through a common point, V junctions at shared end points),
    and, with a ``boundary``, wherever it meets the boundary; pieces outside the domain are
    dropped.  The pieces meet other pieces only at their end points.

    Parameters
    ----------
    face_lines : sequence of (k, 2) array_like of float [m]
        Face constraints (faults, fractures), validated by :func:`as_polylines`.
    cell_lines : sequence of (k, 2) array_like of float [m], optional
        Cell constraints (well paths); a single point ``(2,)`` or ``(1, 2)`` is a vertical
        well, which cuts any line it lies on.
    boundary : (k, 2) array_like of float [m] or shapely.Polygon, optional
        The domain (anything :func:`~pebigrid.geometry.polygons.as_boundary` accepts).
        Pieces outside it, and pieces running along it (within ``tol``), are dropped; a
        line ending on the boundary or crossing it is cut exactly there.
    tol : float [m], optional
        Merge tolerance: points closer than this are one node, a vertex closer than this
        to a segment lies on it.  Default ``1e-12`` times the diagonal of the bounding box
        of all input (constraints and boundary), but never below 16 units in the last place
        of the largest coordinate.  Consecutive vertices closer than ``tol``
        are merged (the later is dropped, except a line's last vertex).

    Returns
    -------
    SplitLines
        ``pieces``, ``kind``, ``source``, ``nodes``, ``piece_nodes``, ``node_on_boundary``,
        ``node_degree``, ``cut``, ``piece_span``, ``overlaps`` and ``constraint_pieces``
        (see :class:`SplitLines`).

        * Intersection points are computed from orientation determinants carried in
          double-double, on the segment where they lie nearest a vertex, so a crossing at
          1° is as accurate as one at 90° (a few units in the last place).
        * Collinear overlaps: the shared stretch becomes one piece, attributed to the
          lower-numbered constraint (faces before cells), and each other constraint on it
          is recorded in ``overlaps``.
        * The result depends only on the input's geometry: the same topology for input
          shifted by 1e6 and scaled by 1e4.

    Raises
    ------
    InvalidGeometryError
        Malformed constraints (see :func:`as_polylines`), a constraint that comes within
        ``tol`` of itself, or, with a boundary, a constraint with no part inside the
        domain (naming its kind and index).

    See Also
    --------
    MRST ``splitAtInt2D``; unlike it, this also clips to the domain, maps every piece to its
    original constraint, and merges coincident intersections with a relative tolerance.

    Examples
    --------
    >>> s = split_at_intersections_2d([[[0, 0], [2, 2]], [[0, 2], [2, 0]]],
    ...                               [[[0, 1], [0.5, 1]]])
    >>> s.num_pieces, s.kind.tolist(), s.source.tolist()
    (5, [0, 0, 0, 0, 1], [0, 0, 1, 1, 0])
    >>> x = s.piece_nodes[0, 1]            # where the two faults cross
    >>> s.nodes[x].tolist(), int(s.node_degree[x])
    ([1.0, 1.0], 4)
    >>> s.cut[:2].tolist()
    [[False, True], [True, False]]
    """
    return split_lines(face_lines, cell_lines, boundary, tol, require_inside=True)


class _Input:
    """Validated constraints (faces then cells) and boundary, with the merge tolerance."""

    def __init__(self, face_lines, cell_lines, boundary, tol):
        faces = as_polylines(face_lines, "face_constraints")
        cells = as_polylines(cell_lines, "cell_constraints", allow_points=True)
        self.num_faces, self.num_cells = len(faces), len(cells)
        self.bnd: Boundary | None = None if boundary is None else as_boundary(boundary)
        raw = faces + cells
        allpts = list(raw)
        if self.bnd is not None:
            allpts.append(self.bnd.seg_start)
        if allpts:
            xy = np.vstack(allpts)
            lo, hi = xy.min(axis=0), xy.max(axis=0)
            self.diameter = float(np.hypot(*(hi - lo)))
            self.center = 0.5 * (lo + hi)
            self.scale = float(np.abs(xy).max())
        else:
            self.diameter, self.center, self.scale = 0.0, np.zeros(2), 0.0
        if tol is None:
            # never below what the coordinates can resolve (map coordinates, tiny extent)
            tol = max(1e-12 * self.diameter, 16.0 * _EPS * self.scale)
        tol = float(tol)
        if not (np.isfinite(tol) and tol >= 0):
            raise OptionError(f"tol must be a finite length >= 0, got {tol!r}")
        self.tol = tol
        # Arc length of every user vertex (after exact de-duplication), then merge
        # consecutive vertices closer than tol.
        self.lines: list[NDArray] = []
        self.arc: list[NDArray] = []
        self.closed = np.zeros(len(raw), dtype=bool)
        for g, a in enumerate(raw):
            seg = np.hypot(*np.diff(a, axis=0).T) if a.shape[0] > 1 else np.zeros(0)
            arc = np.concatenate([[0.0], np.cumsum(seg)])
            keep = _merge_close_vertices(a, seg, tol)
            a, arc = a[keep], arc[keep]
            if a.shape[0] == 1 and raw[g].shape[0] > 1:
                kind, idx = self.kind_index(g)
                if kind == FACE:
                    raise InvalidGeometryError(
                        f"face_constraints[{idx}] is shorter than the tolerance {tol:.3g} "
                        f"(all its vertices lie within it of ({a[0, 0]:.6g}, {a[0, 1]:.6g}))")
            if a.shape[0] >= 4 and np.hypot(*(a[-1] - a[0])) <= tol:
                self.closed[g] = True
                if not np.array_equal(a[-1], a[0]):
                    a = a.copy()
                    a[-1] = a[0]
            self.lines.append(a)
            self.arc.append(arc)

    @property
    def num(self) -> int:
        return self.num_faces + self.num_cells

    def kind_index(self, g: int) -> tuple[int, int]:
        return (FACE, g) if g < self.num_faces else (CELL, g - self.num_faces)

    def what(self, g: int) -> str:
        kind, idx = self.kind_index(g)
        return f"{_KIND_NAME[kind]}[{idx}]"


def _merge_close_vertices(a: NDArray, seg: NDArray, tol: float) -> NDArray[np.bool_]:
    """Vertices to keep: each farther than ``tol`` from the previous kept one; the last
    vertex is kept (and the kept vertex before it dropped if the two are that close),
    unless every vertex lies within ``tol`` of the first."""
    keep = np.ones(a.shape[0], dtype=bool)
    if a.shape[0] < 2 or not np.any(seg <= tol):
        return keep
    last = 0
    for i in range(1, a.shape[0]):
        if np.hypot(*(a[i] - a[last])) <= tol:
            keep[i] = False
        else:
            last = i
    if not keep[-1] and last > 0:  # (last == 0: the whole line is one point)
        keep[-1] = True
        keep[last] = False
    return keep


class _Segments:
    """All segments: constraint segments (a point constraint gives one of zero length),
    then boundary edges; and all points: constraint vertices, then boundary vertices."""

    def __init__(self, inp: _Input):
        lines = inp.lines
        nv = np.array([a.shape[0] for a in lines], dtype=np.int64)
        self.vert_off = np.concatenate([[0], np.cumsum(nv)])
        self.nv_con = int(self.vert_off[-1])
        verts = list(lines)
        if inp.bnd is not None:
            verts.append(inp.bnd.seg_start)
        self.xy = np.vstack(verts) if verts else np.zeros((0, 2))
        nseg = np.maximum(nv - 1, 1)  # a point: one zero-length segment
        g = np.repeat(np.arange(len(lines)), nseg)
        first = np.repeat(np.cumsum(nseg) - nseg, nseg)
        idx = np.arange(g.size) - first
        va = self.vert_off[g] + idx
        vb = np.where(nv[g] > 1, va + 1, va)
        self.seg_off = np.concatenate([[0], np.cumsum(nseg)])
        if inp.bnd is not None:
            b = inp.bnd
            nb = b.num_segments
            bv = self.nv_con + np.arange(nb)
            ring_start = np.flatnonzero(np.r_[True, b.seg_ring[1:] != b.seg_ring[:-1]])
            ring_len = np.diff(np.r_[ring_start, nb])
            nxt = np.arange(nb) + 1
            last = ring_start + ring_len - 1
            nxt[last] = ring_start
            g = np.concatenate([g, np.full(nb, -1)])
            idx = np.concatenate([idx, np.arange(nb)])
            va = np.concatenate([va, bv])
            vb = np.concatenate([vb, self.nv_con + nxt])
        self.line, self.index, self.va, self.vb = g, idx, va, vb
        self.num = g.size
        self.num_con = int(self.seg_off[-1])


def split_lines(face_lines, cell_lines, boundary, tol, *, require_inside: bool) -> SplitLines:
    """:func:`split_at_intersections_2d` (``require_inside``: a constraint wholly outside
    the boundary is an error), in eight steps: candidate pairs of segments, events
    (contacts within ``tol`` and crossings), clusters of event points, the walk along
    every constraint that cuts it into pieces, the clip to the domain, collinear
    overlaps, the nodes, and the pieces of every constraint."""
    inp = _Input(face_lines, cell_lines, boundary, tol)
    if inp.num == 0:
        return _empty(inp)
    S = _Segments(inp)
    pairs = _candidate_pairs(inp, S)
    ev = _events(inp, S, *pairs)
    cl = _clusters(inp, S, ev)
    P = _walk(inp, S, ev, cl)
    if inp.bnd is not None and len(P.pieces):
        P = P.select(_inside_domain(inp, P, require_inside))
    P, ov = _overlaps(P)
    return _assemble(inp, P, ov, cl)


class _Pieces(NamedTuple):
    """The pieces of the split and, per piece, its constraint (user numbering, faces
    first), its two end nodes (cluster ids), whether each end is a cut, and its arc-length
    span along the constraint."""

    pieces: list
    line: NDArray[np.int64]
    nodes: NDArray[np.int64]
    cut: NDArray[np.bool_]
    span: NDArray[np.float64]

    def select(self, sel: NDArray[np.int64]) -> _Pieces:
        return _Pieces([self.pieces[k] for k in sel], self.line[sel], self.nodes[sel],
                       self.cut[sel], self.span[sel])


class _Events(NamedTuple):
    """Points where a segment meets another: the segment, the parameter along it and the
    point (a vertex, or a crossing numbered after the vertices), plus the crossings."""

    seg: NDArray[np.int64]
    u: NDArray[np.float64]
    pt: NDArray[np.int64]
    x_xy: NDArray[np.float64]
    x_sin: NDArray[np.float64]


class _Clusters(NamedTuple):
    """Event points merged within ``tol``: all points (vertices, then crossings), their
    cluster, each cluster's representative point, and which clusters cut constraints."""

    pts: NDArray[np.float64]
    cl: NDArray[np.int64]
    rep: NDArray[np.int64]
    n_event: NDArray[np.int64]
    n_ends: NDArray[np.int64]
    active: NDArray[np.bool_]


def _candidate_pairs(inp: _Input, S: _Segments):
    """1. Pairs ``i < j`` of segments within reach of each other (no pair of two boundary
    edges), and whether they are consecutive on their line (sharing a vertex, or the
    closing vertex of a closed line): that contact is no event."""
    a_xy, b_xy = S.xy[S.va], S.xy[S.vb]
    geoms = np.where(S.va == S.vb, shapely.points(a_xy),
                     shapely.linestrings(np.stack([a_xy, b_xy], axis=1)))
    reach = 2.0 * inp.tol + 64.0 * _EPS * max(inp.scale, inp.diameter)
    i, j = shapely.STRtree(geoms).query(geoms, predicate="dwithin", distance=reach)
    keep = j > i
    i, j = i[keep], j[keep]
    gi, gj = S.line[i], S.line[j]
    # Boundary edges are numbered last, so with i < j a pair of two boundary edges is
    # the only one with gi < 0.
    keep = gi >= 0
    same = keep & (gi == gj)
    nseg_line = np.diff(S.seg_off)
    after = same & (S.index[j] == S.index[i] + 1)
    closing = same & inp.closed[np.maximum(gi, 0)] & (S.index[i] == 0) \
        & (S.index[j] == nseg_line[np.maximum(gi, 0)] - 1)
    return i[keep], j[keep], after[keep], closing[keep]


def _events(inp: _Input, S: _Segments, i, j, after, closing) -> _Events:
    """2. Events: a vertex within tol of another segment, or a proper crossing.  A line
    that touches itself is an error."""
    tol, xy = inp.tol, S.xy
    a_xy, b_xy = xy[S.va], xy[S.vb]
    p0, p1, q0, q1 = a_xy[i], b_xy[i], a_xy[j], b_xy[j]
    A0, A1 = _orient(q0, q1, p0), _orient(q0, q1, p1)
    B0, B1 = _orient(p0, p1, q0), _orient(p0, p1, q1)
    d_p0, u_p0 = _on_segment(p0, q0, q1, A0)
    d_p1, u_p1 = _on_segment(p1, q0, q1, A1)
    d_q0, t_q0 = _on_segment(q0, p0, p1, B0)
    d_q1, t_q1 = _on_segment(q1, p0, p1, B1)
    near = np.column_stack([d_p0, d_p1, d_q0, d_q1]) <= tol
    near[after, 1] = near[after, 2] = False
    near[closing, 0] = near[closing, 3] = False
    touching = near.any(axis=1)
    cross = ~touching & (np.sign(A0) * np.sign(A1) < 0) & (np.sign(B0) * np.sign(B1) < 0) \
        & ~after & ~closing

    ev_seg = np.concatenate([j, j, i, i])
    ev_u = np.concatenate([u_p0, u_p1, t_q0, t_q1])
    ev_pt = np.concatenate([S.va[i], S.vb[i], S.va[j], S.vb[j]])
    ev_on = near.T.ravel()
    ev_seg, ev_u, ev_pt = ev_seg[ev_on], ev_u[ev_on], ev_pt[ev_on]

    c = np.flatnonzero(cross)
    x_xy, t, u, x_sin = _crossings(p0[c], p1[c], q0[c], q1[c], A0[c], A1[c], B0[c], B1[c])
    x_id = xy.shape[0] + np.arange(c.size)
    ev_seg = np.concatenate([ev_seg, i[c], j[c]])
    ev_u = np.concatenate([ev_u, t, u])
    ev_pt = np.concatenate([ev_pt, x_id, x_id])

    bad = np.flatnonzero((touching | cross) & (S.line[i] == S.line[j]))
    if bad.size:
        k = int(bad[0])
        pt = _pair_point(k, near, p0, p1, q0, q1, cross, x_xy, c)
        raise InvalidGeometryError(
            f"{inp.what(int(S.line[i[k]]))} comes within the tolerance {tol:.3g} of itself near "
            f"({pt[0]:.6g}, {pt[1]:.6g}) (segments {S.index[i[k]]} and {S.index[j[k]]}); a "
            f"constraint must be a simple polyline")
    return _Events(ev_seg, ev_u, ev_pt, x_xy, x_sin)


def _clusters(inp: _Input, S: _Segments, ev: _Events) -> _Clusters:
    """3. Merge points within tol into clusters; pick each cluster's representative
    (a constraint vertex before a boundary vertex before the best-conditioned crossing)."""
    xy, nx = S.xy, ev.x_xy.shape[0]
    pts = np.vstack([xy, ev.x_xy]) if nx else xy
    npts = pts.shape[0]
    pairs = cKDTree(pts - inp.center).query_pairs(inp.tol, output_type="ndarray") \
        if npts > 1 else np.zeros((0, 2), np.int64)
    # An event whose nearest point is a segment's end vertex is within tol of that vertex:
    # make sure round-off cannot keep the two apart.
    at0, at1 = ev.u == 0.0, ev.u == 1.0
    ea = np.concatenate([pairs[:, 0], ev.pt[at0], ev.pt[at1]])
    eb = np.concatenate([pairs[:, 1], S.va[ev.seg[at0]], S.vb[ev.seg[at1]]])
    cl = _components(npts, ea, eb)
    pclass = np.concatenate([np.zeros(S.nv_con, np.int64),
                             np.ones(xy.shape[0] - S.nv_con, np.int64),
                             np.full(nx, 2, np.int64)])
    key2 = np.concatenate([np.zeros(xy.shape[0]), -ev.x_sin])  # best-conditioned first
    order = np.lexsort((np.arange(npts), key2, pclass, cl))
    first = np.r_[True, cl[order][1:] != cl[order][:-1]]
    rep = np.empty(cl.max() + 1 if npts else 0, dtype=np.int64)
    rep[cl[order][first]] = order[first]
    n_event = np.bincount(cl[ev.pt], minlength=rep.size)
    ends = np.concatenate([S.vert_off[:-1], S.vert_off[1:] - 1])
    n_ends = np.bincount(cl[ends], minlength=rep.size)
    return _Clusters(pts, cl, rep, n_event, n_ends, (n_event > 0) | (n_ends > 0))


def _walk(inp: _Input, S: _Segments, ev: _Events, C: _Clusters) -> _Pieces:
    """4. Walk each constraint: its vertices and the events on its segments, in order,
    cut at every active cluster."""
    con_ev = S.line[ev.seg] >= 0
    ev_seg, ev_u, ev_pt = ev.seg[con_ev], ev.u[con_ev], ev.pt[con_ev]
    ev_line = S.line[ev_seg]
    ev_order = np.lexsort((ev_u, S.index[ev_seg], ev_line))
    ev_seg, ev_u, ev_pt, ev_line = (a[ev_order] for a in (ev_seg, ev_u, ev_pt, ev_line))
    ev_ptr = np.searchsorted(ev_line, np.arange(inp.num + 1))
    pts, cl, rep, active = C.pts, C.cl, C.rep, C.active

    pieces, p_line, p_nodes, p_cut, p_span = [], [], [], [], []
    for g in range(inp.num):
        a = inp.lines[g]
        m = a.shape[0]
        v_id = S.vert_off[g] + np.arange(m)
        if m == 1:
            k = cl[v_id[0]]
            pieces.append(pts[rep[k]][None, :].copy())
            p_line.append(g)
            p_nodes.append((k, k))
            p_cut.append((False, False))
            p_span.append((0.0, 0.0))
            continue
        e0, e1 = ev_ptr[g], ev_ptr[g + 1]
        seg_of = np.concatenate([np.minimum(np.arange(m), m - 2), S.index[ev_seg[e0:e1]]])
        par = np.concatenate([np.r_[np.zeros(m - 1), 1.0], ev_u[e0:e1]])
        pid = np.concatenate([v_id, ev_pt[e0:e1]])
        ccl = cl[pid]
        o = np.lexsort((ccl, par, seg_of))
        seg_of, par, pid, ccl = seg_of[o], par[o], pid[o], ccl[o]
        act = active[ccl]
        if inp.closed[g]:
            # The closing vertex is no end unless something else happens there.
            k0 = ccl[0]
            if C.n_event[k0] == 0 and C.n_ends[k0] <= 2:
                act[[0, -1]] = False
        # Collapse consecutive entries of one active cluster.
        dup = np.r_[False, act[1:] & act[:-1] & (ccl[1:] == ccl[:-1])]
        seg_of, par, pid, ccl, act = (x[~dup] for x in (seg_of, par, pid, ccl, act))
        arc = inp.arc[g]
        seglen = np.diff(arc)
        s = arc[seg_of] + par * seglen[seg_of]
        coords = np.where(act[:, None], pts[rep[ccl]], pts[pid])
        cuts = np.flatnonzero(act)
        last = pid.size - 1
        if inp.closed[g] and not act[0]:
            if cuts.size == 0:  # an uncut loop
                cuts = np.array([0, last])
            else:  # rotate, so that the pieces start and end at cuts
                k = cuts[0]
                idx = np.r_[np.arange(k, last), np.arange(0, k + 1)]
                coords, s, ccl, act = coords[idx], s[idx], ccl[idx], act[idx]
                cuts = np.flatnonzero(act)
        # An end is cut unless it is an end of the line as given (a closed line has none,
        # unless it is one uncut loop).
        uncut_loop = inp.closed[g] and not act.any()
        for k0, k1 in itertools.pairwise(cuts):
            pieces.append(coords[k0:k1 + 1].copy())
            p_line.append(g)
            p_nodes.append((ccl[k0], ccl[k1]))
            if inp.closed[g]:
                p_cut.append((not uncut_loop, not uncut_loop))
            else:
                p_cut.append((bool(k0 != 0), bool(k1 != last)))
            p_span.append((s[k0], s[k1]))
    return _Pieces(pieces, np.array(p_line, dtype=np.int64),
                   np.array(p_nodes, dtype=np.int64).reshape(-1, 2),
                   np.array(p_cut, dtype=bool).reshape(-1, 2),
                   np.array(p_span, dtype=np.float64).reshape(-1, 2))


def _inside_domain(inp: _Input, P: _Pieces, require_inside: bool) -> NDArray[np.int64]:
    """5. The pieces inside the domain (points: inside or on the boundary); with
    ``require_inside``, a constraint with none is an error naming where it lies."""
    inside, on_bnd = _classify(P.pieces, inp.bnd, inp.tol)
    has_inside = np.bincount(P.line[inside], minlength=inp.num) > 0
    missing = np.flatnonzero(~has_inside)
    if missing.size and require_inside:
        g = int(missing[0])
        along = on_bnd[P.line == g]
        lo, hi = inp.lines[g].min(axis=0), inp.lines[g].max(axis=0)
        x0, y0, x1, y1 = inp.bnd.bounds
        where = "runs along the boundary only" if along.all() else \
            "lies outside the domain and along its boundary" if along.any() else \
            "lies outside the domain"
        raise InvalidGeometryError(
            f"{inp.what(g)} {where}: no part of it is inside the boundary polygon "
            f"(the constraint spans x in [{lo[0]:.6g}, {hi[0]:.6g}], y in "
            f"[{lo[1]:.6g}, {hi[1]:.6g}]; the boundary x in [{x0:.6g}, {x1:.6g}], "
            f"y in [{y0:.6g}, {y1:.6g}])")
    return np.flatnonzero(inside)


def _overlaps(P: _Pieces):
    """6. Collinear overlaps: straight pieces (or points) with the same pair of nodes are
    one piece, shared by their constraints.  Returns the kept pieces and the overlaps
    ``(piece, constraint, span, reversed)``."""
    nverts = np.array([p.shape[0] for p in P.pieces], dtype=np.int64)
    straight = np.flatnonzero(nverts <= 2)
    lo_n = np.minimum(P.nodes[straight, 0], P.nodes[straight, 1])
    hi_n = np.maximum(P.nodes[straight, 0], P.nodes[straight, 1])
    o = np.lexsort((straight, hi_n, lo_n))
    st, lo_n, hi_n = straight[o], lo_n[o], hi_n[o]
    same_prev = np.zeros(st.size, dtype=bool)
    same_prev[1:] = (lo_n[1:] == lo_n[:-1]) & (hi_n[1:] == hi_n[:-1])
    owner = st[np.maximum.accumulate(np.where(~same_prev, np.arange(st.size), 0))]
    dup, dup_owner = st[same_prev], owner[same_prev]
    keep = np.ones(len(P.pieces), dtype=bool)
    keep[dup] = False
    new_id = np.cumsum(keep) - 1
    ov = (new_id[dup_owner], P.line[dup], P.span[dup],
          (P.nodes[dup, 0] != P.nodes[dup_owner, 0]) & (nverts[dup] > 1))
    return P.select(np.flatnonzero(keep)), ov


def _assemble(inp: _Input, P: _Pieces, ov, C: _Clusters) -> SplitLines:
    """7. Nodes in order of first appearance; 8. the pieces of every constraint,
    including shared ones; the read-only :class:`SplitLines`."""
    ov_piece, ov_line, ov_span, ov_rev = ov
    pieces, p_line, p_cut, p_span = P.pieces, P.line, P.cut, P.span
    flat = P.nodes.ravel()
    uniq, first_pos, inv = np.unique(flat, return_index=True, return_inverse=True)
    rank = np.empty(uniq.size, dtype=np.int64)
    rank[np.argsort(first_pos, kind="stable")] = np.arange(uniq.size)
    piece_nodes = rank[inv.ravel()].reshape(-1, 2)
    nodes = C.pts[C.rep[uniq[np.argsort(first_pos, kind="stable")]]]
    point_piece = np.array([p.shape[0] == 1 for p in pieces], dtype=bool)
    ends = np.where(point_piece[:, None], [True, False], True)
    node_degree = np.bincount(piece_nodes[ends], minlength=nodes.shape[0]).astype(np.int64)
    if inp.bnd is not None and nodes.shape[0]:
        node_on_boundary = shapely.distance(inp.bnd.polygon.boundary,
                                            shapely.points(nodes)) <= inp.tol
    else:
        node_on_boundary = np.zeros(nodes.shape[0], dtype=bool)

    row = np.concatenate([p_line, ov_line])
    ent = np.concatenate([np.arange(len(pieces)), ov_piece])
    start = np.concatenate([p_span[:, 0], ov_span[:, 0]])
    rev = np.concatenate([np.zeros(len(pieces), dtype=bool), ov_rev])
    o = np.lexsort((start, row))
    constraint_pieces = Csr.from_counts(np.bincount(row, minlength=inp.num), ent[o])

    kind = (p_line >= inp.num_faces).astype(np.int64)
    ov_kind = (ov_line >= inp.num_faces).astype(np.int64)
    overlaps = np.column_stack([ov_piece, ov_kind, ov_line - ov_kind * inp.num_faces]) \
        .astype(np.int64).reshape(-1, 3)
    out = {
        "kind": kind, "source": p_line - kind * inp.num_faces, "nodes": nodes,
        "piece_nodes": piece_nodes, "node_on_boundary": np.asarray(node_on_boundary, bool),
        "node_degree": node_degree, "cut": p_cut, "piece_span": p_span, "overlaps": overlaps,
        "overlap_span": ov_span.reshape(-1, 2), "constraint_piece_reversed": rev[o],
        "constraint_piece_span": np.concatenate([p_span, ov_span]).reshape(-1, 2)[o]}
    for arr in (*out.values(), *pieces):
        arr.flags.writeable = False
    return SplitLines(pieces=pieces, constraint_pieces=constraint_pieces,
                      num_face_constraints=inp.num_faces, num_cell_constraints=inp.num_cells,
                      tol=inp.tol, **out)


def _empty(inp: _Input) -> SplitLines:
    def z(*shape, dtype=np.int64):
        a = np.zeros(shape, dtype=dtype)
        a.flags.writeable = False
        return a

    return SplitLines(
        pieces=[], kind=z(0), source=z(0), nodes=z(0, 2, dtype=np.float64),
        piece_nodes=z(0, 2), node_on_boundary=z(0, dtype=bool), node_degree=z(0),
        cut=z(0, 2, dtype=bool), piece_span=z(0, 2, dtype=np.float64), overlaps=z(0, 3),
        overlap_span=z(0, 2, dtype=np.float64), constraint_pieces=Csr(z(1), z(0)),
        constraint_piece_reversed=z(0, dtype=bool),
        constraint_piece_span=z(0, 2, dtype=np.float64), num_face_constraints=0,
        num_cell_constraints=0, tol=inp.tol)


def _pair_point(k, near, p0, p1, q0, q1, cross, x_xy, c):
    """A point where pair ``k`` meets (for error messages)."""
    if cross[k]:
        return x_xy[int(np.searchsorted(c, k))]
    col = int(np.flatnonzero(near[k])[0])
    return (p0, p1, q0, q1)[col][k]


def _crossings(p0, p1, q0, q1, A0, A1, B0, B1):
    """Crossing points of properly crossing segment pairs.

    ``A0, A1`` are the orientations of ``p0, p1`` with respect to ``q0-q1`` and ``B0, B1``
    those of ``q0, q1`` with respect to ``p0-p1`` (opposite signs on each segment).  As
    ``A0`` and ``A1`` have opposite signs, ``t = A0 / (A0 - A1)`` suffers no cancellation:
    it is as accurate as the orientations, at any angle.  The point is taken from the
    segment end nearest to it, which bounds the absolute error by a few roundings of the
    coordinates.

    Returns
    -------
    xy : (n, 2) ndarray, t : (n,) ndarray, u : (n,) ndarray, sin : (n,) ndarray
        Points, parameters along ``p`` and ``q``, and the sine of the crossing angle.
    """
    t = A0 / (A0 - A1)
    t1 = A1 / (A1 - A0)  # 1 - t, accurately
    u = B0 / (B0 - B1)
    u1 = B1 / (B1 - B0)
    r, s = p1 - p0, q1 - q0
    lp, lq = np.hypot(r[:, 0], r[:, 1]), np.hypot(s[:, 0], s[:, 1])
    cand = np.stack([p0 + t[:, None] * r, p1 - t1[:, None] * r,
                     q0 + u[:, None] * s, q1 - u1[:, None] * s], axis=1)
    off = np.column_stack([t * lp, t1 * lp, u * lq, u1 * lq])
    best = np.argmin(off, axis=1)
    xy = cand[np.arange(t.size), best]
    with np.errstate(divide="ignore", invalid="ignore"):
        sin = np.abs(r[:, 0] * s[:, 1] - r[:, 1] * s[:, 0]) / (lp * lq)
    return xy.reshape(-1, 2), t, u, np.nan_to_num(sin)


def _classify(pieces: list[NDArray], bnd: Boundary, tol: float):
    """Which pieces lie inside the domain, and which run along its boundary.

    A piece is tested at the midpoint of its longest segment (a point piece at its point):
    after splitting at the boundary, a piece's interior is wholly inside, outside or on it.
    """
    counts = np.array([p.shape[0] for p in pieces])
    xy = np.vstack(pieces)
    start = np.cumsum(counts) - counts
    d = np.diff(xy, axis=0)
    ln = np.hypot(d[:, 0], d[:, 1])
    test = xy[start].copy()
    multi = np.flatnonzero(counts > 1)
    if multi.size:
        seg_piece = np.repeat(np.arange(len(pieces)), counts)[:-1]
        valid = np.ones(ln.size, dtype=bool)
        valid[(start + counts - 1)[:-1]] = False  # the step from one piece to the next
        ln = np.where(valid, ln, -1.0)
        o = np.lexsort((-ln, seg_piece))
        firsts = o[np.r_[True, seg_piece[o][1:] != seg_piece[o][:-1]]]
        best = np.full(len(pieces), -1)
        best[seg_piece[firsts]] = firsts
        b = best[multi]
        test[multi] = 0.5 * (xy[b] + xy[b + 1])
    dist = shapely.distance(bnd.polygon.boundary, shapely.points(test))
    on_bnd = dist <= tol
    inside = shapely.contains_xy(bnd.polygon, test[:, 0], test[:, 1]) & ~on_bnd
    point = counts == 1
    inside[point] |= on_bnd[point]
    on_bnd[point] = False
    return inside, on_bnd
