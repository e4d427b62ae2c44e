"""Case files: a grid job (domain, faults, wells, builder and options, outputs) in TOML.

A case file describes everything ``pebigrid build CASE`` needs; the full reference, with
every key, its type and default, is ``docs/case-files.md``.  In short::

    [domain]                      # exactly one of size, boundary, boundary_file
    size = [1000.0, 500.0]        # a box [0, W] x [0, H], as MRST's domain_size
    # boundary = [[0, 0], [1000, 0], [800, 500], [0, 400]]
    # boundary_file = "outline.geojson"        # or .csv (x, y), or .json

    [[faults]]                    # face constraints (alias: face_constraints)
    points = [[100, 100], [900, 400]]
    [[faults]]
    file = "faults.geojson"       # LineString / MultiLineString, or CSV x, y[, id]

    [[wells]]                     # cell constraints (alias: cell_constraints)
    points = [500, 250]           # one point: a vertical well
    [[wells]]
    file = "wells.geojson"        # Point / MultiPoint / LineString, or CSV x, y[, id]

    [grid]
    builder = "pebi"              # or "composite"
    cell_size = 25.0
    circle_factor = 0.6           # any option of the builder, by its Python name

    [optimize]                    # optional: centroidal background sites
    method = "cvt"
    max_iter = 30

    [layers]                      # optional: extrude to a layered (2.5D) 3D grid
    thickness = 10.0              # [m], with count; or a list, one per layer
    count = 23
    z_top = 1000.0                # depth of the top [m]; depth grows downward
    fold = "peaks"                # optional folding, with fold_amplitude, fold_scale
    erode_top = [0, 1, 1, 5, 2, 5]    # layers removed per compartment (optional)

    [output]
    file = "grid.vtu"             # format by extension (.vtu, .mat, .npz, MESH, ...)
    plot = "grid.png"
    report = "grid.md"            # or .html
    wells = "wells.csv"           # completion table: cells, lengths, well index per well

The same structure in JSON (``.json``) is accepted.  Relative paths are relative to the
folder of the case file.  Every problem raises :class:`CaseFileError` (a
:class:`~pebigrid.errors.PebigridError`, hence a ``ValueError``) whose message names the
file, the key as a dotted path (``faults[2].points``) and what was wrong.

Examples
--------
>>> case = parse_case({"domain": {"size": [2.0, 1.0]}, "grid": {"cell_size": 0.25},
...                    "faults": [{"points": [[0.2, 0.2], [1.8, 0.8]]}]})
>>> case.builder, case.domain_size, len(case.faults)
('pebi', (2.0, 1.0), 1)
"""

from __future__ import annotations

import csv
import dataclasses
import difflib
import inspect
import json
import math
import re
import os
import sys
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._options import child_seed
from ..errors import CaseFileError, PebigridError, ReadError
from .gis import OGR_SUFFIXES, geojson_crs, read_vector

if TYPE_CHECKING:  # pragma: no cover
    from ..grid.core import Grid

__all__ = ["Case", "CaseFileError", "Layers", "build_case", "case_to_toml", "example_case",
           "layer_case", "load_case", "parse_case"]

#: ``progress(stage, iteration, total)``: ``stage`` is ``"background"`` (the smoothing of
#: the background sites, centroidal or DistMesh) or ``"cvt"`` (``[optimize]``).
Progress = Callable[[str, int, "int | None"], Any]

BUILDERS = {"pebi": "pebi_grid_2d", "composite": "composite_pebi_grid_2d",
            "composite3d": "composite_pebi_grid_3d", "fracture3d": "fracture_grid_3d"}
#: builders of 3D grids (a box, 3D wells and fault surfaces; no [layers] or [optimize]);
#: ``fracture3d``: intersecting planar fractures by the 0D-3D hierarchy, no wells
BUILDERS_3D = ("composite3d", "fracture3d")
_TOP_KEYS = ("title", "description", "domain", "faults", "face_constraints", "wells",
             "cell_constraints", "fracture_sets", "grid", "optimize", "layers", "output")
# builder parameters that other sections set
_NOT_GRID_OPTIONS = {
    "domain_size": "set it as [domain] size",
    "boundary": "set it in [domain]",
    "face_constraints": "list them as [[faults]]",
    "cell_constraints": "list them as [[wells]]",
    "optimize": "use an [optimize] section",
    "optimize_options": "use an [optimize] section",
    "callback": "the command line shows progress itself",
    "origin": "set it as [domain] origin",
}
_CALLABLE_ONLY = ("fc_rho", "cc_rho", "size_function")
# cpg_2d parameters that the builder sets itself
_NOT_OPTIMIZE_OPTIONS = ("sites", "boundary", "fixed_points", "forbidden_circles",
                         "callback", "density")
_OUTPUT_KEYS = ("file", "plot", "report", "wells", "options")
_LAYER_KEYS = ("thickness", "count", "z_top", "fold", "fold_amplitude", "fold_scale",
               "fold_file",
               "erode_top", "erode_bottom")
FOLDS = ("peaks", "raster")


@dataclass(frozen=True, eq=False)
class Layers:
    """The validated ``[layers]`` section of a case: extrusion, erosion and folding.

    Attributes
    ----------
    thickness : (num_layers,) ndarray of float [m]
        Layer thicknesses, top to bottom (:func:`pebigrid.make_layered_grid`).
    z_top : float [m]
        Depth of the top surface; depth grows downward.
    fold : {"peaks", "raster"} or None
        Folding with :func:`pebigrid.geomodel.shift_depth`: ``z += fold_amplitude *
        peaks(6 (x - cx) / sx, 6 (y - cy) / sy)``, ``(cx, cy)`` the centre of the domain's
        bounding box and ``(sx, sy) = fold_scale`` (default its extent), so that
        ``peaks``' square ``[-3, 3]^2`` covers the box; ``"raster"`` (``fold_file =
        "shift.tif"``): ``z += fold_amplitude * raster(x, y)``, the raster's values [m]
        bilinear between pixel centres (a depth-shift map, e.g. a top surface minus its
        mean).
    fold_amplitude : float [m]
        Depth shift per unit of ``peaks`` (whose values lie in about [-6.55, 8.11]).
    fold_scale : (2,) tuple of float [m] or None
    erode_top, erode_bottom : tuple of int or None
        Layers removed at the top / bottom of each compartment of the areal grid
        (:func:`pebigrid.geomodel.erode_layers`), compartments numbered as
        :func:`pebigrid.compartments` numbers them; one value for all compartments is
        a 1-tuple.  None: no erosion.
    """

    thickness: np.ndarray
    z_top: float = 0.0
    fold: str | None = None
    fold_amplitude: float = 1.0
    fold_scale: tuple[float, float] | None = None
    fold_raster: Any = None
    erode_top: tuple[int, ...] | None = None
    erode_bottom: tuple[int, ...] | None = None

    @property
    def num_layers(self) -> int:
        """Number of layers before erosion."""
        return int(self.thickness.size)


