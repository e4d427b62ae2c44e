"""TOUGH2 / TOUGH3 ``MESH`` files: ELEME and CONNE blocks in TOUGH's fixed-width format.

A file named ``MESH`` (any case) or ending in ``.mesh`` is this format for
:func:`pebigrid.write`.  The writer is ours, not toughio's: toughio's mesh writer accepts only
tetrahedra, pyramids, wedges and hexahedra, caps six connections per cell and measures the
distances from vertex means, which loses the orthogonality of a PEBI grid.  toughio reads
what we write (``toughio.read_input(path, file_format="tough")``, checked in the tests).

Records
-------
``ELEME`` (one line per cell, in cell order; columns are 1-based, as in the TOUGH manuals)::

    1-5   element name            16-20  material (MA1, MA2)    21-30  volume VOLX [m^3]
    51-60 X   61-70 Y   71-80 Z   cell centre [m]   (NSEQ, NADD, AHTX, PMX left blank)

``CONNE`` (one line per interior face, in face order)::

    1-10  the two element names   26-30  ISOT   31-40 D1   41-50 D2 [m]
    51-60 interface area AREAX [m^2]   61-70 gravity cosine BETAX

Geometry
--------
* Cell centres are the sites ``G.sites`` (``centers="sites"``, default): D1 and D2 are the
  distances of the two sites to the face plane (line in 2D) along the face normal, exact on
  a PEBI grid, where they sum to the distance between the sites.  ``centers="centroids"``
  measures from the cell centroids instead (for grids without sites).  The ELEME
  coordinates are the same centres.
* The first element of a connection is ``G.neighbors[f, 0]``, the second
  ``G.neighbors[f, 1]``; the face normal points from the first to the second.  Boundary
  faces are not connections; a cell may have any number of connections (TOUGH has no limit
  of six).
* ISOT, the permeability index (PER(ISOT) of the material), is the axis the face normal is
  most aligned with: 1 for x, 2 for y, 3 for z.  In a 2D vertical section the y axis is
  then index 2: give the vertical permeability as PER(2).
* BETAX is the cosine of the angle between the normal (from the first element to the
  second) and gravity, ``n . g / |g|``, positive when the first element lies above the
  second, as TOUGH defines it.  3D grids: ``gravity=(0, 0, -1)`` by default (z is
  elevation, as in TOUGH), ``(0, 0, 1)`` for grids that say their z is depth
  (``G.info["vertical"] == "depth"``: layered grids); pass ``gravity=`` to choose.  2D grids are
  horizontal by default (BETAX = 0); pass ``gravity=(0, -1)`` for a vertical x-y section.
* 2D grids become a slab of ``thickness`` (default 1 m): volumes are areas times the
  thickness, interface areas face lengths times the thickness, and the centres are written
  as (x, y, 0).
* The ELEME z is elevation (``vertical="elevation"``, default): grids whose z is depth
  (layered grids) are written at z = -depth.
* Numbers are written in 10-character fields, a blank and then as many significant digits
  as 9 characters hold (6 to 8 for most values, e.g. ``0.0500000``, ``1.23456e5``,
  ``-1.235e-5``), rounded.

Element names
-------------
Five characters by default, TOUGH2's classic "3 characters + 2 digits": element ``i``
(0-based) is named ``L A A D D`` with ``D D = i mod 100`` as two digits (zero-padded), and
``i // 100`` written with a letter ``L`` (A-Z) as the most significant digit and two
characters ``A`` from ``0-9A-Z``: 26 x 36 x 36 x 100 = 3,369,600 unique names
(``A0000``, ``A0001``, ..., ``A0099``, ``A0100``, ..., ``ZZZ99``).  Only upper-case letters
and digits, no blanks; the first character is always a letter, which is also how readers
(toughio among them) tell the name from the number columns that follow it.  As digits sort
before letters in ASCII, the names sort in cell order (so they are unique by construction),
and cell ``i`` of the grid is element ``i`` of the file.

Larger grids need the longer names TOUGH3 accepts with ``MOP2(2) = 6 ... 9``: the same
scheme with ``name_length - 3`` digits, so 10 times as many names per extra character.
``name_length=None`` (default) picks 5 when the grid fits and otherwise the shortest length
that does, with a warning that the TOUGH3 input needs ``MOP2(2)``.  With longer names the
columns after the names shift as TOUGH3 expects (material still in 16-20, ISOT in 26-30).

Reading
-------
:func:`read_tough_mesh` returns the ELEME and CONNE data as a dict of arrays.  A MESH holds
no nodes or faces, so it cannot give back a :class:`~pebigrid.grid.Grid`:
``pebigrid.read`` of a MESH file raises :class:`~pebigrid.errors.ReadError` saying so.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import (InvalidGeometryError, InvalidGridError, OptionError, ReadError,
                      WriteError)
from ..grid.core import Grid
from ..grid.vertical import in_vertical
from ._common import check_readable
from ..flow.connections import connections
from ..flow.wells import per_well

__all__ = ["element_names", "max_elements", "read", "read_tough_mesh", "write",
           "write_tough_gener", "write_tough_mesh"]

_LETTERS = "ABCDEFGHIJKLMNOPQRSTUVWXYZ"
_ALNUM = "0123456789" + _LETTERS
_WIDTH = 10  # characters of every number field


def max_elements(name_length: int = 5) -> int:
    """How many unique element names of ``name_length`` characters the scheme has.

    Examples
    --------
    >>> max_elements(5), max_elements(6)
    (3369600, 33696000)
    """
    _check_name_length(name_length)
    return len(_LETTERS) * len(_ALNUM) ** 2 * 10 ** (name_length - 3)


def _check_name_length(name_length: int) -> None:
    if not isinstance(name_length, (int, np.integer)) or not 5 <= name_length <= 9:
        raise OptionError(
            f"name_length must be an integer from 5 to 9 (TOUGH3's MOP2(2)), got "
            f"{name_length!r}")


def element_names(num_elements: int, name_length: int = 5) -> NDArray[np.str_]:
    """The element names of cells ``0 ... num_elements - 1`` (see the module docstring).

    Parameters
    ----------
    num_elements : int
    name_length : int
        5 (TOUGH2, TOUGH3) to 9 (TOUGH3 with ``MOP2(2) = name_length``).

    Returns
    -------
    (num_elements,) ndarray of str
        Unique names of exactly ``name_length`` characters.

    Raises
    ------
    InvalidGeometryError
        If there are more elements than names of that length (:func:`max_elements`).

    Examples
    --------
    >>> element_names(3).tolist(), element_names(3601)[[100, 3600]].tolist()
    (['A0000', 'A0001', 'A0002'], ['A0100', 'A1000'])
    >>> str(element_names(max_elements())[-1])
    'ZZZ99'
    """
    _check_name_length(name_length)
    n = int(num_elements)
    if n > max_elements(name_length):
        raise InvalidGeometryError(
            f"{n} cells need more than the {max_elements(name_length)} unique "
            f"{name_length}-character TOUGH element names; pass a larger name_length (up to "
            f"9, TOUGH3's MOP2(2))")
    alnum = np.frombuffer(_ALNUM.encode("ascii"), dtype=np.uint8)
    chars = np.empty((n, name_length), dtype=np.uint8)
    q = np.arange(n, dtype=np.int64)
    for k in range(name_length - 1, 2, -1):  # the digits, least significant last
        q, r = np.divmod(q, 10)
        chars[:, k] = alnum[r]
    q, r = np.divmod(q, len(_ALNUM))
    chars[:, 2] = alnum[r]
    q, r = np.divmod(q, len(_ALNUM))
    chars[:, 1] = alnum[r]
    chars[:, 0] = alnum[10 + q]  # a letter: A = alnum[10]
    return chars.view(f"S{name_length}").ravel().astype(f"<U{name_length}")


# --------------------------------------------------------------------------- numbers
def format_fields(values: ArrayLike, width: int = _WIDTH) -> list[str]:
    """Each value as a string of exactly ``width`` characters: a blank, then the number as
    precisely as ``width - 1`` characters allow.

    Fixed or scientific notation, whichever keeps more significant digits, rounded; the
    exponent is written as short as Fortran reads it (``1.23456e5``, ``1.2346e-5``).  The
    leading blank keeps neighbouring fields apart for the eye and for free-format readers.

    Examples
    --------
    >>> format_fields([0.05, -1.0, 123456.789, 1.234567e-5, 0.0, 9.9999999999])
    [' 0.0500000', ' -1.000000', ' 123456.79', ' 1.2346e-5', '       0.0', ' 10.000000']
    """
    field = width
    width -= 1
    x = np.asarray(values, dtype=np.float64).ravel()
    if not np.all(np.isfinite(x)):
        raise WriteError("cannot write NaN or infinite numbers to a TOUGH file")
    out = np.empty(x.size, dtype=object)
    a = np.abs(x)
    zero = a == 0
    neg = (x < 0).astype(np.int64)
    with np.errstate(divide="ignore"):
        e = np.floor(np.log10(np.where(zero, 1.0, a))).astype(np.int64)
    int_digits = np.maximum(e + 1, 1)
    decimals = width - neg - int_digits - 1
    sig_fixed = np.where(e >= 0, int_digits + decimals, decimals + e + 1)
    exp_len = (e < 0) + np.where(np.abs(e) >= 100, 3, np.where(np.abs(e) >= 10, 2, 1))
    fraction = width - neg - 3 - exp_len
    fixed = (decimals >= 0) & (sig_fixed >= fraction + 1)
    out[zero] = "0.0"
    digits = np.where(fixed, decimals, fraction)
    todo = ~zero
    for _ in range(4):  # rounding up may add a digit (9.99... -> 10.0): retry shorter
        for use_fixed in (True, False):
            idx = np.flatnonzero(todo & (fixed == use_fixed))
            for d in np.unique(digits[idx]):
                group = idx[digits[idx] == d]
                if d < 0:
                    raise WriteError(
                        f"cannot write {x[group[0]]!r} in {width} characters")
                vals = x[group].tolist()
                if use_fixed:
                    strs = [format(v, f"#.{d}f") for v in vals]  # '#': keep the point
                else:
                    strs = []
                    for v in vals:
                        mant, ex = format(v, f".{d}e").split("e")
                        strs.append(f"{mant}e{int(ex)}")
                out[group] = strs
        lengths = np.fromiter((len(s) for s in out), dtype=np.int64, count=x.size)
        todo = lengths > width
        if not todo.any():
            break
        # one digit less; a fixed number without decimals left goes scientific
        to_sci = todo & fixed & (digits == 0)
        fixed = fixed & ~to_sci
        digits = np.where(to_sci, fraction, np.where(todo, digits - 1, digits))
    else:  # pragma: no cover - a few retries always suffice
        raise WriteError(f"cannot write {x[todo][0]!r} in {width} characters")
    return [s.rjust(field) for s in out]


# --------------------------------------------------------------------------- writing
def _materials(material: str | int | Sequence | NDArray, num_cells: int) -> list[str]:
    """The 5-character material field of every cell."""
    arr = np.asarray(material, dtype=object)
    if arr.ndim == 0:
        arr = np.full(num_cells, arr.item(), dtype=object)
    if arr.shape != (num_cells,):
        raise OptionError(
            f"material must be one name or one per cell ({num_cells}), got shape {arr.shape}")
    fields: dict[Any, str] = {}
    for value in dict.fromkeys(arr.tolist()):
        if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
            if not 0 < value < 100000:
                raise InvalidGeometryError(
                    f"a material index must lie in 1 ... 99999, got {value}")
            fields[value] = f"{int(value):>5d}"
        elif isinstance(value, str):
            if not 0 < len(value) <= 5 or not value.isascii() or not value.isprintable() \
                    or value[0] == " ":
                raise InvalidGeometryError(
                    f"a TOUGH material name has 1 to 5 printable ASCII characters and does "
                    f"not start with a blank, got {value!r}")
            fields[value] = f"{value:<5}"
        else:
            raise InvalidGeometryError(
                f"a material is a name (str) or an index (int), got {value!r}")
    return [fields[v] for v in arr.tolist()]


def _boundary_materials(material: str | int | Mapping, segments: NDArray) -> list[str]:
    """The material field of every boundary element, from one material or per segment."""
    if isinstance(material, Mapping):
        missing = sorted(set(np.unique(segments).tolist()) - set(material))
        if missing:
            raise OptionError(
                f"boundary_material gives no material for boundary segment(s) {missing}")
        per = np.array([material[s] for s in segments.tolist()], dtype=object)
        return _materials(per, segments.size) if segments.size else []
    return _materials(material, segments.size) if segments.size else []


def _gravity(gravity: ArrayLike | None, dim: int, info: dict | None = None
             ) -> NDArray[np.float64] | None:
    if gravity is None:
        if dim != 3:
            return None
        down = 1.0 if (info or {}).get("vertical") == "depth" else -1.0
        return np.array([0.0, 0.0, down])
    g = np.asarray(gravity, dtype=np.float64)
    if g.shape != (dim,) or not np.all(np.isfinite(g)) or not np.any(g != 0):
        raise OptionError(
            f"gravity must be a nonzero direction of {dim} finite components, got "
            f"{np.asarray(gravity).tolist()}")
    return g / np.linalg.norm(g)


def write_tough_mesh(grid: Grid, path: str | os.PathLike, *,
                     material: str | int | Sequence | NDArray = "ROCK1",
                     thickness: float | None = None, centers: str | ArrayLike = "sites",
                     gravity: ArrayLike | None = None,
                     name_length: int | None = None, boundary: Any = None,
                     boundary_material: str | int | Mapping = "BOUND",
                     boundary_volume: float = 1e50,
                     boundary_distance: float = 1e-9,
                     vertical: str = "elevation") -> NDArray[np.str_]:
    """Write ``grid`` as a TOUGH2/TOUGH3 ``MESH`` file (ELEME and CONNE blocks).

    Parameters
    ----------
    grid : Grid
        2D or 3D.
    path : str or os.PathLike
        The file to write, usually named ``MESH``; overwritten.
    material : str or int, or (num_cells,) sequence of str or int
        Material of every cell (a ROCKS name of up to 5 characters, or a ROCKS index),
        default ``"ROCK1"``.
    thickness : float, optional
        2D grids only: the slab thickness [m], default 1.
    centers : {"sites", "centroids"} or (num_cells, dim) array_like of float
        Where the nodal distances are measured from and the ELEME coordinates; default the
        sites (exact on a PEBI grid).
    gravity : (dim,) array_like of float, optional
        Direction of gravity in the grid's coordinates, for BETAX: default ``(0, 0, 1)``
        for grids whose z is depth (``grid.info["vertical"] == "depth"``: layered grids,
        as MRST), else ``(0, 0, -1)`` in 3D; none in 2D (BETAX = 0).
    name_length : int, optional
        Characters of the element names, 5 to 9 (see the module docstring); default 5 if
        the grid has at most 3,369,600 cells, else the shortest that suffices.
    boundary : bool, int, str or sequence, optional
        Boundary faces that get a *boundary element* each, where TOUGH holds the
        boundary condition (see :meth:`~pebigrid.flow.connections.BoundaryFaces.where`:
        ``True`` for all, segment labels, ``"top"``, ``"bottom"``, ``"sides"``); default
        none (closed boundary).  A boundary element lies on its face, at the foot of the
        perpendicular from the cell's centre (so the two-point flux to it is exact for a
        linear field), and is connected to its cell only: D1 the centre's distance to the
        face, D2 ``boundary_distance``, AREAX the face area.  The boundary elements follow
        the cells, named on from the last cell (cell ``i`` stays element ``i``).
    boundary_material : str or int, or mapping of segment label to str or int
        ROCKS name (or index) of the boundary elements, default ``"BOUND"``; a mapping
        gives each boundary segment its own (a label missing from it is an error).
    boundary_volume : float
        Volume of every boundary element [m^3], default 1e50: TOUGH keeps the state of
        such an element constant (Dirichlet).  ``0`` makes them *inactive* instead (TOUGH
        treats the elements after the first of zero volume as inactive), which needs them
        last, as they are.
    boundary_distance : float
        D2 of the boundary connections [m], default 1e-9: the state is given on the face.
    vertical : {"elevation", "depth", "as-is"}
        What the ELEME z coordinates mean; default elevation (TOUGH's z points up): a
        grid whose z is depth (layered grids) gets z = -depth.  BETAX does not change (it
        is the same physical direction either way).

    Returns
    -------
    ndarray of str
        The element names: of every cell, in cell order, then of the boundary elements
        in the order of ``connections(grid).boundary.where(boundary)``.

    Raises
    ------
    InvalidGridError
        If the grid has no sites (use ``centers="centroids"``) or a centre lies on the
        wrong side of a face.
    InvalidGeometryError
        For a bad thickness, material, gravity or name length.
    OptionError
        For a boundary selection no face matches, or a bad boundary volume or distance.

    Warns
    -----
    UserWarning
        If the names need more than 5 characters (set TOUGH3's ``MOP2(2)``).

    Examples
    --------
    >>> import os, tempfile
    >>> from pebigrid.builders.cartesian import cartesian_grid_2d
    >>> g = cartesian_grid_2d((2, 1), (2.0, 1.0))
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     names = write_tough_mesh(g, os.path.join(folder, "MESH"), thickness=10.0)
    ...     print(open(os.path.join(folder, "MESH")).read())  # doctest: +NORMALIZE_WHITESPACE
    ELEME----1----*----2----*----3----*----4----*----5----*----6----*----7----*----8
    A0000          ROCK1 10.000000                     0.5000000 0.5000000       0.0
    A0001          ROCK1 10.000000                     1.5000000 0.5000000       0.0
    <BLANKLINE>
    CONNE----1----*----2----*----3----*----4----*----5----*----6----*----7----*----8
    A0000A0001                   1 0.5000000 0.5000000 10.000000       0.0
    <BLANKLINE>

    See Also
    --------
    read_tough_mesh : read the file back as arrays.
    """
    g = _gravity(gravity, grid.dim, grid.info)
    shown = in_vertical(grid, vertical)
    if shown is not grid and g is not None:  # mirrored in z: so is gravity
        g = g * [1.0, 1.0, -1.0]
    grid = shown
    conn = connections(grid, centers=centers, thickness=thickness)
    nc = grid.num_cells
    bnd = conn.boundary
    chosen = bnd.where(boundary)
    for what, value in (("boundary_volume", boundary_volume),
                        ("boundary_distance", boundary_distance)):
        if not np.isfinite(value) or value < 0 or (what == "boundary_distance"
                                                   and value == 0):
            raise OptionError(f"{what} must be a finite number >= 0 (> 0 for the "
                              f"distance), got {value!r}")
    if chosen.size and np.any(bnd.distances[chosen] <= 0):
        k = int(chosen[np.flatnonzero(bnd.distances[chosen] <= 0)[0]])
        raise InvalidGridError(
            f"the centre of cell {int(bnd.cells[k])} lies outside its boundary face "
            f"{int(bnd.faces[k])}: no boundary connection can be written for it; use "
            f"centers='centroids'")
    ne = nc + chosen.size
    if name_length is None:
        name_length = 5
        while name_length < 9 and ne > max_elements(name_length):
            name_length += 1
        if name_length > 5:
            warnings.warn(
                f"{ne} elements need {name_length}-character TOUGH element names: set "
                f"MOP2(2) = {name_length} in the TOUGH3 input (TOUGH2 reads 5 only)",
                UserWarning, stacklevel=2)
    names = element_names(ne, name_length)
    mats = _materials(material, nc) + _boundary_materials(
        boundary_material, bnd.segment[chosen])

    centres = np.zeros((ne, 3))
    centres[:nc, : grid.dim] = conn.centers
    centres[nc:, : grid.dim] = bnd.points[chosen]
    vol = format_fields(np.concatenate([conn.volumes,
                                        np.full(chosen.size, float(boundary_volume))]))
    xyz = format_fields(centres)
    x, y, z = xyz[0::3], xyz[1::3], xyz[2::3]
    gap = " " * (15 - name_length)
    blank = " " * (2 * _WIDTH)  # AHTX, PMX
    eleme = [f"{n}{gap}{m}{v}{blank}{a}{b}{c}" for n, m, v, a, b, c
             in zip(names.tolist(), mats, vol, x, y, z)]

    # the interior connections, then one from each boundary face's cell to its element
    normals = np.concatenate([conn.normals, bnd.normals[chosen]])
    cells = np.concatenate([conn.cells, np.column_stack(
        [bnd.cells[chosen], nc + np.arange(chosen.size)])]).astype(np.int64)
    dist = np.concatenate([conn.distances, np.column_stack(
        [bnd.distances[chosen], np.full(chosen.size, float(boundary_distance))])])
    areas = np.concatenate([conn.areas, bnd.areas[chosen]])
    isot = np.argmax(np.abs(normals), axis=1) + 1
    beta = normals @ g if g is not None else np.zeros(len(normals))
    beta = np.where(np.abs(beta) < 1e-12, 0.0, beta)  # exactly horizontal: no '-1.2e-17'
    nums = format_fields(np.column_stack([dist, areas, beta]))
    d1, d2, area, cos = nums[0::4], nums[1::4], nums[2::4], nums[3::4]
    first = names[cells[:, 0]].tolist()
    second = names[cells[:, 1]].tolist()
    gap = " " * (25 - 2 * name_length)
    conne = [f"{a}{b}{gap}{i:>5d}{p}{q}{s}{t}" for a, b, i, p, q, s, t
             in zip(first, second, isot.tolist(), d1, d2, area, cos)]

    ruler = "----1----*----2----*----3----*----4----*----5----*----6----*----7----*----8"
    with open(path, "w", encoding="ascii", newline="\n") as f:
        f.write(f"ELEME{ruler}\n")
        f.write("\n".join(eleme))
        f.write(f"\n\nCONNE{ruler}\n")
        f.write("\n".join(conne))
        f.write("\n\n")
    return names


# --------------------------------------------------------------------------- wells
def _source_names(wells: list) -> list[list[str]]:
    """5-character source names: the well's first three letters or digits and the
    completion's number in two digits (``INJ00``, ``INJ01``); the ``A0000`` scheme of the
    element names when those would not be unique (long wells, like prefixes)."""
    named = []
    for w in wells:
        stem = "".join(ch for ch in w.name.upper() if ch.isascii() and ch.isalnum())[:3]
        named.append([f"{stem:W<3}{j:02d}" for j in range(w.cells.size)])
    flat = [n for names in named for n in names]
    if all(w.cells.size <= 100 for w in wells) and len(set(flat)) == len(flat):
        return named
    generic = element_names(len(flat)).tolist()
    out, k = [], 0
    for w in wells:
        out.append(generic[k:k + w.cells.size])
        k += w.cells.size
    return out


def write_tough_gener(path: str | os.PathLike, completions: Sequence, names: ArrayLike, *,
                      rate: Any = None, pressure: Any = None, enthalpy: Any = None,
                      generation_type: str = "MASS") -> int:
    """Write the ``GENER`` block of wells, one record per completed cell.

    A well is either *rate-controlled* (``rate`` [kg/s], > 0 injects, < 0 produces): its
    rate is shared among its cells in proportion to their well indices, as a well in a
    homogeneous formation takes fluid, written as ``generation_type`` records (``MASS``,
    ``COM1``, ``WATE``, ``HEAT`` [W], ...) with GX the cell's share and EX the specific
    enthalpy of injected fluid; or *on deliverability* (``pressure`` [Pa], the flowing
    bottom-hole pressure): ``DELV`` records with GX the cell's productivity index, that is
    its Peaceman well index [m^3] (TOUGH multiplies it by the mobility and density), and
    EX the pressure.

    Columns (1-based): element 1-5 (longer names shift the rest), source name 6-10, type
    36-39, GX 41-50, EX 51-60.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write (overwritten): a ``GENER`` block to paste in, or include in, a
        TOUGH input file.
    completions : sequence of WellCompletion
        From :func:`pebigrid.well_completions` on the grid the ``MESH`` was written from.
    names : array_like of str
        The element names :func:`write_tough_mesh` returned (cell ``i`` is ``names[i]``).
    rate, pressure, enthalpy : float, sequence of float, or mapping of well name to float
        For all wells, one per well (``None`` where not set), or by well name; every well
        has exactly one of ``rate`` and ``pressure``.
    generation_type : str
        TOUGH's TYPE of the rate records, up to 4 characters, default ``"MASS"``.

    Returns
    -------
    int
        The number of GENER records written.

    Raises
    ------
    OptionError
        If a well has both or neither of rate and pressure, a value is not a finite
        number, a mapping names an unknown well, a well has no cells or a zero total well
        index, or a cell is not among ``names``.

    Examples
    --------
    >>> import os, tempfile
    >>> from pebigrid.builders.cartesian import cartesian_grid_3d
    >>> from pebigrid.flow.wells import well_completions, vertical_well
    >>> g = cartesian_grid_3d((3, 3, 2), (300.0, 300.0, 20.0))
    >>> w = well_completions(g, [vertical_well(g, (150, 150))], names=["INJ"],
    ...                      permeability=1e-13)
    >>> with tempfile.TemporaryDirectory() as d:
    ...     names = write_tough_mesh(g, os.path.join(d, "MESH"))
    ...     _ = write_tough_gener(os.path.join(d, "GENER"), w, names, rate=2.0,
    ...                           enthalpy=1e5)
    ...     print(open(os.path.join(d, "GENER")).read())  # doctest: +NORMALIZE_WHITESPACE
    GENER----1----*----2----*----3----*----4----*----5----*----6----*----7----*----8
    A0013INJ00                         MASS  1.0000000 100000.00
    A0004INJ01                         MASS  1.0000000 100000.00
    <BLANKLINE>
    <BLANKLINE>
    """
    wells = list(completions)
    names = np.asarray(names)
    rates = per_well(rate, wells, "rate")
    pressures = per_well(pressure, wells, "pressure")
    enthalpies = per_well(enthalpy, wells, "enthalpy")
    kind = str(generation_type).upper()
    if not 1 <= len(kind) <= 4 or not kind.isascii() or not kind.isprintable():
        raise OptionError(f"generation_type has 1 to 4 characters, got {generation_type!r}")
    sources = _source_names(wells)
    lines = []
    for w, q, p, h, src in zip(wells, rates, pressures, enthalpies, sources):
        if (q is None) == (p is None):
            raise OptionError(
                f"well {w.name!r} needs exactly one of rate and pressure, got "
                f"{'both' if q is not None else 'neither'}")
        if w.cells.size == 0:
            raise OptionError(f"well {w.name!r} has no completed cells")
        if np.any(w.cells >= names.size):
            raise OptionError(
                f"well {w.name!r} completes cell {int(w.cells.max())}, beyond the "
                f"{names.size} element names given")
        wi = np.asarray(w.well_index, dtype=np.float64)
        if q is not None:
            total = wi.sum()
            if not total > 0:
                raise OptionError(f"well {w.name!r} has a zero total well index")
            gx, ex, t = q * wi / total, h, kind
        else:
            gx, ex, t = wi, p, "DELV"
        gx_s = format_fields(gx)
        ex_s = format_fields(np.full(w.cells.size, ex)) if ex is not None \
            else [" " * _WIDTH] * w.cells.size
        for c, sname, g_s, e_s in zip(w.cells.tolist(), src, gx_s, ex_s):
            lines.append(f"{names[c]}{sname}{' ' * 25}{t:<4} {g_s}{e_s}".rstrip())
    ruler = "----1----*----2----*----3----*----4----*----5----*----6----*----7----*----8"
    with open(path, "w", encoding="ascii", newline="\n") as f:
        f.write(f"GENER{ruler}\n")
        f.write("".join(f"{line}\n" for line in lines))
        f.write("\n")
    return len(lines)


def write(grid: Grid, path: str | os.PathLike, **options: Any) -> None:
    """Write ``grid`` as a TOUGH ``MESH`` file: :func:`write_tough_mesh` (same options)."""
    write_tough_mesh(grid, path, **options)


def writer_for(path: str | os.PathLike):
    """The function whose options :func:`write` takes (for the up-front option check)."""
    return write_tough_mesh


# --------------------------------------------------------------------------- reading
def _number(text: str) -> float:
    """A Fortran real: ``1.5``, ``1.5e-3``, ``1.5D-3``, ``1.5-3`` (exponent without E)."""
    s = text.strip().replace("d", "e").replace("D", "e")
    try:
        return float(s)
    except ValueError:
        for k in range(len(s) - 1, 0, -1):
            if s[k] in "+-" and s[k - 1] not in "eE":
                return float(f"{s[:k]}e{s[k:]}")
        raise


def _columns(lines: list[str], start: int, stop: int, what: str, prefix: str,
             first_line: int) -> NDArray[np.float64]:
    """The numbers in columns ``start:stop`` of every line (NaN where blank)."""
    fields = [line[start:stop] for line in lines]
    try:
        return np.array(fields, dtype="S").astype(np.float64)
    except ValueError:
        out = np.full(len(fields), np.nan)
        for k, s in enumerate(fields):
            if s.strip():
                try:
                    out[k] = _number(s)
                except ValueError:
                    raise ReadError(f"{prefix}: line {first_line + k}: {what} must be a "
                                    f"number, got {s.strip()!r}") from None
        return out


def _block(lines: list[str], keyword: str) -> tuple[int, list[str]]:
    """Line number (1-based) of the first record of ``keyword`` and its records."""
    for k, line in enumerate(lines):
        if line.startswith(keyword):
            out = []
            for record in lines[k + 1:]:
                if not record.strip() or record.startswith("+++"):
                    break
                out.append(record)
            return k + 2, out
    return 0, []


def _name_length(record: str) -> int:
    """Name length from the first record: 5, plus every digit that follows position 5."""
    n = 5
    while n < 9 and n < len(record) and record[n].isdigit():
        n += 1
    return n


def read_tough_mesh(path: str | os.PathLike, *,
                    name_length: int | None = None) -> dict[str, NDArray]:
    """Read the ELEME and CONNE blocks of a TOUGH ``MESH`` file (or of a TOUGH input file).

    A MESH holds no nodes or faces, so this gives arrays, not a
    :class:`~pebigrid.grid.Grid`.

    Parameters
    ----------
    path : str or os.PathLike
    name_length : int, optional
        Characters of the element names (5 to 9); by default 5 plus the digits that follow
        the first name, as TOUGH3 (and toughio) tell it.

    Returns
    -------
    dict of ndarray
        ``names`` (n,) str, ``materials`` (n,) str (stripped), ``volumes`` (n,),
        ``centers`` (n, 3) (NaN where not given), and for the connections ``cells``
        (m, 2) int64 (0-based positions in ``names``), ``isot`` (m,) int64,
        ``distances`` (m, 2), ``areas`` (m,), ``gravity_cosines`` (m,) (NaN where blank).
        For a file :func:`write_tough_mesh` wrote, element ``i`` is cell ``i`` and
        connection ``k`` the ``k``-th interior face of the grid.

    Raises
    ------
    ReadError
        If the file is missing, has no ELEME block, a number cannot be read, two elements
        share a name or a connection names an unknown element.

    Examples
    --------
    >>> import os, tempfile
    >>> from pebigrid.builders.cartesian import cartesian_grid_3d
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = os.path.join(folder, "MESH")
    ...     _ = write_tough_mesh(cartesian_grid_3d((3, 2, 1), (3.0, 2.0, 1.0)), path)
    ...     mesh = read_tough_mesh(path)
    >>> mesh["names"].size, mesh["cells"].shape, mesh["isot"].tolist()
    (6, (7, 2), [1, 1, 1, 1, 2, 2, 2])
    """
    p = check_readable(path)
    prefix = f"cannot read {str(p)!r} as a TOUGH MESH file"
    try:
        lines = p.read_text(encoding="ascii", errors="replace").splitlines()
    except OSError as err:
        raise ReadError(f"{prefix}: {err}") from err
    start, eleme = _block(lines, "ELEME")
    if not start:
        raise ReadError(f"{prefix}: no ELEME block (expected a line starting with 'ELEME')")
    if name_length is None:
        name_length = _name_length(eleme[0]) if eleme else 5
    elif not isinstance(name_length, int) or not 5 <= name_length <= 9:
        raise ReadError(f"{prefix}: name_length must be 5 to 9, got {name_length!r}")
    L = name_length
    names = np.array([line[:L] for line in eleme], dtype=f"<U{L}")
    materials = np.array([line[15:20].strip() for line in eleme], dtype="<U5")
    volumes = _columns(eleme, 20, 30, "the volume (columns 21-30)", prefix, start)
    centers = np.column_stack([
        _columns(eleme, a, a + 10, f"a coordinate (columns {a + 1}-{a + 10})", prefix, start)
        for a in (50, 60, 70)]) if eleme else np.zeros((0, 3))

    order = np.argsort(names, kind="stable")
    sorted_names = names[order]
    dup = np.flatnonzero(sorted_names[1:] == sorted_names[:-1])
    if dup.size:
        raise ReadError(f"{prefix}: two elements are named {str(sorted_names[dup[0]])!r}")

    cstart, conne = _block(lines, "CONNE")
    pair = np.array([[line[:L], line[L:2 * L]] for line in conne],
                    dtype=f"<U{L}").reshape(-1, 2)
    pos = np.searchsorted(sorted_names, pair)
    pos = np.minimum(pos, max(names.size - 1, 0))
    found = sorted_names[pos] == pair if names.size else np.zeros(pair.shape, bool)
    if not found.all():
        k = int(np.flatnonzero(~found.all(axis=1))[0])
        missing = pair[k][~found[k]][0]
        raise ReadError(f"{prefix}: line {cstart + k}: connection to an unknown element "
                        f"{str(missing)!r}")
    cells = order[pos].astype(np.int64) if names.size else np.zeros((0, 2), np.int64)
    isot = _columns(conne, 25, 30, "ISOT (columns 26-30)", prefix, cstart)
    if np.any(np.isnan(isot)):
        isot = np.where(np.isnan(isot), 0, isot)
    return {
        "names": names,
        "materials": materials,
        "volumes": volumes,
        "centers": centers,
        "cells": cells,
        "isot": isot.astype(np.int64),
        "distances": np.column_stack([
            _columns(conne, 30, 40, "D1 (columns 31-40)", prefix, cstart),
            _columns(conne, 40, 50, "D2 (columns 41-50)", prefix, cstart)])
        if conne else np.zeros((0, 2)),
        "areas": _columns(conne, 50, 60, "AREAX (columns 51-60)", prefix, cstart),
        "gravity_cosines": _columns(conne, 60, 70, "BETAX (columns 61-70)", prefix, cstart),
    }


def read(path: str | os.PathLike) -> Grid:
    """Refuse to read a Grid from a TOUGH MESH file, which holds no nodes or faces.

    Raises
    ------
    ReadError
        Always (after checking the file exists), naming :func:`read_tough_mesh`, which
        returns the elements and connections as arrays.
    """
    p = check_readable(path)
    raise ReadError(
        f"cannot read {str(p)!r} as a grid: a TOUGH MESH holds elements and connections, "
        f"not the nodes and faces of a grid; use pebigrid.read_tough_mesh(path) for its "
        f"elements and connections as arrays")
