"""Fault traces, well paths and outlines from GIS files, with their coordinate reference
system (CRS).

Shapefiles, GeoPackages and FlatGeobuf files are read with pyogrio (GDAL; ``pip install
"pebigrid[gis]"``) and shapely; GeoJSON needs neither.  The features come back as a GeoJSON
``FeatureCollection`` (a plain dict), so that case files read every format through one
path, and the CRS as the file states it -- an authority code such as ``EPSG:32632`` where
GDAL finds one, else the WKT; for GeoJSON, the name of its ``crs`` member (RFC 7946
GeoJSON has none: then ``None``).  pebigrid never reprojects: every file of a case must be
in one CRS, which the grid keeps (``G.info["crs"]``) and the VTU writer stores.

Examples
--------
>>> from pebigrid.cases.gis import geojson_crs
>>> geojson_crs({"type": "FeatureCollection", "features": [],
...              "crs": {"type": "name", "properties": {"name": "EPSG:32632"}}})
'EPSG:32632'
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from ..errors import ReadError

__all__ = ["OGR_SUFFIXES", "geojson_crs", "read_vector"]

#: file extensions read through pyogrio (GDAL's vector drivers)
OGR_SUFFIXES = (".shp", ".gpkg", ".fgb")


def geojson_crs(obj: Any) -> str | None:
    """The CRS a GeoJSON object names (the 2008 ``crs`` member: ``{"type": "name",
    "properties": {"name": ...}}``, or a ``link``'s ``href``), or None."""
    crs = obj.get("crs") if isinstance(obj, dict) else None
    if not isinstance(crs, dict):
        return None
    props = crs.get("properties")
    if not isinstance(props, dict):
        return None
    value = props.get("name") if crs.get("type") == "name" else props.get("href")
    return str(value) if value else None


def read_vector(path: str | os.PathLike, layer: str | int | None = None
                ) -> tuple[dict[str, Any], str | None]:
    """The features of a shapefile, GeoPackage or FlatGeobuf file and its CRS.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.shp`` (with its ``.shx``/``.dbf``/``.prj`` beside it), ``.gpkg`` or ``.fgb``.
    layer : str or int, optional
        The layer of a multi-layer file (GeoPackage); default: the first.

    Returns
    -------
    (dict, str or None)
        A GeoJSON ``FeatureCollection`` (each feature's ``properties`` hold the file's
        attribute fields, so a ``name`` field names the feature) and the CRS: an
        authority code (``"EPSG:32632"``) or WKT, None where the file states none.

    Raises
    ------
    ReadError
        pyogrio is not installed, or the file cannot be read.
    """
    try:
        import pyogrio
        import shapely
    except ImportError:
        raise ReadError(f"reading {Path(path).suffix} files needs pyogrio: pip install "
                        f"\"pebigrid[gis]\" (or give the features as GeoJSON or CSV)"
                        ) from None
    try:
        meta, _, geometry, fields = pyogrio.raw.read(str(path), layer=layer)
    except Exception as e:  # noqa: BLE001 -- GDAL's errors are many and not ours
        raise ReadError(f"cannot read {str(path)!r}: {e}") from None
    names = list(meta.get("fields", []))
    features = []
    for i, wkb in enumerate(geometry):
        geom = None if wkb is None else json.loads(shapely.to_geojson(shapely.from_wkb(wkb)))
        props = {n: _plain(fields[k][i]) for k, n in enumerate(names)}
        features.append({"type": "Feature", "geometry": geom, "properties": props})
    crs = meta.get("crs")
    return {"type": "FeatureCollection", "features": features}, (str(crs) if crs else None)


def _plain(value: Any) -> Any:
    """A numpy scalar of an attribute field as the Python value JSON would give."""
    return value.item() if hasattr(value, "item") else value