@dataclass(frozen=True, eq=False)
class Case:
    """A validated grid job, as :func:`load_case` or :func:`parse_case` return it.

    Attributes
    ----------
    source : str
        The case file's path as given (``"<case>"`` for a mapping), used in messages.
    folder : Path
        Relative paths of the case are relative to this folder.
    builder : {"pebi", "composite", "composite3d", "fracture3d"}
        :func:`~pebigrid.pebi_grid_2d`, :func:`~pebigrid.composite_pebi_grid_2d`
        or (3D) :func:`~pebigrid.builders.pebi_3d.composite_pebi_grid_3d`.
    cell_size : float or (2,) / (3,) tuple of float [m]
    domain_size : (2,) or (3,) tuple of float [m] or None
        A box ``[0, W] x [0, H]`` (3D: ``[0, W] x [0, H] x [0, D]``, shifted by
        ``origin``); else ``boundary`` is set (2D only).
    boundary : (k, 2) ndarray of float [m] or None
    faults, wells : list of (k, 2) ndarray of float [m]
        Face and cell constraints, in the order of the case file (an entry read from a
        file may give several).  3D: wells are (k, 3) polylines, faults (k, 3) planar
        polygons or ``(points (m, 3), triangles (t, 3) int)`` surfaces.
    fault_names, well_names : list of str
        A name for each (the entry's ``name``, or ``faults[i]``; ``#k`` for the k-th line
        of a file).
    options : dict
        Further keyword arguments of the builder.
    optimize : dict or None
        ``{"method": "cvt", ...}`` with the keyword arguments of :func:`pebigrid.cpg_2d`
        (``algorithm`` is its ``method``); None for no optimisation.
    output_file, plot, report : Path or None
        Outputs, resolved against ``folder``.
    wells_file : Path or None
        ``[output] wells``: the completion table of the grid's wells, as CSV
        (:func:`pebigrid.flow.write_completions_csv`).
    write_options : dict
        Options of the writer (``[output.options]``, e.g. ``thickness`` for TOUGH).
    title : str
    layers : Layers or None
        The ``[layers]`` section: :func:`build_case` returns the layered 3D grid; None
        for a 2D grid.
    origin : (dim,) tuple of float [m] or None
        Lower corner of the ``size`` box (``[domain] origin``); None: at the origin.
    fracture_sets : list of FractureSet
        ``[[fracture_sets]]``: stochastic fracture sets (density, orientation, size) that
        :func:`realise` draws into faults for a seed (a realisation of an ensemble);
        :func:`build_case` builds realisation 0.
    fault_refs, well_refs : list of str
        Where each fault or well line comes from in the case file (``faults[2]``, or
        ``faults[2]#F1`` for a line of a file): messages name constraints so
        (:func:`in_case_terms`).
    crs : str or None
        The coordinate reference system of the inputs: ``[domain] crs``, or what the GIS
        files state (:mod:`pebigrid.cases.gis`); they must agree.  The grid keeps it in
        ``G.info["crs"]``, and ``.vtu`` files store it.
    """

    source: str
    folder: Path
    builder: str
    cell_size: Any
    domain_size: tuple[float, float] | None
    boundary: np.ndarray | None
    faults: list[np.ndarray] = field(default_factory=list)
    fault_names: list[str] = field(default_factory=list)
    wells: list[np.ndarray] = field(default_factory=list)
    well_names: list[str] = field(default_factory=list)
    options: dict[str, Any] = field(default_factory=dict)
    optimize: dict[str, Any] | None = None
    output_file: Path | None = None
    plot: Path | None = None
    report: Path | None = None
    wells_file: Path | None = None
    write_options: dict[str, Any] = field(default_factory=dict)
    title: str = ""
    layers: Layers | None = None
    origin: tuple[float, float, float] | None = None
    crs: str | None = None
    fault_refs: list[str] = field(default_factory=list)
    well_refs: list[str] = field(default_factory=list)
    fracture_sets: list = field(default_factory=list)

    @property
    def dim(self) -> int:
        """2, or 3 for a 3D builder (``composite3d``, ``fracture3d``)."""
        return 3 if self.builder in BUILDERS_3D else 2

    @property
    def boundary_polygon(self) -> np.ndarray:
        """The domain as a (k, 2) polygon (the box's corners for ``domain_size``; in 3D
        the box's footprint in x, y)."""
        if self.boundary is not None:
            return self.boundary
        w, h = self.domain_size[:2]  # type: ignore[index]
        x0, y0 = self.origin[:2] if self.origin is not None else (0.0, 0.0)
        return np.array([[x0, y0], [x0 + w, y0], [x0 + w, y0 + h], [x0, y0 + h]])


# ------------------------------------------------------------------------- reading
def _toml_loads() -> Callable[[str], dict]:
    if sys.version_info >= (3, 11):
        import tomllib

        return tomllib.loads
    try:  # pragma: no cover - Python 3.10
        import tomli
    except ImportError:  # pragma: no cover
        raise CaseFileError("reading TOML case files on Python 3.10 needs tomli: "
                            "pip install tomli (or write the case file as JSON)") from None
    return tomli.loads  # pragma: no cover


def _toml_error_type() -> tuple[type[BaseException], ...]:
    if sys.version_info >= (3, 11):
        import tomllib

        return (tomllib.TOMLDecodeError,)
    try:  # pragma: no cover
        import tomli

        return (tomli.TOMLDecodeError,)
    except ImportError:  # pragma: no cover
        return ()


def read_case_data(path: str | os.PathLike) -> dict[str, Any]:
    """The raw content of a TOML (``.toml``) or JSON (``.json``) case file, as a dict.

    Raises
    ------
    CaseFileError
        The file cannot be read or parsed (the message has the line and column).
    """
    src = os.fspath(path)
    try:
        text = Path(src).read_text(encoding="utf-8")
    except OSError as e:
        raise CaseFileError(f"{src}: cannot read the case file: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise CaseFileError(f"{src}: cannot read the case file: not UTF-8 text ({e.reason})"
                            ) from None
    if Path(src).suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise CaseFileError(f"{src}: invalid JSON: {e.msg} (line {e.lineno}, column "
                                f"{e.colno})") from None
    else:
        loads = _toml_loads()
        try:
            data = loads(text)
        except _toml_error_type() as e:
            raise CaseFileError(f"{src}: invalid TOML: {e}") from None
    if not isinstance(data, dict):
        raise CaseFileError(f"{src}: expected a table (JSON object) at the top, got "
                            f"{_kind(data)}")
    return data


def parse_value(text: str) -> Any:
    """A ``--set`` value: a TOML value (``50``, ``[1, 2]``, ``true``, ``"x"``) or a string."""
    try:
        return _toml_loads()(f"v = {text}")["v"]
    except Exception:
        return text


def apply_overrides(data: dict[str, Any], overrides: Mapping[str, Any], source: str) -> None:
    """Set dotted keys (``grid.cell_size``) of the raw case ``data`` in place."""
    for key, value in overrides.items():
        parts = key.split(".")
        if not all(parts):
            raise CaseFileError(f"{source}: --set {key}: expected a dotted key like "
                                f"grid.cell_size")
        node = data
        for k, part in enumerate(parts[:-1]):
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise CaseFileError(f"{source}: --set {key}: {'.'.join(parts[:k + 1])} is "
                                    f"not a table")
            node = nxt
        node[parts[-1]] = value


def load_case(path: str | os.PathLike, overrides: Mapping[str, Any] | None = None) -> Case:
    """Read and validate a case file (TOML, or JSON for ``.json``).

    Parameters
    ----------
    path : str or os.PathLike
        The case file; relative paths inside it are relative to its folder.
    overrides : mapping of str to value, optional
        Dotted keys to set before validation, e.g. ``{"grid.cell_size": 50.0}``
        (``pebigrid build --set``).

    Returns
    -------
    Case

    Raises
    ------
    CaseFileError
        Unreadable or invalid file; the message names the file, the key (as a dotted
        path, e.g. ``faults[2].points``) and the problem.

    See Also
    --------
    build_case : build the grid of a case.
    """
    src = os.fspath(path)
    data = read_case_data(src)
    if overrides:
        apply_overrides(data, overrides, src)
    return parse_case(data, source=src, folder=Path(src).resolve().parent)


# ----------------------------------------------------------------------- validation
def _kind(v: Any) -> str:
    if isinstance(v, bool):
        return f"a boolean ({str(v).lower()})"
    if isinstance(v, (int, float)):
        return f"a number ({v!r})"
    if isinstance(v, str):
        return f"a string ({v!r})" if len(v) <= 40 else "a string"
    if isinstance(v, dict):
        return "a table"
    if isinstance(v, list):
        return "a list"
    if v is None:
        return "null"
    return type(v).__name__


class _Ctx:
    def __init__(self, source: str, folder: Path) -> None:
        self.source = source
        self.folder = folder
        self.crs: dict[str, str] = {}  # key -> the CRS its file states

    def note_crs(self, key: str, crs: str | None) -> None:
        if crs:
            self.crs[key] = crs

    def case_crs(self, declared: Any) -> str | None:
        """The one CRS of the case: ``[domain] crs`` and every file's must agree (pebigrid
        does not reproject)."""
        if declared is not None and (not isinstance(declared, str) or not declared):
            raise self.fail("domain.crs", f"expected a CRS name such as \"EPSG:32632\", got "
                                          f"{_kind(declared)}")
        named = dict(self.crs)
        if declared:
            named = {"domain.crs": declared, **named}
        if len(set(named.values())) > 1:
            listed = "; ".join(f"{k}: {v[:60]}" for k, v in named.items())
            raise self.fail("", f"the inputs are in different coordinate reference systems "
                                f"({listed}); reproject them to one (pebigrid does not "
                                f"reproject)")
        return next(iter(named.values()), None)

    def fail(self, key: str, problem: str) -> CaseFileError:
        return CaseFileError(f"{self.source}: {key}: {problem}" if key else
                             f"{self.source}: {problem}")

    def path(self, key: str, value: Any) -> Path:
        if not isinstance(value, str) or not value:
            raise self.fail(key, f"expected a file name (string), got {_kind(value)}")
        p = Path(value).expanduser()
        return p if p.is_absolute() else self.folder / p


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _number(ctx: _Ctx, key: str, v: Any, positive: bool = False) -> float:
    if not _is_number(v):
        raise ctx.fail(key, f"expected a number, got {_kind(v)}")
    x = float(v)
    if not math.isfinite(x) or (positive and x <= 0):
        raise ctx.fail(key, f"expected a {'positive ' if positive else ''}finite number, "
                            f"got {v!r}")
    return x


