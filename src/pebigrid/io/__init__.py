"""Reading and writing grids: one module per file format, chosen by the file name.

===========  ==========================================================  =================
suffix       format                                                      module
===========  ==========================================================  =================
``.vtu``     VTK XML unstructured grid (polygons in 2D, polyhedra in 3D)  :mod:`.vtk`
``.mat``     MATLAB v5 file with an MRST grid structure ``G``             :mod:`.mrst`
``.npz``     NumPy archive of every Grid array (exact, fast, no deps)     :mod:`.npz`
``MESH``,    TOUGH2/TOUGH3 ELEME and CONNE blocks (elements, connections) :mod:`.tough`
``.mesh``
``.uge``     PFLOTRAN explicit unstructured grid (cells, connections)     :mod:`.pflotran`
``.disv``    MODFLOW 6 simulation (DISV) in the folder of the file, via   :mod:`.modflow`
             flopy; the file name is the model name
``.disu``    MODFLOW 6 simulation (DISU, unstructured: any 3D grid)       :mod:`.modflow`
===========  ==========================================================  =================

Every format module defines ``write(grid, path, **options)`` and ``read(path) -> Grid``;
adding a format means adding a module and one entry to ``_FORMATS`` (an entry may also
match whole file names, as TOUGH's ``MESH`` file does, in any case).  Format modules are
imported on first use, so optional dependencies are needed only by the formats that use
them.

The simulator formats (TOUGH, PFLOTRAN, MODFLOW) hold cells and connections, not a whole
grid: :func:`read` of them raises :class:`~pebigrid.errors.ReadError`, naming the reader
that returns their content as arrays (:func:`~pebigrid.io.tough.read_tough_mesh`,
:func:`~pebigrid.io.pflotran.read_pflotran_uge`; MODFLOW models load with flopy).

Examples
--------
>>> import os, tempfile
>>> import pebigrid
>>> from pebigrid.builders.cartesian import cartesian_grid_2d
>>> g = cartesian_grid_2d((2, 2), (1.0, 1.0))
>>> with tempfile.TemporaryDirectory() as folder:
...     path = os.path.join(folder, "grid.vtu")
...     pebigrid.write(g, path)
...     pebigrid.read(path).num_cells
4
"""

from __future__ import annotations

import importlib
import inspect
import os
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

from ..errors import ReadError, WriteError
from ..grid.core import Grid

__all__ = ["check_write_options", "crs_sidecar", "read", "supported_formats", "write"]


@dataclass(frozen=True)
class _Format:
    name: str
    module: str
    suffixes: tuple[str, ...]
    filenames: tuple[str, ...] = ()
    description: str = ""


_FORMATS: tuple[_Format, ...] = (
    _Format("vtu", "pebigrid.io.vtk", (".vtu",), description="VTK XML unstructured grid"),
    _Format("mat", "pebigrid.io.mrst", (".mat",), description="MRST grid structure G (MATLAB v5)"),
    _Format("npz", "pebigrid.io.npz", (".npz",), description="NumPy archive of the Grid arrays"),
    _Format("tough", "pebigrid.io.tough", (".mesh",), ("MESH",),
            description="TOUGH2/TOUGH3 MESH (ELEME, CONNE)"),
    _Format("uge", "pebigrid.io.pflotran", (".uge",),
            description="PFLOTRAN explicit unstructured grid"),
    _Format("disv", "pebigrid.io.modflow", (".disv",),
            description="MODFLOW 6 simulation (DISV) via flopy"),
    _Format("disu", "pebigrid.io.modflow", (".disu",),
            description="MODFLOW 6 simulation (DISU, any 3D grid) via flopy"),
)


def supported_formats() -> dict[str, str]:
    """The formats :func:`write` and :func:`read` know, as ``{suffix or file name: description}``.

    Examples
    --------
    >>> sorted(supported_formats())
    ['.disu', '.disv', '.mat', '.mesh', '.npz', '.uge', '.vtu', 'MESH']
    """
    out: dict[str, str] = {}
    for fmt in _FORMATS:
        for key in (*fmt.suffixes, *fmt.filenames):
            out[key] = fmt.description
    return out


def _describe_supported() -> str:
    return ", ".join(supported_formats())


def _lookup(path: str | os.PathLike, file_format: str | None, error=ReadError) -> ModuleType:
    p = Path(path)
    if file_format is not None:
        key = file_format.lower().lstrip(".")
        for fmt in _FORMATS:
            if key == fmt.name or f".{key}" in fmt.suffixes:
                return importlib.import_module(fmt.module)
        raise error(f"unknown file_format {file_format!r}; supported: "
                        f"{', '.join(f.name for f in _FORMATS)}")
    suffix = p.suffix.lower()
    for fmt in _FORMATS:
        if p.name.upper() in fmt.filenames or (suffix and suffix in fmt.suffixes):
            return importlib.import_module(fmt.module)
    what = f"extension {suffix!r}" if suffix else "no extension"
    raise error(f"cannot choose a file format for {str(p)!r}: {what}; "
                    f"expected one of {_describe_supported()}")


