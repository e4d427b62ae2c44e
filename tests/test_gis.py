"""Faults and outlines from GIS files (shapefile, GeoPackage, GeoJSON) keep their CRS into
the grid and its VTU file."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

import pebigrid
from pebigrid.cli import main

pyogrio = pytest.importorskip("pyogrio")
shapely = pytest.importorskip("shapely")

# a 4 km x 3 km block in UTM zone 32N (map coordinates: 10^5-10^6 m)
X0, Y0 = 512_000.0, 5_403_000.0
OUTLINE = [[X0, Y0], [X0 + 4000, Y0], [X0 + 4000, Y0 + 3000], [X0, Y0 + 3000]]
FAULTS = {"F1": [[X0 + 500, Y0 + 400], [X0 + 3400, Y0 + 2500]],
          "F2": [[X0 + 800, Y0 + 2600], [X0 + 2200, Y0 + 900], [X0 + 3000, Y0 + 300]]}
UTM32 = "EPSG:32632"


def _write(path, geoms, names, geometry_type, crs=UTM32, driver=None):
    wkb = np.array([shapely.to_wkb(g) for g in geoms], dtype=object)
    pyogrio.raw.write(str(path), wkb, [np.array(names, dtype=object)], fields=["name"],
                      crs=crs, geometry_type=geometry_type, driver=driver)


def _case(tmp_path, faults_file="faults.shp", outline_file="outline.gpkg", extra=""):
    text = (f'[domain]\nboundary_file = "{outline_file}"\n{extra}\n'
            f'[[faults]]\nfile = "{faults_file}"\n\n'
            '[grid]\nbuilder = "pebi"\ncell_size = 250.0\n')
    (tmp_path / "case.toml").write_text(text)
    return tmp_path / "case.toml"


@pytest.fixture
def gis_files(tmp_path):
    _write(tmp_path / "faults.shp", [shapely.LineString(p) for p in FAULTS.values()],
           list(FAULTS), "LineString", driver="ESRI Shapefile")
    _write(tmp_path / "outline.gpkg", [shapely.Polygon(OUTLINE)], ["block"], "Polygon",
           driver="GPKG")
    return tmp_path


def test_shapefile_and_geopackage_round_trip_their_crs_into_the_vtu(gis_files, capsys):
    case = _case(gis_files)
    out = gis_files / "grid.vtu"
    assert main(["build", str(case), "-o", str(out), "--plot", str(gis_files / "g.png")]) == 0
    G = pebigrid.read(out)
    assert G.info["crs"] == UTM32
    # the faults, by name and as traced: their faces lie on the shapefile's lines
    loaded = pebigrid.load_case(case)
    assert loaded.fault_names == [f"faults[0]#{n}" for n in FAULTS] and loaded.crs == UTM32
    for k, pts in enumerate(FAULTS.values()):
        np.testing.assert_allclose(loaded.faults[k], pts)
        length = sum(np.linalg.norm(np.diff(pts, axis=0), axis=1))
        assert G.geometry.face_areas[G.face_constraint == k].sum() == pytest.approx(length)
    assert G.geometry.cell_volumes.sum() == pytest.approx(4000 * 3000)
    # ParaView / VTK see it as FieldData, a string array
    vtk = pytest.importorskip("vtk")
    reader = vtk.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(out))
    reader.Update()
    crs = reader.GetOutput().GetFieldData().GetAbstractArray("crs")
    assert crs is not None and crs.GetValue(0) == UTM32
    capsys.readouterr()


def test_geojson_crs_member_is_kept(tmp_path):
    fc = {"type": "FeatureCollection",
          "crs": {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::32632"}},
          "features": [{"type": "Feature", "properties": {"name": n},
                        "geometry": {"type": "LineString", "coordinates": p}}
                       for n, p in FAULTS.items()]}
    (tmp_path / "faults.geojson").write_text(json.dumps(fc))
    (tmp_path / "outline.csv").write_text("x,y\n" + "\n".join(f"{x},{y}" for x, y in OUTLINE))
    case = pebigrid.load_case(_case(tmp_path, "faults.geojson", "outline.csv"))
    assert case.crs == "urn:ogc:def:crs:EPSG::32632"
    G = pebigrid.build_case(case)
    assert G.info["crs"] == case.crs
    pebigrid.write(G, tmp_path / "g.vtu")
    assert pebigrid.read(tmp_path / "g.vtu").info["crs"] == case.crs


def test_declared_crs_and_files_must_agree(gis_files):
    case = pebigrid.load_case(_case(gis_files, extra=f'crs = "{UTM32}"'))
    assert case.crs == UTM32
    with pytest.raises(pebigrid.CaseFileError, match="different coordinate reference systems"):
        pebigrid.load_case(_case(gis_files, extra='crs = "EPSG:4326"'))
    _write(gis_files / "other.gpkg", [shapely.Polygon(OUTLINE)], ["block"], "Polygon",
           crs="EPSG:25832", driver="GPKG")
    with pytest.raises(pebigrid.CaseFileError, match="reproject them to one"):
        pebigrid.load_case(_case(gis_files, outline_file="other.gpkg"))


def test_no_crs_anywhere_is_none(tmp_path):
    _csvs(tmp_path)
    case = pebigrid.load_case(_case(tmp_path, "f.csv", "o.csv"))
    assert case.crs is None
    G = pebigrid.build_case(case)
    assert "crs" not in G.info


def _csvs(tmp_path):
    (tmp_path / "o.csv").write_text("x,y\n" + "\n".join(f"{x},{y}" for x, y in OUTLINE))
    (tmp_path / "f.csv").write_text("x,y,id\n" + "\n".join(
        f"{x},{y},{n}" for n, pts in FAULTS.items() for x, y in pts))


def test_missing_or_broken_gis_file_is_a_case_file_error(tmp_path):
    (tmp_path / "outline.csv").write_text("x,y\n" + "\n".join(f"{x},{y}" for x, y in OUTLINE))
    with pytest.raises(pebigrid.CaseFileError, match="no such file"):
        pebigrid.load_case(_case(tmp_path, "nothing.shp", "outline.csv"))
    (tmp_path / "broken.gpkg").write_bytes(b"not a geopackage")
    with pytest.raises(pebigrid.CaseFileError, match="cannot read"):
        pebigrid.load_case(_case(tmp_path, "broken.gpkg", "outline.csv"))


@pytest.mark.parametrize("name", ["g.mat", "g.npz", "MESH", "g.uge"])
def test_crs_beside_formats_without_a_place_for_it(tmp_path, name):
    G = pebigrid.pebi_grid_2d(0.25, (1, 1))
    G = dataclasses.replace(G, _info={**G.info, "crs": UTM32})
    pebigrid.write(G, tmp_path / name)
    side = pebigrid.io.crs_sidecar(tmp_path / name)
    assert side.read_text().strip() == UTM32
    if name in ("g.mat", "g.npz"):  # (MESH and .uge hold no grid to read back)
        assert pebigrid.read(tmp_path / name).info["crs"] == UTM32
    # a grid without a CRS written over it removes the stale sidecar
    pebigrid.write(pebigrid.pebi_grid_2d(0.25, (1, 1)), tmp_path / name)
    assert not side.exists()