def _points(ctx: _Ctx, key: str, v: Any, allow_single: bool = False,
            min_points: int = 1, dim: int = 2) -> np.ndarray:
    """A (k, dim) array from ``[[x, y], ...]`` (or ``[x, y]`` when ``allow_single``);
    ``dim = 3``: ``[[x, y, z], ...]``."""
    pt = "[x, y]" if dim == 2 else "[x, y, z]"
    what = f"a list of {pt} points" + (f" or one {pt} point" if allow_single else "")
    if not isinstance(v, list) or not v:
        raise ctx.fail(key, f"expected {what}, got {_kind(v) if v != [] else 'an empty list'}")
    if allow_single and len(v) == dim and all(_is_number(c) for c in v):
        v = [v]
    for i, p in enumerate(v):
        if not (isinstance(p, list) and len(p) == dim and all(_is_number(c) for c in p)):
            got = _kind(p) if not isinstance(p, list) else f"a list of {len(p)} items" \
                if len(p) != dim else "[" + ", ".join(_kind(c) for c in p) + "]"
            raise ctx.fail(f"{key}[{i}]", f"expected an {pt} point of "
                                          f"{'two' if dim == 2 else 'three'} numbers, got "
                                          f"{got}")
    arr = np.asarray(v, dtype=np.float64)
    if not np.isfinite(arr).all():
        raise ctx.fail(key, "coordinates must be finite")
    if len(arr) < min_points:
        raise ctx.fail(key, f"expected at least {min_points} points, got {len(arr)}")
    return arr


def _table(ctx: _Ctx, key: str, v: Any) -> dict[str, Any]:
    if not isinstance(v, dict):
        raise ctx.fail(key, f"expected a table, got {_kind(v)}")
    return v


def _unknown(ctx: _Ctx, key: str, table: Mapping[str, Any], known) -> None:
    for k in table:
        if k not in known:
            where = f"{key}.{k}" if key else k
            raise ctx.fail(where, f"unknown key; expected one of {', '.join(known)}")


