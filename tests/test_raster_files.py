"""Rasters from GeoTIFF files (rasterio): read north-up, CRS kept, used by case files."""

from __future__ import annotations

import numpy as np
import pytest

import pebigrid
from pebigrid.geomodel.raster import channelised_field, read_raster

rasterio = pytest.importorskip("rasterio")
from rasterio.transform import from_origin  # noqa: E402

X0, Y0, DX = 512_000.0, 5_403_000.0, 10.0


def _tif(path, values, crs="EPSG:32632", nodata=None):
    """``values`` (ny, nx), row 0 at y0 (pebigrid's way), written north-up as GDAL does."""
    ny, nx = values.shape
    with rasterio.open(path, "w", driver="GTiff", width=nx, height=ny, count=1,
                       dtype="float64", crs=crs, nodata=nodata,
                       transform=from_origin(X0, Y0 + ny * DX, DX, DX)) as dst:
        dst.write(values[::-1], 1)


def test_read_raster_north_up_to_row_0_at_y0(tmp_path):
    v = np.arange(12.0).reshape(3, 4)  # row 0 at y0
    _tif(tmp_path / "v.tif", v)
    r = read_raster(tmp_path / "v.tif")
    np.testing.assert_array_equal(r.values, v)
    assert r.extent == (X0, X0 + 40.0, Y0, Y0 + 30.0) and r.crs == "EPSG:32632"
    # pixel centres give the pixels back
    assert r([[X0 + 5.0, Y0 + 5.0], [X0 + 35.0, Y0 + 25.0]]).tolist() == [0.0, 11.0]


def test_no_data_pixels_are_refused(tmp_path):
    v = np.ones((4, 4))
    v[1, 2] = -9999.0
    _tif(tmp_path / "hole.tif", v, nodata=-9999.0)
    with pytest.raises(pebigrid.ReadError, match="1 no-data or non-finite pixels"):
        read_raster(tmp_path / "hole.tif")


def test_case_file_size_function_from_a_geotiff(tmp_path):
    """A permeability GeoTIFF sizes the cells (small in the channels), and its CRS goes
    with the grid."""
    perm = channelised_field((60, 60), seed=3)
    _tif(tmp_path / "perm.tif", perm)
    w = 60 * DX
    (tmp_path / "c.toml").write_text(
        f'[domain]\nboundary = [[{X0}, {Y0}], [{X0 + w}, {Y0}], [{X0 + w}, {Y0 + w}], '
        f'[{X0}, {Y0 + w}]]\n[grid]\ncell_size = 40.0\n'
        '[[grid.size_function]]\nraster = "perm.tif"\nh_min = 10.0\n'
        f'threshold = {float(np.quantile(perm, 0.85))}\n')
    case = pebigrid.load_case(tmp_path / "c.toml")
    assert case.crs == "EPSG:32632"
    G = pebigrid.build_case(case)
    assert G.info["crs"] == "EPSG:32632"
    r = read_raster(tmp_path / "perm.tif")
    high = r(G.geometry.cell_centroids) > np.quantile(perm, 0.85)
    vol = G.geometry.cell_volumes
    assert np.median(vol[high]) < 0.5 * np.median(vol[~high])


def test_layers_folded_by_a_depth_shift_raster(tmp_path):
    """``[layers] fold_file``: every node moves by the raster's value at its (x, y)."""
    ny = nx = 20
    xs = X0 + (np.arange(nx) + 0.5) * DX
    shift = np.tile(0.02 * (xs - X0) - 2.0, (ny, 1))  # linear in x: bilinear is exact
    _tif(tmp_path / "shift.tif", shift)
    w = nx * DX
    base = (f'[domain]\nboundary = [[{X0}, {Y0}], [{X0 + w}, {Y0}], [{X0 + w}, {Y0 + w}], '
            f'[{X0}, {Y0 + w}]]\n[grid]\ncell_size = 40.0\n'
            '[layers]\nthickness = 5.0\ncount = 3\nz_top = 1000.0\n')
    (tmp_path / "flat.toml").write_text(base)
    (tmp_path / "fold.toml").write_text(base + 'fold_file = "shift.tif"\n')
    flat = pebigrid.build_case(pebigrid.load_case(tmp_path / "flat.toml"))
    case = pebigrid.load_case(tmp_path / "fold.toml")
    assert case.layers.fold == "raster" and case.crs == "EPSG:32632"
    folded = pebigrid.build_case(case)
    x = np.clip(flat.nodes[:, 0], xs[0], xs[-1])  # constant beyond the outer centres
    np.testing.assert_allclose(folded.nodes[:, 2] - flat.nodes[:, 2],
                               0.02 * (x - X0) - 2.0, atol=1e-9)
    (tmp_path / "bad.toml").write_text(base + 'fold = "peaks"\nfold_file = "shift.tif"\n')
    with pytest.raises(pebigrid.CaseFileError, match="fold_file"):
        pebigrid.load_case(tmp_path / "bad.toml")
