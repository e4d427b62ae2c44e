"""PFLOTRAN explicit unstructured grids (``.uge``): cells and connections, no vertices.

PFLOTRAN reads this file with ``GRID / TYPE UNSTRUCTURED_EXPLICIT grid.uge``.  Its ASCII
format (PFLOTRAN user guide, "UNSTRUCTURED_EXPLICIT")::

    CELLS <number of cells>
    <id> <x> <y> <z> <volume>                  one line per cell, ids 1, 2, ... in order
    CONNECTIONS <number of connections>
    <id_a> <id_b> <x> <y> <z> <area>           one line per connection

in metres.  What this module writes:

* Cell ``i`` (0-based) is id ``i + 1``; its coordinates are the cell centre, by default the
  site ``G.sites`` (``centers="sites"``), the node of the two-point flux on a PEBI grid;
  ``centers="centroids"`` gives the cell centroids.
* One connection per interior face, in face order, from ``G.neighbors[f, 0]`` to
  ``G.neighbors[f, 1]``; boundary faces are not connections (PFLOTRAN takes boundary
  faces from separate region files).  The point is the face centroid, the area the face
  area.  PFLOTRAN projects that point onto the line between the two cell centres for the
  upwind distance fraction: on a PEBI grid every point of a face projects to the same
  point, half way between the sites, so the face centroid is exact.
* 2D grids become a slab of ``thickness`` (default 1 m) at z = 0: volumes are areas times
  the thickness, areas face lengths times the thickness.
* z is elevation (``vertical="elevation"``, default), as PFLOTRAN's gravity assumes: grids
  whose z is depth (layered grids) are written at z = -depth.
* Numbers are written with the shortest text that reads back to the same float (Python's
  ``repr``), so a round trip is exact.

:func:`read_pflotran_uge` reads such a file into arrays; ``pebigrid.read`` of a ``.uge``
raises :class:`~pebigrid.errors.ReadError`, as the file holds no nodes or faces.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import OptionError, ReadError
from ..grid.core import Grid
from ..grid.vertical import in_vertical
from ._common import check_readable
from ..flow.connections import connections

__all__ = ["read", "read_pflotran_region", "read_pflotran_uge", "write",
           "write_pflotran_boundary", "write_pflotran_cells", "write_pflotran_uge"]


def write_pflotran_uge(grid: Grid, path: str | os.PathLike, *,
                       thickness: float | None = None,
                       centers: str | ArrayLike = "sites",
                       boundaries: Any = None, wells: Any = None,
                       vertical: str = "elevation") -> dict[str, Path]:
    """Write ``grid`` as a PFLOTRAN explicit unstructured grid (``.uge``) file, and
    optionally its boundary and well regions beside it.

    Parameters
    ----------
    grid : Grid
        2D or 3D.
    path : str or os.PathLike
        The file to write (overwritten).
    thickness : float, optional
        2D grids only: the slab thickness [m], default 1.
    centers : {"sites", "centroids"} or (num_cells, dim) array_like of float
        The cell coordinates; default the sites.
    boundaries : True or mapping of str to boundary selection, optional
        Boundary regions to write, each as ``<stem>_<name>.ex`` next to ``path``
        (:func:`write_pflotran_boundary`): a mapping from region name to the faces (any
        selection :meth:`~pebigrid.flow.connections.BoundaryFaces.where` takes: ``True``,
        segment labels, ``"top"``, ...), or ``True`` for one region ``boundary`` of all
        boundary faces.
    vertical : {"elevation", "depth", "as-is"}
        What the file's z means; default elevation, PFLOTRAN's own (its gravity points
        to -z): a grid whose z is depth (layered grids) is written at z = -depth, the
        right way up.  The region files follow.
    wells : True or sequence of WellCompletion, optional
        Well regions, each as ``<stem>_<well name>.txt`` (:func:`write_pflotran_cells`;
        characters other than letters, digits, ``_`` and ``-`` in a name become ``_``):
        the completions given, or ``True`` for those of the grid's own well paths
        (:func:`pebigrid.well_completions`).

    Returns
    -------
    dict of str to Path
        The region files written, by (cleaned) region name (empty without ``boundaries`` and
        ``wells``).  The PFLOTRAN input names each one, e.g.
        ``REGION west / FILE grid_west.ex / END`` for a boundary (used by a
        ``BOUNDARY_CONDITION``), ``REGION INJ1 / FILE grid_INJ1.txt / END`` for a well
        (used by a ``SOURCE_SINK``).

    Raises
    ------
    InvalidGridError
        If the grid has no sites (use ``centers="centroids"``) or a centre lies on the
        wrong side of a face.
    InvalidGeometryError
        For a bad thickness.
    OptionError
        For a bad boundary selection or region name.

    Examples
    --------
    >>> import os, tempfile
    >>> from pebigrid.builders.cartesian import cartesian_grid_2d
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = os.path.join(folder, "grid.uge")
    ...     _ = write_pflotran_uge(cartesian_grid_2d((2, 1), (2.0, 1.0)), path,
    ...                            thickness=3.0)
    ...     print(open(path).read())
    CELLS 2
    1 0.5 0.5 0.0 3.0
    2 1.5 0.5 0.0 3.0
    CONNECTIONS 1
    1 2 1.0 0.5 0.0 3.0
    <BLANKLINE>

    See Also
    --------
    read_pflotran_uge : read the file back as arrays.
    """
    own = grid
    grid = in_vertical(grid, vertical)
    conn = connections(grid, centers=centers, thickness=thickness)
    nc, m = grid.num_cells, conn.faces.size
    xyz = np.zeros((nc, 3))
    xyz[:, : grid.dim] = conn.centers
    fxyz = np.zeros((m, 3))
    fxyz[:, : grid.dim] = conn.face_centers
    cells = np.column_stack([np.arange(1, nc + 1), xyz, conn.volumes]).tolist()
    links = np.column_stack([conn.cells + 1, fxyz, conn.areas]).tolist()
    with open(path, "w", encoding="ascii", newline="\n") as f:
        f.write(f"CELLS {nc}\n")
        f.writelines(f"{int(i)} {x!r} {y!r} {z!r} {v!r}\n" for i, x, y, z, v in cells)
        f.write(f"CONNECTIONS {m}\n")
        f.writelines(f"{int(a)} {int(b)} {x!r} {y!r} {z!r} {s!r}\n"
                     for a, b, x, y, z, s in links)
    return _regions(own, Path(path), conn, boundaries, wells, thickness)


def _region_name(name: Any) -> str:
    """A region name fit for a file name and a REGION card: other characters than
    letters, digits, '_' and '-' become '_' (``well 0`` -> ``well_0``)."""
    text = "".join(ch if ch.isascii() and (ch.isalnum() or ch in "_-") else "_"
                   for ch in str(name))
    if not text.strip("_"):
        raise OptionError(f"a PFLOTRAN region needs a name with a letter or digit, got "
                          f"{str(name)!r}")
    return text


def _regions(grid: Grid, path: Path, conn, boundaries: Any, wells: Any,
             thickness: float | None) -> dict[str, Path]:
    """The region files: faces from ``conn`` (as written), wells completed on ``grid``
    (the grid's own coordinates; cells are the same either way)."""
    out: dict[str, Path] = {}
    if boundaries is not None and boundaries is not False:
        chosen = {"boundary": True} if boundaries is True else dict(boundaries)
        for name, which in chosen.items():
            key = _region_name(name)
            file = path.with_name(f"{path.stem}_{key}.ex")
            _write_faces(file, conn.boundary, conn.boundary.where(which), grid.dim)
            out[key] = file
    if wells is not None and wells is not False:
        if wells is True:
            from ..flow.wells import well_completions

            wells = well_completions(grid, thickness=thickness)
        for w in wells:
            key = _region_name(w.name)
            if key in out:
                raise OptionError(f"two regions are named {key!r}")
            file = path.with_name(f"{path.stem}_{key}.txt")
            write_pflotran_cells(file, w.cells)
            out[key] = file
    return out


def _write_faces(path: Path, bnd, chosen: NDArray, dim: int) -> None:
    pts = np.zeros((chosen.size, 3))
    pts[:, :dim] = bnd.points[chosen]
    rows = np.column_stack([bnd.cells[chosen] + 1, pts, bnd.areas[chosen]]).tolist()
    with open(path, "w", encoding="ascii", newline="\n") as f:
        f.write(f"CONNECTIONS {chosen.size}\n")
        f.writelines(f"{int(i)} {x!r} {y!r} {z!r} {a!r}\n" for i, x, y, z, a in rows)


def write_pflotran_boundary(grid: Grid, path: str | os.PathLike, boundary: Any = True, *,
                            thickness: float | None = None,
                            centers: str | ArrayLike = "sites",
                            vertical: str = "elevation") -> int:
    """Write boundary faces as a PFLOTRAN explicit face-set region file (``.ex``).

    The format PFLOTRAN reads for a ``REGION`` of an explicit unstructured grid::

        CONNECTIONS <number of faces>
        <cell id> <x> <y> <z> <area>        one line per face, cell ids 1-based

    The point is the foot of the perpendicular from the cell's centre (site) to the face
    plane, not the face centroid: PFLOTRAN takes the distance of a boundary connection
    as ``|point - centre|``, which is then the distance along the face normal, and the
    two-point flux of a linear field exact.  2D grids are a slab of ``thickness``.

    Parameters
    ----------
    grid : Grid
    path : str or os.PathLike
    boundary : bool, int, str or sequence
        The faces (:meth:`~pebigrid.flow.connections.BoundaryFaces.where`); default all.
    thickness : float, optional
        2D grids only: the slab thickness [m], default 1.
    centers : {"sites", "centroids"} or array_like
        As :func:`write_pflotran_uge`; the same as the grid's file.
    vertical : {"elevation", "depth", "as-is"}
        As :func:`write_pflotran_uge`; the same as the grid's file.

    Returns
    -------
    int
        The number of faces written.

    Examples
    --------
    >>> import os, tempfile
    >>> from pebigrid.builders.cartesian import cartesian_grid_2d
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = os.path.join(folder, "west.ex")
    ...     write_pflotran_boundary(cartesian_grid_2d((2, 2), (2.0, 2.0)), path, 3)
    ...     print(open(path).read())
    2
    CONNECTIONS 2
    1 0.0 0.5 0.0 1.0
    3 0.0 1.5 0.0 1.0
    <BLANKLINE>
    """
    bnd = connections(in_vertical(grid, vertical), centers=centers,
                      thickness=thickness).boundary
    chosen = bnd.where(boundary)
    _write_faces(Path(path), bnd, chosen, grid.dim)
    return int(chosen.size)


def write_pflotran_cells(path: str | os.PathLike, cells: ArrayLike) -> None:
    """Write a cell region file: one 1-based cell id per line (PFLOTRAN's format of a
    ``REGION`` read from a file by cell ids), e.g. the completed cells of a well for a
    ``SOURCE_SINK``.

    Examples
    --------
    >>> import os, tempfile
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     write_pflotran_cells(os.path.join(folder, "well.txt"), [4, 13])
    ...     print(open(os.path.join(folder, "well.txt")).read())
    5
    14
    <BLANKLINE>
    """
    ids = np.asarray(cells, dtype=np.int64).ravel()
    if ids.size == 0 or np.any(ids < 0):
        raise OptionError("a cell region needs at least one cell and no negative index")
    with open(path, "w", encoding="ascii", newline="\n") as f:
        f.writelines(f"{int(i) + 1}\n" for i in ids)


def read_pflotran_region(path: str | os.PathLike) -> dict[str, NDArray]:
    """Read a region file :func:`write_pflotran_boundary` or :func:`write_pflotran_cells`
    wrote: ``cells`` (0-based) and, for a face set, ``points`` (n, 3) and ``areas``.

    Raises
    ------
    ReadError
        If the file is missing or not one of the two formats.
    """
    p = check_readable(path)
    prefix = f"cannot read {str(p)!r} as a PFLOTRAN region"
    lines = [line for line in p.read_text(encoding="ascii", errors="replace").splitlines()
             if line.strip()]
    if lines and lines[0].split()[0].upper() == "CONNECTIONS":
        n = _header(lines[0], "CONNECTIONS", prefix, 1)
        rows = _table(lines[1:1 + n], 5, "a face", prefix, 2)
        if rows.shape[0] != n:
            raise ReadError(f"{prefix}: CONNECTIONS says {n} faces, the file has "
                            f"{rows.shape[0]}")
        return {"cells": rows[:, 0].astype(np.int64) - 1, "points": rows[:, 1:4],
                "areas": rows[:, 4]}
    try:
        ids = np.array([int(line.split()[0]) for line in lines], dtype=np.int64)
    except ValueError:
        raise ReadError(f"{prefix}: expected CONNECTIONS or one cell id per line") from None
    return {"cells": ids - 1}


def write(grid: Grid, path: str | os.PathLike, **options: Any) -> None:
    """Write ``grid`` as a ``.uge`` file: :func:`write_pflotran_uge` (same options)."""
    write_pflotran_uge(grid, path, **options)


def writer_for(path: str | os.PathLike):
    """The function whose options :func:`write` takes (for the up-front option check)."""
    return write_pflotran_uge


def _header(line: str, keyword: str, prefix: str, lineno: int) -> int:
    words = line.split()
    if len(words) != 2 or words[0].upper() != keyword or not words[1].isdigit():
        raise ReadError(f"{prefix}: line {lineno}: expected '{keyword} <count>', got "
                        f"{line.strip()[:60]!r}")
    return int(words[1])


def _table(lines: list[str], columns: int, what: str, prefix: str,
           lineno: int) -> NDArray[np.float64]:
    try:
        table = np.array([line.split() for line in lines], dtype=np.float64)
    except ValueError:
        for k, line in enumerate(lines):
            words = line.split()
            try:
                [float(w) for w in words]
            except ValueError:
                raise ReadError(f"{prefix}: line {lineno + k}: a {what} line must hold "
                                f"{columns} numbers, got {line.strip()[:60]!r}") from None
            if len(words) != columns:
                break
        else:  # pragma: no cover - numpy refused the table for another reason
            raise ReadError(f"{prefix}: corrupt {what} table") from None
        raise ReadError(f"{prefix}: line {lineno + k}: a {what} line must hold {columns} "
                        f"numbers, got {len(words)}") from None
    if table.size == 0:
        return table.reshape(0, columns)
    if table.ndim != 2 or table.shape[1] != columns:
        raise ReadError(f"{prefix}: every {what} line must hold {columns} numbers")
    return table


def read_pflotran_uge(path: str | os.PathLike) -> dict[str, NDArray]:
    """Read a PFLOTRAN explicit unstructured grid (``.uge``) file into arrays.

    The file holds no nodes or faces, so this gives arrays, not a
    :class:`~pebigrid.grid.Grid`.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    dict of ndarray
        ``ids`` (n,) int64 (the cell ids of the file, 1-based), ``centers`` (n, 3),
        ``volumes`` (n,), ``cells`` (m, 2) int64 (0-based positions of the connected
        cells in ``ids``), ``face_centers`` (m, 3) and ``areas`` (m,).  For a file
        :func:`write_pflotran_uge` wrote, position ``i`` is cell ``i`` and connection ``k``
        the ``k``-th interior face.

    Raises
    ------
    ReadError
        If the file is missing, the ``CELLS`` or ``CONNECTIONS`` header or a line is
        malformed, the counts disagree with the lines, ids repeat, or a connection names an
        unknown cell.

    Examples
    --------
    >>> import os, tempfile
    >>> from pebigrid.builders.cartesian import cartesian_grid_3d
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = os.path.join(folder, "grid.uge")
    ...     _ = write_pflotran_uge(cartesian_grid_3d((2, 2, 2), (1.0, 1.0, 1.0)), path)
    ...     uge = read_pflotran_uge(path)
    >>> uge["ids"].tolist(), uge["cells"].shape, round(float(uge["volumes"].sum()), 12)
    ([1, 2, 3, 4, 5, 6, 7, 8], (12, 2), 1.0)
    """
    p = check_readable(path)
    prefix = f"cannot read {str(p)!r} as a PFLOTRAN .uge file"
    try:
        text = p.read_text(encoding="ascii", errors="replace")
    except OSError as err:
        raise ReadError(f"{prefix}: {err}") from err
    numbered = [(k + 1, line) for k, line in enumerate(text.splitlines())
                if line.strip() and not line.lstrip().startswith(("#", "!"))]
    if not numbered:
        raise ReadError(f"{prefix}: the file is empty (expected 'CELLS <count>')")
    lineno, first = numbered[0]
    nc = _header(first, "CELLS", prefix, lineno)
    if len(numbered) < nc + 2:
        raise ReadError(f"{prefix}: CELLS announces {nc} cells, but the file ends after "
                        f"{max(len(numbered) - 1, 0)} lines (no CONNECTIONS header)")
    cell_lines = [line for _, line in numbered[1: nc + 1]]
    table = _table(cell_lines, 5, "CELLS", prefix, numbered[1][0] if nc else lineno)
    hline, header = numbered[nc + 1]
    m = _header(header, "CONNECTIONS", prefix, hline)
    conn = numbered[nc + 2:]
    if len(conn) != m:
        raise ReadError(f"{prefix}: CONNECTIONS announces {m} connections, the file has "
                        f"{len(conn)} lines after it")
    links = _table([line for _, line in conn], 6, "CONNECTIONS", prefix,
                   conn[0][0] if conn else hline)

    ids = table[:, 0]
    id_pairs = links[:, :2]
    for what, arr in (("cell id", ids), ("connection cell id", id_pairs)):
        if np.any(arr != np.round(arr)):
            raise ReadError(f"{prefix}: every {what} must be an integer")
    ids = ids.astype(np.int64)
    id_pairs = id_pairs.astype(np.int64).reshape(-1, 2)
    order = np.argsort(ids, kind="stable")
    sorted_ids = ids[order]
    dup = np.flatnonzero(sorted_ids[1:] == sorted_ids[:-1])
    if dup.size:
        raise ReadError(f"{prefix}: cell id {sorted_ids[dup[0]]} appears twice")
    pos = np.minimum(np.searchsorted(sorted_ids, id_pairs), max(nc - 1, 0))
    found = sorted_ids[pos] == id_pairs if nc else np.zeros(id_pairs.shape, bool)
    if not found.all():
        k = int(np.flatnonzero(~found.all(axis=1))[0])
        bad = id_pairs[k][~found[k]][0]
        raise ReadError(f"{prefix}: line {conn[k][0]}: connection to an unknown cell id "
                        f"{bad}")
    return {
        "ids": ids,
        "centers": table[:, 1:4].copy(),
        "volumes": table[:, 4].copy(),
        "cells": order[pos].astype(np.int64) if nc else np.zeros((0, 2), np.int64),
        "face_centers": links[:, 2:5].copy(),
        "areas": links[:, 5].copy(),
    }


def read(path: str | os.PathLike) -> Grid:
    """Refuse to read a Grid from a ``.uge`` file, which holds no nodes or faces.

    Raises
    ------
    ReadError
        Always (after checking the file exists), naming :func:`read_pflotran_uge`.
    """
    p = check_readable(path)
    raise ReadError(
        f"cannot read {str(p)!r} as a grid: a PFLOTRAN .uge file holds cells and "
        f"connections, not the nodes and faces of a grid; use "
        f"pebigrid.read_pflotran_uge(path) for them as arrays")