# --------------------------------------------------------------------- data files
def _read_text(ctx: _Ctx, key: str, path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8-sig")
    except OSError as e:
        raise ctx.fail(key, f"cannot read {str(path)!r}: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise ctx.fail(key, f"cannot read {str(path)!r}: not UTF-8 text") from None


def _csv_lines(ctx: _Ctx, key: str, path: Path) -> list[tuple[str, np.ndarray]]:
    """Polylines of a CSV file with columns x, y and an optional id (one line per id)."""
    text = _read_text(ctx, key, path)
    rows = list(csv.reader(text.splitlines()))
    rows = [r for r in rows if any(c.strip() for c in r)]
    where = f"{key} ({path.name})"
    if not rows:
        raise ctx.fail(where, "the CSV file is empty")
    header = [c.strip().lower() for c in rows[0]]
    if "x" not in header or "y" not in header:
        raise ctx.fail(where, f"the CSV file needs a header with columns x and y (and an "
                              f"optional id), got {', '.join(rows[0])}")
    ix, iy = header.index("x"), header.index("y")
    iid = next((header.index(n) for n in ("id", "name", "line", "well", "fault")
                if n in header), None)
    groups: dict[str, list[list[float]]] = {}
    for n, row in enumerate(rows[1:], start=2):
        try:
            xy = [float(row[ix]), float(row[iy])]
        except (IndexError, ValueError):
            raise ctx.fail(where, f"line {n}: expected numbers in columns x and y, got "
                                  f"{','.join(row)!r}") from None
        if not all(map(math.isfinite, xy)):
            raise ctx.fail(where, f"line {n}: coordinates must be finite")
        gid = row[iid].strip() if iid is not None and iid < len(row) else ""
        groups.setdefault(gid, []).append(xy)
    if not groups:
        raise ctx.fail(where, "the CSV file has no points")
    return [(gid, np.asarray(pts, dtype=np.float64)) for gid, pts in groups.items()]


_GEOJSON_GEOMETRIES = ("Point", "MultiPoint", "LineString", "MultiLineString", "Polygon",
                       "MultiPolygon", "GeometryCollection")


def _geojson_geometries(ctx: _Ctx, where: str, obj: Any) -> list[tuple[str, dict]]:
    """(name, geometry) of a GeoJSON object: Feature, FeatureCollection or geometry."""
    if not isinstance(obj, dict) or "type" not in obj:
        raise ctx.fail(where, "expected a GeoJSON object with a 'type'")
    t = obj["type"]
    if t == "FeatureCollection":
        feats = obj.get("features")
        if not isinstance(feats, list):
            raise ctx.fail(where, "a FeatureCollection needs a list of 'features'")
        out = []
        for i, f in enumerate(feats):
            out += [(n or str(i), g) for n, g in _geojson_geometries(ctx, f"{where} feature "
                                                                    f"{i}", f)]
        return out
    if t == "Feature":
        props = obj.get("properties") or {}
        name = ""
        if isinstance(props, dict):
            for k in ("name", "id", "NAME", "Name"):
                if k in props and props[k] is not None:
                    name = str(props[k])
                    break
        if not name and obj.get("id") is not None:
            name = str(obj["id"])
        g = obj.get("geometry")
        if g is None:
            raise ctx.fail(where, "a Feature without geometry")
        return [(name, g) for _, g in _geojson_geometries(ctx, where, g)]
    if t == "GeometryCollection":
        out = []
        for g in obj.get("geometries") or []:
            out += _geojson_geometries(ctx, where, g)
        return out
    if t not in _GEOJSON_GEOMETRIES:
        raise ctx.fail(where, f"unknown GeoJSON type {t!r}")
    if "coordinates" not in obj:
        raise ctx.fail(where, f"a GeoJSON {t} without coordinates")
    return [("", obj)]


def _xy(ctx: _Ctx, where: str, coords: Any) -> np.ndarray:
    try:
        arr = np.asarray(coords, dtype=np.float64)
    except (TypeError, ValueError):
        raise ctx.fail(where, "GeoJSON coordinates must be numbers") from None
    if arr.ndim == 1:
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] < 2 or len(arr) == 0:
        raise ctx.fail(where, f"GeoJSON coordinates of the wrong shape {arr.shape}")
    arr = arr[:, :2]  # a z coordinate is dropped
    if not np.isfinite(arr).all():
        raise ctx.fail(where, "GeoJSON coordinates must be finite")
    return np.ascontiguousarray(arr)


def _geojson_lines(ctx: _Ctx, key: str, path: Path, obj: Any,
                   allowed: tuple[str, ...]) -> list[tuple[str, np.ndarray]]:
    where = f"{key} ({path.name})"
    out = []
    for name, g in _geojson_geometries(ctx, where, obj):
        t = g["type"]
        if t not in allowed:
            raise ctx.fail(where, f"GeoJSON geometry {t} is not allowed here; expected "
                                  f"{' or '.join(allowed)}")
        c = g["coordinates"]
        if t in ("Point", "LineString"):
            parts = [c]
        elif t in ("MultiPoint", "MultiLineString"):
            parts = list(c) if isinstance(c, list) else [c]
        elif t == "Polygon":
            parts = [c[0]] if isinstance(c, list) and c else []
        else:  # MultiPolygon
            parts = [p[0] for p in c] if isinstance(c, list) else []
        if not parts:
            raise ctx.fail(where, f"an empty GeoJSON {t}")
        for k, part in enumerate(parts):
            label = name if len(parts) == 1 else f"{name}#{k}" if name else f"#{k}"
            out.append((label, _xy(ctx, where, part)))
    if not out:
        raise ctx.fail(where, "the GeoJSON file has no geometry")
    return out


def _file_lines(ctx: _Ctx, key: str, value: Any,
                allowed: tuple[str, ...]) -> list[tuple[str, np.ndarray]]:
    """Polylines of a ``.geojson``/``.json`` (GeoJSON) or ``.csv`` file."""
    path = ctx.path(key, value)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return _csv_lines(ctx, key, path)
    if suffix in OGR_SUFFIXES:
        return _geojson_lines(ctx, key, path, _gis_features(ctx, key, path), allowed)
    if suffix not in (".geojson", ".json"):
        raise ctx.fail(key, f"cannot read {str(path)!r}: expected {_FILE_KINDS}")
    text = _read_text(ctx, key, path)
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as e:
        raise ctx.fail(f"{key} ({path.name})", f"invalid JSON: {e.msg} (line {e.lineno})"
                       ) from None
    ctx.note_crs(key, geojson_crs(obj))
    return _geojson_lines(ctx, key, path, obj, allowed)


#: the files faults, wells and outlines may come from
_FILE_KINDS = "a .geojson, .json, .csv, .shp, .gpkg or .fgb file"


def _gis_features(ctx: _Ctx, key: str, path: Path) -> dict[str, Any]:
    """The features of a shapefile/GeoPackage/FlatGeobuf as GeoJSON; its CRS noted."""
    if not path.is_file():
        raise ctx.fail(key, f"no such file: {str(path)!r}")
    try:
        features, crs = read_vector(path)
    except ReadError as e:
        raise ctx.fail(key, str(e)) from None
    ctx.note_crs(key, crs)
    return features


def _boundary_file(ctx: _Ctx, key: str, value: Any) -> np.ndarray:
    path = ctx.path(key, value)
    where = f"{key} ({path.name})"
    suffix = path.suffix.lower()
    if suffix == ".csv":
        lines = _csv_lines(ctx, key, path)
    elif suffix in OGR_SUFFIXES:
        lines = _geojson_lines(ctx, key, path, _gis_features(ctx, key, path),
                               ("Polygon", "MultiPolygon", "LineString"))
    elif suffix in (".json", ".geojson"):
        try:
            obj = json.loads(_read_text(ctx, key, path))
        except json.JSONDecodeError as e:
            raise ctx.fail(where, f"invalid JSON: {e.msg} (line {e.lineno})") from None
        ctx.note_crs(key, geojson_crs(obj))
        # a plain list of points, or a dataset like pebigrid's bundled ones
        if isinstance(obj, list):
            return _points(ctx, where, obj, min_points=3)
        if isinstance(obj, dict) and "boundary" in obj and "type" not in obj:
            return _points(ctx, f"{where}.boundary", obj["boundary"], min_points=3)
        lines = _geojson_lines(ctx, key, path, obj, ("Polygon", "MultiPolygon", "LineString"))
    else:
        raise ctx.fail(key, f"cannot read {str(path)!r}: expected {_FILE_KINDS}")
    if len(lines) != 1:
        raise ctx.fail(where, f"expected one boundary polygon, got {len(lines)}")
    pts = lines[0][1]
    if len(pts) < 3:
        raise ctx.fail(where, f"a boundary needs at least 3 points, got {len(pts)}")
    return pts


def _triangles(ctx: _Ctx, key: str, v: Any, num_points: int) -> np.ndarray:
    """A (t, 3) int array of vertex indices (0-based) into ``num_points`` points."""
    if not isinstance(v, list) or not v:
        raise ctx.fail(key, f"expected a list of [i, j, k] triangles (0-based indices into "
                            f"points), got {_kind(v) if v != [] else 'an empty list'}")
    for i, t in enumerate(v):
        if not (isinstance(t, list) and len(t) == 3 and
                all(isinstance(c, int) and not isinstance(c, bool) for c in t)):
            raise ctx.fail(f"{key}[{i}]", f"expected an [i, j, k] triangle of three integers, "
                                          f"got {_kind(t)}")
        if not all(0 <= c < num_points for c in t) or len(set(t)) != 3:
            raise ctx.fail(f"{key}[{i}]", f"expected three different indices in 0 .. "
                                          f"{num_points - 1} (0-based into points), got {t}")
    return np.asarray(v, dtype=np.int64)


def _constraints_3d(ctx: _Ctx, key: str, value: Any, wells: bool) -> list[tuple[str, Any, str]]:
    """3D wells ((k, 3) polylines) or faults ((k, 3) planar polygons or (points,
    triangles) surfaces)."""
    if not isinstance(value, list):
        raise ctx.fail(key, f"expected a list of tables ([[{key}]]), got {_kind(value)}")
    keys = ("name", "points") if wells else ("name", "points", "triangles")
    out: list[tuple[str, Any]] = []
    for i, entry in enumerate(value):
        k = f"{key}[{i}]"
        if isinstance(entry, list):  # JSON shorthand: the points themselves
            out.append((k, _points(ctx, k, entry, allow_single=wells,
                                   min_points=1 if wells else 3, dim=3), k))
            continue
        entry = _table(ctx, k, entry)
        if "file" in entry:
            raise ctx.fail(f"{k}.file", "GeoJSON/CSV files are read for 2D cases only; for "
                                        "builder = \"composite3d\" give points = [[x, y, z], "
                                        "...] inline")
        _unknown(ctx, k, entry, keys)
        name = entry.get("name", k)
        if not isinstance(name, str):
            raise ctx.fail(f"{k}.name", f"expected a string, got {_kind(name)}")
        if "points" not in entry:
            raise ctx.fail(k, "missing key: give points = [[x, y, z], ...]")
        pts = _points(ctx, f"{k}.points", entry["points"], allow_single=wells,
                      min_points=1 if wells else 3, dim=3)
        if "triangles" in entry:
            out.append((name, (pts, _triangles(ctx, f"{k}.triangles", entry["triangles"],
                                               len(pts))), k))
        else:
            out.append((name, pts, k))
    return out


def _constraints(ctx: _Ctx, key: str, value: Any, wells: bool,
                 dim: int = 2) -> list[tuple[str, Any, str]]:
    if dim == 3:
        return _constraints_3d(ctx, key, value, wells)
    if not isinstance(value, list):
        raise ctx.fail(key, f"expected a list of tables ([[{key}]]), got {_kind(value)}")
    allowed = ("Point", "MultiPoint", "LineString", "MultiLineString") if wells else \
        ("LineString", "MultiLineString")
    out: list[tuple[str, np.ndarray]] = []
    for i, entry in enumerate(value):
        k = f"{key}[{i}]"
        if isinstance(entry, list):  # JSON shorthand: the points themselves
            out.append((k, _points(ctx, k, entry, allow_single=wells,
                                   min_points=1 if wells else 2), k))
            continue
        entry = _table(ctx, k, entry)
        _unknown(ctx, k, entry, ("name", "points", "file"))
        name = entry.get("name", k)
        if not isinstance(name, str):
            raise ctx.fail(f"{k}.name", f"expected a string, got {_kind(name)}")
        has_p, has_f = "points" in entry, "file" in entry
        if has_p == has_f:
            raise ctx.fail(k, "missing key: give points = [[x, y], ...] or file = "
                              "\"...\"" if not has_p else "give points or file, not both")
        if has_p:
            out.append((name, _points(ctx, f"{k}.points", entry["points"],
                                      allow_single=wells, min_points=1 if wells else 2), k))
            continue
        lines = _file_lines(ctx, f"{k}.file", entry["file"], allowed)
        for j, (label, pts) in enumerate(lines):
            if not wells and len(pts) < 2:
                raise ctx.fail(f"{k}.file", f"line {label or j} has {len(pts)} point; a "
                                            f"fault needs at least 2")
            sub = label or str(j)
            out.append((name if len(lines) == 1 and "name" in entry else f"{name}#{sub}",
                        pts, f"{k}#{sub}" if len(lines) > 1 else k))
    return out


def _fracture_sets(ctx: _Ctx, value: Any, dim: int) -> list:
    """``[[fracture_sets]]`` tables as :class:`~pebigrid.geometry.fracture_sets.FractureSet`
    (``density``; ``orientation = [strike, kappa]`` in 2D, ``[dip_direction, dip,
    kappa]`` in 3D; ``size = ["power_law", alpha, l_min, l_max]`` and the like)."""
    from ..geometry.fracture_sets import FractureSet

    if not isinstance(value, list):
        raise ctx.fail("fracture_sets", f"expected a list of tables ([[fracture_sets]]), "
                                        f"got {_kind(value)}")
    out = []
    n_orient = 2 if dim == 2 else 3
    for i, t in enumerate(value):
        k = f"fracture_sets[{i}]"
        t = _table(ctx, k, t)
        _unknown(ctx, k, t, ("name", "density", "orientation", "size"))
        for need in ("density", "orientation", "size"):
            if need not in t:
                raise ctx.fail(f"{k}.{need}", "missing key")
        density = _number(ctx, f"{k}.density", t["density"], positive=True)
        o = t["orientation"]
        if not isinstance(o, list) or len(o) != n_orient:
            what = "[strike, kappa]" if dim == 2 else "[dip_direction, dip, kappa]"
            raise ctx.fail(f"{k}.orientation", f"expected {what} (degrees; kappa the "
                                               f"concentration), got {_kind(o)}")
        orientation = tuple(_number(ctx, f"{k}.orientation[{j}]", v) for j, v in enumerate(o))
        size = t["size"]
        if not (isinstance(size, list) and size and isinstance(size[0], str)):
            raise ctx.fail(f"{k}.size", f"expected [\"constant\", l], [\"lognormal\", mu, "
                                        f"sigma] or [\"power_law\", alpha, l_min, l_max], "
                                        f"got {_kind(size)}")
        params = tuple(_number(ctx, f"{k}.size[{j + 1}]", v) for j, v in enumerate(size[1:]))
        try:
            out.append(FractureSet(density, orientation, (size[0], *params),
                                   str(t.get("name", k))))
        except PebigridError as e:
            raise ctx.fail(k, str(e)) from None
    return out


def realise(case: Case, seed: int) -> Case:
    """The case with its ``[[fracture_sets]]`` drawn into faults for ``seed``: the fixed
    faults first, then the drawn traces (2D) or disc polygons (3D), named
    ``fracture_sets[i]#j``; the same seed, the same case.

    Raises
    ------
    CaseFileError
        A density out of reach of the sizes in this domain.
    """
    from ..geometry.fracture_sets import fracture_network_2d, fracture_network_3d

    if not case.fracture_sets:
        return case
    lines, names = [], []
    try:
        for i, fset in enumerate(case.fracture_sets):
            if case.dim == 2:
                drawn = fracture_network_2d(None, [fset], boundary=case.boundary_polygon,
                                            seed=child_seed(seed, i))
            else:
                box = fracture_network_3d(case.domain_size, [fset], seed=child_seed(seed, i))
                o = np.asarray(case.origin if case.origin is not None else (0.0,) * 3)
                drawn = [p + o for p in box]
            lines += drawn
            names += [f"fracture_sets[{i}]#{j}" for j in range(len(drawn))]
    except PebigridError as e:
        raise CaseFileError(f"{case.source}: fracture_sets: {e}") from None
    return dataclasses.replace(
        case, faults=[*case.faults, *lines], fault_names=[*case.fault_names, *names],
        fault_refs=[*case.fault_refs, *names], fracture_sets=[])


def _builder_function(name: str) -> Callable[..., Grid]:
    if name == "fracture3d":
        from .. import hierarchy

        return getattr(hierarchy, BUILDERS[name])
    from .. import builders

    return getattr(builders, BUILDERS[name])


# integer options whose builder default is None (chosen by another option)
_INT_KEYS = (".max_iter",)


def _check_option(ctx: _Ctx, key: str, value: Any, default: Any) -> Any:
    if isinstance(default, bool):
        ok = isinstance(value, bool) or (isinstance(value, list) and
                                         all(isinstance(v, bool) for v in value))
        if not ok:
            raise ctx.fail(key, f"expected true or false, got {_kind(value)}")
    elif isinstance(default, int) or key.endswith(_INT_KEYS):
        if not isinstance(value, int) or isinstance(value, bool):
            raise ctx.fail(key, f"expected an integer, got {_kind(value)}")
    elif isinstance(default, float):
        if not _is_number(value):
            raise ctx.fail(key, f"expected a number, got {_kind(value)}")
    elif isinstance(default, str):
        if not isinstance(value, str):
            raise ctx.fail(key, f"expected a string, got {_kind(value)}")
    elif default is None:  # numbers or lists of numbers (fc_eps, prot_d, mlq_level_steps)
        flat = value if isinstance(value, list) else [value]
        if not all(_is_number(v) for v in flat):
            raise ctx.fail(key, f"expected a number or a list of numbers, got {_kind(value)}")
    return value


def _grid_section(ctx: _Ctx, raw: Any) -> tuple[str, Any, dict[str, Any]]:
    grid = _table(ctx, "grid", raw)
    builder = grid.get("builder", "pebi")
    if builder not in BUILDERS:
        raise ctx.fail("grid.builder", f"expected one of {', '.join(map(repr, BUILDERS))}, "
                                       f"got {builder!r}")
    if "cell_size" not in grid:
        raise ctx.fail("grid.cell_size", "missing key (the background cell size, a number)")
    cs = grid["cell_size"]
    if builder in ("composite", *BUILDERS_3D) and isinstance(cs, list):
        n = 3 if builder in BUILDERS_3D else 2
        if len(cs) != n:
            raise ctx.fail("grid.cell_size", f"expected a number or "
                                             f"[{', '.join(['dx', 'dy', 'dz'][:n])}], got a "
                                             f"list of {len(cs)} items")
        cell_size: Any = tuple(_number(ctx, f"grid.cell_size[{i}]", c, positive=True)
                               for i, c in enumerate(cs))
    else:
        cell_size = _number(ctx, "grid.cell_size", cs, positive=True)
    func = _builder_function(builder)
    params = {n: p for n, p in inspect.signature(func).parameters.items()
              if p.kind is p.KEYWORD_ONLY}
    # the options a case file takes (the Python-function-only ones are not among them;
    # size_function is, as tables)
    known = sorted(n for n in params if n not in _NOT_GRID_OPTIONS and
                   (n not in _CALLABLE_ONLY or n == "size_function"))
    renamed = getattr(func, "__renamed__", {})  # old option names (docs/conventions.md)
    options: dict[str, Any] = {}
    for k, v in grid.items():
        if k in ("builder", "cell_size"):
            continue
        key = f"grid.{k}"
        if k in renamed and renamed[k] in params:
            warnings.warn(f"{ctx.source}: {key} is deprecated, write grid.{renamed[k]}",
                          DeprecationWarning, stacklevel=2)
            if renamed[k] in grid:
                raise ctx.fail(key, f"give {renamed[k]} only ({k} is its old name)")
            k = renamed[k]
        if k in _NOT_GRID_OPTIONS and k in params:
            raise ctx.fail(key, f"not a [grid] option: {_NOT_GRID_OPTIONS[k]}")
        if k not in params:
            close = difflib.get_close_matches(k, [*known, "builder", "cell_size"], n=1)
            hint = f"did you mean grid.{close[0]}? " if close else ""
            raise ctx.fail(key, f"unknown option of {func.__name__} (builder = {builder!r}); "
                                f"{hint}known options: {', '.join(known)}")
        if k == "size_function" and isinstance(v, list) and isinstance(cell_size, float):
            options[k] = _refinement_size_function(ctx, key, v, cell_size)
            continue
        if k in _CALLABLE_ONLY:
            hint = (" (size_function: a list of [[grid.size_function]] tables with points, "
                    "size and distance)" if k == "size_function" else "")
            raise ctx.fail(key, f"needs a Python function; not available in case files "
                                f"(use pebigrid.{func.__name__} from Python){hint}")
        options[k] = _check_option(ctx, key, v, params[k].default)
    return builder, cell_size, options


def _refinement_size_function(ctx: _Ctx, key: str, tables: list,
                              cell_size: float) -> Callable[[np.ndarray], np.ndarray]:
    """``size_function`` from ``[[grid.size_function]]`` tables: near each feature (a
    point, or a polyline of 2+ ``points``) the cells are ``size`` [m], growing linearly
    to ``cell_size`` at ``distance`` [m] from it; the smallest demand wins."""
    import shapely

    features = []
    rasters = []
    for i, t in enumerate(tables):
        k = f"{key}[{i}]"
        if not isinstance(t, dict):
            raise ctx.fail(k, f"expected a table with points, size and distance, got "
                              f"{_kind(t)}")
        if "raster" in t:
            rasters.append(_raster_size(ctx, k, t, cell_size))
            continue
        _unknown(ctx, k, t, ("points", "size", "distance"))
        for need in ("points", "size", "distance"):
            if need not in t:
                raise ctx.fail(f"{k}.{need}", "missing key")
        pts = _points(ctx, f"{k}.points", t["points"], allow_single=True, min_points=1)
        size = _number(ctx, f"{k}.size", t["size"], positive=True)
        dist = _number(ctx, f"{k}.distance", t["distance"], positive=True)
        if size > cell_size:
            raise ctx.fail(f"{k}.size", f"a refinement: expected at most cell_size = "
                                        f"{cell_size:g}, got {size:g}")
        geom = shapely.Point(pts[0]) if len(pts) == 1 else shapely.LineString(pts)
        features.append((geom, size / cell_size, dist))

    def size_function(xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        points = shapely.points(xy)
        out = np.ones(len(xy))
        for geom, rel, dist in features:
            d = shapely.distance(points, geom)
            out = np.minimum(out, rel + (1.0 - rel) * np.clip(d / dist, 0.0, 1.0))
        for size in rasters:
            out = np.minimum(out, size(xy) / cell_size)
        return out

    return size_function


def _raster_size(ctx: _Ctx, key: str, t: dict, cell_size: float) -> Callable:
    """A ``[[grid.size_function]]`` table with ``raster = "file.tif"``: the property-adapted
    size of :func:`pebigrid.geomodel.raster.raster_size_function`, from ``h_min`` where the
    property changes (or exceeds ``threshold``) to ``cell_size`` elsewhere."""
    from ..geomodel.raster import raster_size_function, read_raster

    _unknown(ctx, key, t, ("raster", "h_min", "threshold", "smooth", "grow", "log"))
    if "h_min" not in t:
        raise ctx.fail(f"{key}.h_min", "missing key (the cell size where the property "
                                       "changes fastest, or above the threshold)")
    h_min = _number(ctx, f"{key}.h_min", t["h_min"], positive=True)
    if h_min > cell_size:
        raise ctx.fail(f"{key}.h_min", f"expected at most cell_size = {cell_size:g}, got "
                                       f"{h_min:g}")
    path = ctx.path(f"{key}.raster", t["raster"])
    try:
        raster = read_raster(path)
    except ReadError as e:
        raise ctx.fail(f"{key}.raster", str(e)) from None
    ctx.note_crs(f"{key}.raster", raster.crs)
    kw: dict[str, Any] = {}
    if "threshold" in t:
        kw["threshold"] = _number(ctx, f"{key}.threshold", t["threshold"])
    if "smooth" in t:
        kw["smooth"] = _number(ctx, f"{key}.smooth", t["smooth"])
    if "grow" in t:
        if not isinstance(t["grow"], int) or isinstance(t["grow"], bool) or t["grow"] < 0:
            raise ctx.fail(f"{key}.grow", f"expected an integer >= 0, got {_kind(t['grow'])}")
        kw["grow"] = t["grow"]
    if "log" in t:
        if not isinstance(t["log"], bool):
            raise ctx.fail(f"{key}.log", f"expected true or false, got {_kind(t['log'])}")
        kw["log"] = t["log"]
    try:
        return raster_size_function(raster.values, raster.extent, h_min=h_min,
                                    h_max=cell_size, **kw)
    except PebigridError as e:
        raise ctx.fail(key, str(e)) from None


def _optimize_section(ctx: _Ctx, raw: Any) -> dict[str, Any] | None:
    opt = _table(ctx, "optimize", raw)
    method = opt.get("method", "cvt")
    if method in (None, "none", False):
        return None
    if method != "cvt":
        raise ctx.fail("optimize.method", f"expected \"cvt\" (or \"none\"), got {method!r}")
    from ..optimize.cvt import cpg_2d

    params = {n: p for n, p in inspect.signature(cpg_2d).parameters.items()
              if p.kind is p.KEYWORD_ONLY and n not in _NOT_OPTIMIZE_OPTIONS}
    known = sorted(["method", "algorithm", *(n for n in params if n != "method")])
    out: dict[str, Any] = {"method": "cvt"}
    for k, v in opt.items():
        if k == "method":
            continue
        key = f"optimize.{k}"
        name = "method" if k == "algorithm" else k
        if k == "method" or name not in params:
            close = difflib.get_close_matches(k, known, n=1)
            hint = f"did you mean optimize.{close[0]}? " if close else ""
            raise ctx.fail(key, f"unknown option of the CVT optimisation; {hint}known "
                                f"options: {', '.join(known)}")
        if name == "method":
            if v not in ("lbfgs", "lloyd"):
                raise ctx.fail(key, f"expected \"lbfgs\" or \"lloyd\", got {_kind(v)}")
        elif name == "seed":
            if not isinstance(v, int) or isinstance(v, bool):
                raise ctx.fail(key, f"expected an integer, got {_kind(v)}")
        else:
            _check_option(ctx, key, v, params[name].default)
        out[k] = v
    return out


def _integer(ctx: _Ctx, key: str, v: Any, minimum: int) -> int:
    if not isinstance(v, int) or isinstance(v, bool):
        raise ctx.fail(key, f"expected an integer, got {_kind(v)}")
    if v < minimum:
        raise ctx.fail(key, f"expected an integer >= {minimum}, got {v}")
    return int(v)


def _layers_section(ctx: _Ctx, raw: Any) -> Layers:
    lay = _table(ctx, "layers", raw)
    _unknown(ctx, "layers", lay, _LAYER_KEYS)
    if "thickness" not in lay:
        raise ctx.fail("layers.thickness", "missing key (a layer thickness [m] with count, "
                                           "or a list of thicknesses, top to bottom)")
    t = lay["thickness"]
    count = _integer(ctx, "layers.count", lay["count"], 1) if "count" in lay else None
    if isinstance(t, list):
        if not t:
            raise ctx.fail("layers.thickness", "expected at least one layer thickness, got "
                                               "an empty list")
        thickness = np.array([_number(ctx, f"layers.thickness[{i}]", v, positive=True)
                              for i, v in enumerate(t)])
        if count is not None and count != thickness.size:
            raise ctx.fail("layers.count", f"{count} layers, but layers.thickness lists "
                                           f"{thickness.size} thicknesses")
    else:
        one = _number(ctx, "layers.thickness", t, positive=True)
        if count is None:
            raise ctx.fail("layers.count", f"missing key (the number of layers of "
                                           f"thickness {one:g}; or give a list of "
                                           f"thicknesses)")
        thickness = np.full(count, one)
    z_top = _number(ctx, "layers.z_top", lay["z_top"]) if "z_top" in lay else 0.0
    fold = lay.get("fold")
    fold_raster = None
    if "fold_file" in lay:
        if fold not in (None, "raster"):
            raise ctx.fail("layers.fold_file", f"a depth-shift raster is fold = \"raster\"; "
                                               f"got fold = {fold!r} as well")
        from ..geomodel.raster import read_raster

        path = ctx.path("layers.fold_file", lay["fold_file"])
        try:
            fold_raster = read_raster(path)
        except ReadError as e:
            raise ctx.fail("layers.fold_file", str(e)) from None
        ctx.note_crs("layers.fold_file", fold_raster.crs)
        fold = "raster"
    elif fold == "raster":
        raise ctx.fail("layers.fold", "fold = \"raster\" needs fold_file = \"shift.tif\"")
    if fold in (None, "none", False):
        fold = None
        for k in ("fold_amplitude", "fold_scale"):
            if k in lay:
                raise ctx.fail(f"layers.{k}", f"needs a fold: add fold = "
                                              f"{' or '.join(map(repr, FOLDS))}")
    elif fold not in FOLDS:
        raise ctx.fail("layers.fold", f"expected {' or '.join(map(repr, FOLDS))} (or "
                                      f"\"none\"), got {_kind(fold)}")
    amplitude = _number(ctx, "layers.fold_amplitude", lay["fold_amplitude"]) \
        if "fold_amplitude" in lay else 1.0
    scale = None
    if "fold_scale" in lay:
        v = lay["fold_scale"]
        if isinstance(v, list):
            if len(v) != 2:
                raise ctx.fail("layers.fold_scale", f"expected a number or [sx, sy], got a "
                                                    f"list of {len(v)} items")
            scale = tuple(_number(ctx, f"layers.fold_scale[{i}]", c, positive=True)
                          for i, c in enumerate(v))
        else:
            s = _number(ctx, "layers.fold_scale", v, positive=True)
            scale = (s, s)
    erode: dict[str, tuple[int, ...] | None] = {}
    for k in ("erode_top", "erode_bottom"):
        key = f"layers.{k}"
        if k not in lay:
            erode[k] = None
            continue
        v = lay[k]
        if isinstance(v, list):
            if not v:
                raise ctx.fail(key, "expected one number of layers per compartment, got an "
                                    "empty list")
            erode[k] = tuple(_integer(ctx, f"{key}[{i}]", c, 0) for i, c in enumerate(v))
        else:
            erode[k] = (_integer(ctx, key, v, 0),)
    return Layers(thickness=thickness, z_top=z_top, fold=fold, fold_amplitude=amplitude,
                  fold_scale=scale, fold_raster=fold_raster, erode_top=erode["erode_top"],
                  erode_bottom=erode["erode_bottom"])


def parse_case(data: Mapping[str, Any], *, source: str = "<case>",
               folder: str | os.PathLike | None = None) -> Case:
    """Validate the content of a case file (a mapping, as TOML or JSON give it).

    Parameters
    ----------
    data : mapping
        The case, structured as the case file (see ``docs/case-files.md``).
    source : str
        Name of the case in messages (the file name).
    folder : path, optional
        Folder that relative paths are relative to (default: the current folder).

    Returns
    -------
    Case

    Raises
    ------
    CaseFileError
        Naming ``source``, the key and the problem.
    """
    ctx = _Ctx(source, Path(folder) if folder is not None else Path.cwd())
    if not isinstance(data, Mapping):
        raise ctx.fail("", f"expected a table at the top, got {_kind(data)}")
    _unknown(ctx, "", data, _TOP_KEYS)
    title = data.get("title", "")
    for k in ("title", "description"):
        if not isinstance(data.get(k, ""), str):
            raise ctx.fail(k, f"expected a string, got {_kind(data[k])}")

    raw_grid = data.get("grid")
    is_3d = isinstance(raw_grid, dict) and raw_grid.get("builder") in BUILDERS_3D
    if "domain" not in data:
        raise ctx.fail("domain", "missing section [domain] (size = [W, H, D], optionally "
                                 "origin)" if is_3d else
                       "missing section [domain] (size, boundary or boundary_file)")
    dom = _table(ctx, "domain", data["domain"])
    origin = None
    if is_3d:
        for k in ("boundary", "boundary_file"):
            if k in dom:
                raise ctx.fail(f"domain.{k}", f"not available with builder = "
                                              f"{raw_grid['builder']!r} (3D: a box); give "
                                              f"size = [W, H, D] and optionally origin = "
                                              f"[x, y, z]")
        _unknown(ctx, "domain", dom, ("size", "origin", "crs"))
        if "size" not in dom:
            raise ctx.fail("domain.size", "missing key (the box [W, H, D])")
        s = dom["size"]
        if not isinstance(s, list) or len(s) != 3:
            raise ctx.fail("domain.size", f"expected [width, height, depth], got "
                                          f"{_kind(s)}" + (f" of {len(s)} items"
                                                           if isinstance(s, list) else ""))
        if "origin" in dom:
            o = dom["origin"]
            if not isinstance(o, list) or len(o) != 3:
                raise ctx.fail("domain.origin", f"expected [x, y, z], got {_kind(o)}")
            origin = tuple(_number(ctx, f"domain.origin[{i}]", v) for i, v in enumerate(o))
    _unknown(ctx, "domain", dom, ("size", "origin") if is_3d else
             ("size", "origin", "boundary", "boundary_file", "crs"))
    if not is_3d and "origin" in dom:
        if "size" not in dom:
            raise ctx.fail("domain.origin", "places the size = [W, H] box; a boundary is "
                                            "already in map coordinates")
        o = dom["origin"]
        if not isinstance(o, list) or len(o) != 2:
            raise ctx.fail("domain.origin", f"expected [x, y], got {_kind(o)}")
        origin = tuple(_number(ctx, f"domain.origin[{i}]", v) for i, v in enumerate(o))
    given = [k for k in ("size", "boundary", "boundary_file") if k in dom]
    if len(given) != 1:
        raise ctx.fail("domain", "missing key: give one of size, boundary, boundary_file"
                       if not given else f"give only one of {', '.join(given)}")
    domain_size = boundary = None
    if "size" in dom:
        s = dom["size"]
        if not is_3d and (not isinstance(s, list) or len(s) != 2):
            raise ctx.fail("domain.size", f"expected [width, height], got {_kind(s)}")
        domain_size = tuple(_number(ctx, f"domain.size[{i}]", v, positive=True)
                            for i, v in enumerate(s))
    elif "boundary" in dom:
        boundary = _points(ctx, "domain.boundary", dom["boundary"], min_points=3)
    else:
        boundary = _boundary_file(ctx, "domain.boundary_file", dom["boundary_file"])

    def both(a: str, b: str) -> Any:
        if a in data and b in data:
            raise ctx.fail(b, f"give {a} or {b}, not both (they are the same)")
        return (a, data[a]) if a in data else (b, data[b]) if b in data else (a, [])

    fk, fv = both("faults", "face_constraints")
    dim = 3 if is_3d else 2
    faults = _constraints(ctx, fk, fv, wells=False, dim=dim)
    wk, wv = both("wells", "cell_constraints")
    wells = _constraints(ctx, wk, wv, wells=True, dim=dim)

    if "grid" not in data:
        raise ctx.fail("grid", "missing section [grid] (at least cell_size)")
    builder, cell_size, options = _grid_section(ctx, data["grid"])
    if is_3d:
        for k, what in (("optimize", "CVT optimisation"), ("layers", "layering")):
            if k in data:
                raise ctx.fail(k, f"[{k}] ({what}) is for 2D builders only; builder = "
                                  f"{builder!r} builds a 3D grid directly (remove [{k}])")
    optimize = _optimize_section(ctx, data["optimize"]) if "optimize" in data else None
    layers = _layers_section(ctx, data["layers"]) if "layers" in data else None

    fracture_sets = _fracture_sets(ctx, data.get("fracture_sets", []), 3 if is_3d else 2)
    out = _table(ctx, "output", data.get("output", {}))
    _unknown(ctx, "output", out, _OUTPUT_KEYS)
    paths = {k: ctx.path(f"output.{k}", out[k]) if k in out else None
             for k in ("file", "plot", "report", "wells")}
    wopts = _table(ctx, "output.options", out.get("options", {}))
    return Case(source=source, folder=ctx.folder, builder=builder, cell_size=cell_size,
                domain_size=domain_size, boundary=boundary,
                faults=[p for _, p, _ in faults], fault_names=[n for n, _, _ in faults],
                wells=[p for _, p, _ in wells], well_names=[n for n, _, _ in wells],
                fault_refs=[r for _, _, r in faults], well_refs=[r for _, _, r in wells],
                fracture_sets=fracture_sets,
                options=options, optimize=optimize, output_file=paths["file"],
                plot=paths["plot"], report=paths["report"], wells_file=paths["wells"],
                write_options=dict(wopts),
                title=title, layers=layers, origin=origin,
                crs=ctx.case_crs(dom.get("crs")))


# -------------------------------------------------------------------------- building
def build_case(case: Case, progress: Progress | None = None, *,
               layers: bool = True) -> Grid:
    """Build the grid a case describes.

    Parameters
    ----------
    case : Case
        From :func:`load_case` or :func:`parse_case`.
    progress : callable, optional
        ``progress(stage, iteration, total)`` after every background smoothing
        (``"background"``,
        ``pebi`` builder only) and CVT (``"cvt"``) iteration; ``total`` is the iteration
        cap.  Its return value is ignored.
    layers : bool, default True
        Apply the case's ``[layers]`` section (:func:`layer_case`); False returns the
        areal (2D) grid.

    Returns
    -------
    Grid
        2D, or the layered 3D grid when the case has ``[layers]`` (and ``layers``).

    Raises
    ------
    PebigridError
        The builder's errors (bad geometry, conflicting constraints), with the case
        file's name in front of the message.
    """
    if case.fracture_sets:
        case = realise(case, 0)
    func = _builder_function(case.builder)
    kw: dict[str, Any] = dict(case.options)
    if case.dim == 3:
        kw["face_constraints"] = list(case.faults)
        kw["cell_constraints"] = list(case.wells)
        if case.origin is not None:
            kw["origin"] = case.origin
        try:
            return _with_case_info(func(case.cell_size, case.domain_size, **kw), case)
        except PebigridError as e:
            raise _prefixed(e, f"{case.source}: ", case) from e
    if case.boundary is not None:
        kw["boundary"] = case.boundary
    if case.origin is not None:
        kw["origin"] = case.origin
    kw["face_constraints"] = list(case.faults)
    kw["cell_constraints"] = list(case.wells)
    params = inspect.signature(func).parameters
    if progress is not None and "callback" in params:
        total = kw.get("max_iter", params["max_iter"].default if "max_iter" in params
                       else None)

        def dm_callback(iteration, points, max_move):
            progress("background", int(iteration), total)

        kw["callback"] = dm_callback
    if case.optimize is not None:
        opts = {("method" if k == "algorithm" else k): v
                for k, v in case.optimize.items() if k != "method"}
        if progress is not None:
            cvt_total = opts.get("max_iter", 50)

            def cvt_callback(iteration, energy, grad_norm):
                progress("cvt", int(iteration), cvt_total)

            opts["callback"] = cvt_callback
        kw["optimize"] = "cvt"
        kw["optimize_options"] = opts
    try:
        grid = _with_case_info(func(case.cell_size, case.domain_size, **kw), case)
    except PebigridError as e:
        raise _prefixed(e, f"{case.source}: ", case) from e
    return layer_case(case, grid) if layers else grid


def _with_case_info(grid: Grid, case: Case) -> Grid:
    """``grid`` with the case's well names in ``info["well_names"]`` (for the completion
    tables, :func:`pebigrid.well_completions`) and its CRS in ``info["crs"]``."""
    info = dict(grid._info)
    if case.well_names:
        info["well_names"] = tuple(case.well_names)
    if case.crs:
        info["crs"] = case.crs
    return dataclasses.replace(grid, _info=info) if info != grid._info else grid


_CONSTRAINT_REF = re.compile(r"\b(face|cell)(?:_constraints\[(\d+)\]| constraint (\d+)\b)")


def in_case_terms(text: str, case: Case) -> str:
    """``text`` (a builder's message) with the constraints named as the case file names
    them: ``face_constraints[3]`` / ``face constraint 3`` become ``faults[1]#F2`` (and
    the entry's ``name``, where it has one), ``cell constraint 0`` becomes ``wells[0]``.

    Examples
    --------
    >>> case = parse_case({"domain": {"size": [1.0, 1.0]}, "grid": {"cell_size": 0.1},
    ...                    "faults": [{"name": "F1", "points": [[0.1, 0.1], [0.9, 0.9]]}],
    ...                    "wells": [{"points": [0.5, 0.2]}]})
    >>> in_case_terms("face_constraints[0] meets cell constraint 0", case)
    "faults[0] ('F1') meets wells[0]"
    """
    def named(m: re.Match) -> str:
        refs, names = ((case.fault_refs, case.fault_names) if m.group(1) == "face" else
                       (case.well_refs, case.well_names))
        i = int(m.group(2) or m.group(3))
        if i >= len(refs):
            return m.group(0)
        ref, name = refs[i], names[i]
        return ref if name in (ref, "") else f"{ref} ({name!r})"

    return _CONSTRAINT_REF.sub(named, text)


def _prefixed(e: PebigridError, prefix: str, case: Case | None = None) -> PebigridError:
    text = str(e) if case is None else in_case_terms(str(e), case)
    try:
        return type(e)(f"{prefix}{text}")
    except Exception:  # pragma: no cover - a subclass with another signature
        return e


def layer_case(case: Case, grid_2d: Grid) -> Grid:
    """Apply the ``[layers]`` section of a case to its areal grid.

    :func:`pebigrid.make_layered_grid` with the layer thicknesses and ``z_top``, then
    :func:`pebigrid.geomodel.erode_layers` with the per-compartment counts
    (compartments of :func:`pebigrid.compartments` of ``grid_2d``), then
    :func:`pebigrid.geomodel.shift_depth` with the fold.

    Parameters
    ----------
    case : Case
    grid_2d : Grid
        The areal grid, :func:`build_case` with ``layers=False``.

    Returns
    -------
    Grid
        ``grid_2d`` itself when the case has no ``[layers]``; else the 3D grid, with
        ``info["compartment"]`` when eroded.

    Raises
    ------
    CaseFileError
        ``erode_top`` / ``erode_bottom`` do not give one value per compartment, a
        compartment would lose all its layers, or the fold makes surfaces cross
        (naming the file and the key).

    Examples
    --------
    >>> case = parse_case({"domain": {"size": [2.0, 1.0]},
    ...                    "grid": {"builder": "composite", "cell_size": 0.5},
    ...                    "layers": {"thickness": [1.0, 2.0], "z_top": 100.0}})
    >>> G = build_case(case)
    >>> G.dim, G.num_cells, float(G.nodes[:, 2].min()), float(G.nodes[:, 2].max())
    (3, 16, 100.0, 103.0)
    """
    spec = case.layers
    if spec is None:
        return grid_2d
    from ..geomodel.layers import erode_layers, peaks, shift_depth
    from ..grid.cells import compartments
    from ..grid.layered import make_layered_grid

    ctx = _Ctx(case.source, case.folder)
    try:
        G = make_layered_grid(grid_2d, spec.thickness, z_top=spec.z_top)
    except PebigridError as e:
        raise ctx.fail("layers", str(e)) from e
    if spec.erode_top is not None or spec.erode_bottom is not None:
        comp = compartments(grid_2d)
        ncomp = int(comp.max()) + 1 if comp.size else 0
        counts = {}
        for k in ("erode_top", "erode_bottom"):
            v = getattr(spec, k)
            if v is None:
                v = (0,)
            if len(v) == 1:
                v = v * ncomp
            elif len(v) != ncomp:
                raise ctx.fail(f"layers.{k}", f"expected one number of layers per "
                                              f"compartment of the areal grid ({ncomp}, "
                                              f"numbered as pebigrid.compartments numbers "
                                              f"them), got {len(v)}")
            counts[k] = np.asarray(v, np.int64)
        try:
            G, _ = erode_layers(G, comp, counts["erode_top"], counts["erode_bottom"])
        except PebigridError as e:
            key = "layers." + "/".join(k for k in ("erode_top", "erode_bottom")
                                       if getattr(spec, k) is not None)
            raise ctx.fail(key, str(e)) from e
    if spec.fold == "peaks":
        b = case.boundary_polygon
        lo, hi = b.min(axis=0), b.max(axis=0)
        centre = 0.5 * (lo + hi)
        sx, sy = spec.fold_scale if spec.fold_scale is not None else tuple(hi - lo)
        amp = spec.fold_amplitude

        def fold(x: np.ndarray, y: np.ndarray) -> np.ndarray:
            return amp * peaks(6.0 * (x - centre[0]) / sx, 6.0 * (y - centre[1]) / sy)

        try:
            G = shift_depth(G, fold)
        except PebigridError as e:
            raise ctx.fail("layers.fold", str(e)) from e
    elif spec.fold == "raster":
        raster, amp = spec.fold_raster, spec.fold_amplitude

        def shift(x: np.ndarray, y: np.ndarray) -> np.ndarray:
            return amp * raster(np.column_stack([np.ravel(x), np.ravel(y)])).reshape(
                np.shape(x))

        try:
            G = shift_depth(G, shift)
        except PebigridError as e:
            raise ctx.fail("layers.fold_file", str(e)) from e
    return _with_case_info(G, case)


# ----------------------------------------------------------------- example cases
_EXAMPLE_SETTINGS: dict[str, dict[str, Any]] = {
    # the chapter's choices: Branets pebiGrid2D(max(|bdr|)/50, interpolateFC)
    "branets": {"builder": "pebi", "divisor": 50, "interpolate_fc": True},
    "fractures": {"builder": "composite", "divisor": 50},
    "geothermal": {"builder": "pebi", "divisor": 50},
}


def example_case(name: str) -> dict[str, Any]:
    """A self-contained case (data inline) for a bundled example, as a dict.

    Parameters
    ----------
    name : str
        One of :func:`pebigrid.list_examples`.

    Returns
    -------
    dict
        Structured as a case file; :func:`case_to_toml` writes it, :func:`parse_case`
        reads it.

    Examples
    --------
    >>> case = example_case("geothermal")
    >>> case["grid"]["builder"], len(case["faults"]), len(case["wells"])
    ('pebi', 3, 8)
    """
    from .examples import load_example

    ex = load_example(name)
    short = ex["name"]
    settings = _EXAMPLE_SETTINGS[short]
    b = ex["boundary"]
    # the chapter's h = max(bdr(:)) / 50 (Branets: 14.4)
    extent = float(np.max(b)) if ex["domain"] is None else float(max(ex["domain"]))
    cell_size = float(f"{extent / settings['divisor']:.3g}")
    case: dict[str, Any] = {"title": short, "description": ex["description"]}
    if ex["domain"] is not None:
        case["domain"] = {"size": [float(v) for v in ex["domain"]]}
    else:
        case["domain"] = {"boundary": b.tolist()}
    faults = [("fault", f) for f in ex["faults"]] + [("fracture", f) for f in ex["fractures"]]
    count: dict[str, int] = {}
    case["faults"] = []
    for kind, pts in faults:
        k = count[kind] = count.get(kind, -1) + 1
        case["faults"].append({"name": f"{kind} {k}", "points": pts.tolist()})
    if ex["wells"]:
        case["wells"] = [{"name": f"well {k}",
                          "points": (w[0] if len(w) == 1 else w).tolist()}
                         for k, w in enumerate(ex["wells"])]
    grid: dict[str, Any] = {"builder": settings["builder"], "cell_size": cell_size}
    if settings.get("interpolate_fc"):
        grid["interpolate_fc"] = True
    case["grid"] = grid
    case["output"] = {"file": f"{short}.vtu", "plot": f"{short}.png"}
    return case


def _toml_value(v: Any, indent: str = "") -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # a TOML basic string
    if isinstance(v, (list, tuple)):
        items = [_toml_value(x) for x in v]
        one = "[" + ", ".join(items) + "]"
        if len(one) + len(indent) <= 88 or not all(isinstance(x, (list, tuple)) for x in v):
            return one
        inner = indent + "    "
        return "[\n" + "".join(f"{inner}{s},\n" for s in items) + indent + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _toml_key(k: str) -> str:
    return k if k and all(c.isalnum() or c in "_-" for c in k) else json.dumps(k)


def case_to_toml(case: Mapping[str, Any], header: str = "") -> str:
    """A case (a mapping structured as a case file) as TOML text.

    Top-level scalars first, then tables (``[domain]``), then arrays of tables
    (``[[faults]]``); ``header`` lines are written as comments at the top.

    Examples
    --------
    >>> print(case_to_toml({"domain": {"size": [1.0, 2.0]}, "grid": {"cell_size": 0.1}}))
    [domain]
    size = [1.0, 2.0]
    <BLANKLINE>
    [grid]
    cell_size = 0.1
    <BLANKLINE>
    """
    lines = [f"# {ln}".rstrip() for ln in header.splitlines()]
    scalars = {k: v for k, v in case.items() if not isinstance(v, (dict, list)) or
               (isinstance(v, list) and not all(isinstance(x, dict) for x in v)) or v == []}
    for k, v in scalars.items():
        if v == []:
            continue
        lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
    if lines:
        lines.append("")
    for k, v in case.items():
        if isinstance(v, dict):
            lines.append(f"[{_toml_key(k)}]")
            lines += [f"{_toml_key(a)} = {_toml_value(b)}" for a, b in v.items()]
            lines.append("")
    for k, v in case.items():
        if isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for entry in v:
                lines.append(f"[[{_toml_key(k)}]]")
                lines += [f"{_toml_key(a)} = {_toml_value(b)}" for a, b in entry.items()]
                lines.append("")
    return "\n".join(lines)