def write(grid: Grid, path: str | os.PathLike, *, file_format: str | None = None,
          **options: Any) -> None:
    """Write ``grid`` to ``path`` in the format its extension names.

    Parameters
    ----------
    grid : Grid
    path : str or os.PathLike
        Destination; the extension (case-insensitive) chooses the format, see
        :func:`supported_formats`.  An existing file is overwritten.
    file_format : str, optional
        Format name (``"vtu"``, ``"mat"``, ``"npz"``, ``"tough"``, ``"uge"``, ``"disv"``)
        overriding the extension.
    **options
        Options of the format's writer, e.g. ``thickness=`` and ``material=`` for TOUGH
        (:func:`~pebigrid.io.tough.write_tough_mesh`), ``thickness=`` for ``.uge``
        (:func:`~pebigrid.io.pflotran.write_pflotran_uge`), ``top=`` and ``botm=`` for
        ``.disv`` (:func:`~pebigrid.io.modflow.write_modflow_disv`), ``quality=True`` for
        ``.vtu`` (per-cell quality fields, :func:`pebigrid.io.vtk.cell_quality_fields`);
        ``.mat`` and ``.npz`` take none.

    A grid that knows its coordinate reference system (``G.info["crs"]``, from GIS
    inputs) keeps it: inside a ``.vtu`` (FieldData ``crs``), beside every other format in
    a one-line text file ``<file>.crs`` (:func:`crs_sidecar`); :func:`read` gives it back
    in ``G.info["crs"]``.

    Raises
    ------
    WriteError
        If the extension (or ``file_format``) names no supported format, or the grid
        cannot be represented in the format (e.g. a 2D cell with a hole in ``.vtu``).
    TypeError
        If the format does not take one of the ``options``.
    OptionError
        If an option's value is out of range (a negative ``thickness``, say).
    """
    if not isinstance(grid, Grid):
        raise TypeError(f"write expects a pebigrid.Grid, got {type(grid).__name__}")
    module = check_write_options(path, options, file_format=file_format)
    module.write(grid, path, **options)
    _write_crs(grid, path, module)


def crs_sidecar(path: str | os.PathLike) -> Path:
    """The file beside a grid file that holds its CRS (``grid.mat`` -> ``grid.mat.crs``),
    for the formats that have no place for it (all but ``.vtu``, which stores it inside)."""
    p = Path(path)
    return p.with_name(p.name + ".crs")


def _write_crs(grid: Grid, path: str | os.PathLike, module: ModuleType) -> None:
    crs = grid.info.get("crs")
    side = crs_sidecar(path)
    if module.__name__.endswith(".vtk"):
        return
    if crs:
        side.write_text(f"{crs}\n", encoding="utf-8")
    elif side.exists():  # a stale one from an earlier grid of another CRS
        side.unlink()


def check_write_options(path: str | os.PathLike, options: dict[str, Any], *,
                        file_format: str | None = None) -> ModuleType:
    """Check, before any work, that :func:`write` can write ``path`` with ``options``:
    the format is known and its writer takes every option (the command line calls this
    before it builds the grid).  Returns the format's module.

    Raises
    ------
    WriteError
        If the extension (or ``file_format``) names no supported format.
    TypeError
        If the format's writer does not take one of the ``options`` (with the closest
        option it does take, where one is close).

    Examples
    --------
    >>> check_write_options("MESH", {"thicknes": 3.0})
    Traceback (most recent call last):
    ...
    TypeError: the tough writer takes no option 'thicknes' (did you mean 'thickness'?)
    """
    import difflib

    module = _lookup(path, file_format, WriteError)
    if options:
        target = module.writer_for(path) if hasattr(module, "writer_for") else module.write
        params = inspect.signature(target).parameters
        takes_any = any(q.kind is q.VAR_KEYWORD for q in params.values())
        names = [k for k, q in params.items()
                 if k not in ("grid", "path", "name", "workspace") and
                 q.kind is not q.VAR_KEYWORD and q.kind is not q.POSITIONAL_ONLY]
        unknown = [k for k in options if k not in names]
        if unknown and not takes_any:
            name = module.__name__.rsplit(".", 1)[-1]
            hints = []
            for k in unknown:
                close = difflib.get_close_matches(k, names, n=1)
                hints.append(f"{k!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
            takes = f"; it takes {', '.join(names)}" if not any("did you" in h for h in hints) \
                and names else ""
            raise TypeError(f"the {name} writer takes no option {', '.join(hints)}{takes}")
    return module


def read(path: str | os.PathLike, *, file_format: str | None = None) -> Grid:
    """Read a grid from ``path``, choosing the format by its extension.

    Parameters
    ----------
    path : str or os.PathLike
    file_format : str, optional
        Format name (``"vtu"``, ``"mat"``, ``"npz"``, ...) overriding the extension.

    Returns
    -------
    Grid
        For files this package wrote, a Grid whose arrays equal those of the Grid written,
        bit for bit (``Grid.info`` is not stored).

    Raises
    ------
    ReadError
        If the extension names no supported format, the file does not exist, or its
        content is corrupt or incomplete; the message names the path.  Also for the
        simulator formats (TOUGH ``MESH``, ``.uge``, ``.disv``), which hold no whole grid:
        the message names the function that reads them into arrays.
    """
    grid = _lookup(path, file_format).read(path)
    side = crs_sidecar(path)
    if "crs" not in grid.info and side.is_file():
        from dataclasses import replace

        crs = side.read_text(encoding="utf-8").strip()
        if crs:
            grid = replace(grid, _info={**grid._info, "crs": crs})
    return grid

from .._lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, {})
