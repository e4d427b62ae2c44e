"""Writers and readers: .vtu, .mat (MRST), .npz round trips, VTK's own reader, errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import pebigrid
from pebigrid import Csr, Grid, PebigridError, ReadError
from pebigrid.errors import OptionError, WriteError
from pebigrid.io import mrst as mrst_io
from pebigrid.io import supported_formats
from pebigrid.io import vtk as vtu_io
from pebigrid.builders.cartesian import cartesian_grid_2d, cartesian_grid_3d

EXTENSIONS = (".vtu", ".mat", ".npz")
GRID_ARRAY_NAMES = ("nodes", "neighbors", "sites", "face_constraint", "cell_constraint",
                    "boundary_segment", "site_index", "cell_layer")


# --------------------------------------------------------------------------- grids
def labelled_2d(origin=(0.0, 0.0)) -> Grid:
    """4 x 3 squares with a fault (two labels), a well, layers and permuted site indices."""
    g = cartesian_grid_2d((4, 3), (4.0, 3.0), origin)
    fc = np.full(g.num_faces, -1)
    fx = g.geometry.face_centroids - np.asarray(origin)
    fc[np.isclose(fx[:, 0], 2.0)] = 0  # vertical fault x = 2
    fc[np.isclose(fx[:, 1], 1.0) & (fx[:, 0] > 2.0)] = 1  # a second one, y = 1, x > 2
    cc = np.full(g.num_cells, -1)
    cc[[0, 5, 10]] = 3  # a diagonal well, label 3 of the user's list
    rng = np.random.default_rng(1)
    return dataclasses.replace(
        g, face_constraint=fc, cell_constraint=cc,
        site_index=rng.permutation(g.num_cells), cell_layer=np.arange(g.num_cells) % 2,
        sites=g.sites + rng.uniform(-0.1, 0.1, g.sites.shape), kind="pebi_grid_2d")


def labelled_3d(origin=(0.0, 0.0, 0.0)) -> Grid:
    g = cartesian_grid_3d((2, 2, 2), (1.0, 2.0, 3.0), origin)
    fc = np.full(g.num_faces, -1)
    fc[np.isclose(g.geometry.face_centroids[:, 2] - origin[2], 1.5)] = 2
    cc = np.full(g.num_cells, -1)
    cc[[0, 4]] = 0
    return dataclasses.replace(g, face_constraint=fc, cell_constraint=cc,
                               cell_layer=np.arange(g.num_cells) // 4, kind="make_layered_grid")


def jittered(g: Grid, amount: float, seed: int = 0) -> Grid:
    """Move the nodes by random amounts (random mantissas: a bit-exactness check)."""
    rng = np.random.default_rng(seed)
    return dataclasses.replace(g, nodes=g.nodes + rng.uniform(-amount, amount, g.nodes.shape))


def sheared(g: Grid) -> Grid:
    """An affine map with positive determinant: faces stay planar, cells become skewed."""
    a = np.array([[1.0, 0.3, 0.1], [0.2, 1.1, -0.2], [0.0, 0.25, 0.9]])[: g.dim, : g.dim]
    return dataclasses.replace(g, nodes=g.nodes @ a.T + 0.123)


def coarsened(g: Grid, part: np.ndarray) -> Grid:
    """Merge the cells of ``g`` with equal ``part``; faces of a new cell in arbitrary order."""
    part = np.asarray(part)
    nb = np.where(g.neighbors >= 0, part[np.maximum(g.neighbors, 0)], -1)
    keep = np.flatnonzero(nb[:, 0] != nb[:, 1])
    nb = nb[keep]
    # Keep the cell in column 0 for boundary faces (reversing the face with it).
    fn = g.face_nodes.indices.reshape(-1, 2)[keep]
    flip = nb[:, 0] < 0
    nb[flip] = nb[flip, ::-1]
    fn[flip] = fn[flip, ::-1]
    face = np.repeat(np.arange(keep.size), 2)
    cell = nb.ravel()
    inside = cell >= 0
    order = np.argsort(cell[inside], kind="stable")
    num = int(part.max()) + 1
    cell_faces = Csr.from_counts(np.bincount(cell[inside], minlength=num),
                                 face[inside][order])
    return Grid(g.nodes, Csr(np.arange(0, fn.size + 1, 2), fn.ravel()), cell_faces, nb)


ROUND_TRIP_GRIDS = {
    "2d": labelled_2d,
    "3d": labelled_3d,
    "2d_map_coordinates": lambda: jittered(labelled_2d((512_345.678, 6_789_012.345)), 0.2),
    "3d_map_coordinates": lambda: jittered(labelled_3d((1e6, 2e6, 1234.5)), 0.05),
    "2d_default_labels": lambda: cartesian_grid_2d((3, 2), (1.0, 1.0)),
    "2d_no_sites": lambda: dataclasses.replace(cartesian_grid_2d((2, 2), (1.0, 1.0)),
                                               sites=None),
    "3d_single_cube": lambda: cartesian_grid_3d((1, 1, 1), (1.0, 1.0, 1.0)),
}


def assert_identical(a: Grid, b: Grid) -> None:
    """Every Grid array equal bit for bit (same dtype, shape and bytes), same kind."""
    pairs = [(name, getattr(a, name), getattr(b, name)) for name in GRID_ARRAY_NAMES]
    pairs += [(f"{csr}.{part}", getattr(getattr(a, csr), part), getattr(getattr(b, csr), part))
              for csr in ("face_nodes", "cell_faces") for part in ("indptr", "indices")]
    for name, x, y in pairs:
        assert x.dtype == y.dtype, name
        assert x.shape == y.shape, name
        assert x.tobytes() == y.tobytes(), name
    assert a.kind == b.kind
    assert a.dim == b.dim


# --------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("ext", EXTENSIONS)
@pytest.mark.parametrize("name", ROUND_TRIP_GRIDS)
def test_round_trip_is_exact(tmp_path, ext, name):
    g = ROUND_TRIP_GRIDS[name]()
    path = tmp_path / f"grid{ext}"
    pebigrid.write(g, path)
    back = pebigrid.read(path)
    assert_identical(g, back)
    np.testing.assert_array_equal(back.geometry.cell_volumes, g.geometry.cell_volumes)


@pytest.mark.parametrize("ext", EXTENSIONS)
def test_path_may_be_str_and_extension_any_case(tmp_path, ext):
    g = labelled_2d()
    path = str(tmp_path / f"GRID{ext.upper()}")
    pebigrid.write(g, path)
    assert_identical(g, pebigrid.read(path))


def test_file_format_overrides_extension(tmp_path):
    g = labelled_2d()
    path = tmp_path / "grid.data"
    pebigrid.write(g, path, file_format="npz")
    assert path.exists()
    assert_identical(g, pebigrid.read(path, file_format="npz"))
    with pytest.raises(ReadError, match="unknown file_format 'xyz'"):
        pebigrid.read(path, file_format="xyz")


def test_supported_formats_lists_the_extensions():
    assert set(EXTENSIONS) <= set(supported_formats())


# --------------------------------------------------------------------------- errors
@pytest.mark.parametrize("call", ["read", "write"])
def test_unknown_extension(tmp_path, call):
    path = tmp_path / "grid.xyz"
    path.write_text("whatever")
    with pytest.raises(ReadError if call == "read" else WriteError) as info:
        if call == "read":
            pebigrid.read(path)
        else:
            pebigrid.write(labelled_2d(), path)
    assert isinstance(info.value, ValueError)
    message = str(info.value)
    assert "'.xyz'" in message
    for ext in EXTENSIONS:
        assert ext in message


def test_no_extension(tmp_path):
    with pytest.raises(ReadError, match="no extension"):
        pebigrid.read(tmp_path / "grid")


@pytest.mark.parametrize("ext", EXTENSIONS)
def test_missing_file(tmp_path, ext):
    path = tmp_path / f"missing{ext}"
    with pytest.raises(ReadError, match="no such file") as info:
        pebigrid.read(path)
    assert isinstance(info.value, ValueError)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("ext", EXTENSIONS)
def test_directory_is_not_a_file(tmp_path, ext):
    path = tmp_path / f"dir{ext}"
    path.mkdir()
    with pytest.raises(ReadError, match="expected a file"):
        pebigrid.read(path)


@pytest.mark.parametrize("ext", EXTENSIONS)
@pytest.mark.parametrize("fraction", [0.0, 0.01, 0.3, 0.5, 0.9, 0.999])
@pytest.mark.parametrize("dim", [2, 3])
def test_truncated_file(tmp_path, ext, fraction, dim):
    path = tmp_path / f"grid{ext}"
    pebigrid.write(labelled_2d() if dim == 2 else labelled_3d(), path)
    data = path.read_bytes()
    path.write_bytes(data[: int(fraction * len(data))])
    with pytest.raises(ReadError) as info:
        pebigrid.read(path)
    assert isinstance(info.value, ValueError)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("ext", EXTENSIONS)
def test_garbage_file(tmp_path, ext):
    path = tmp_path / f"grid{ext}"
    path.write_bytes(np.random.default_rng(0).bytes(4000))
    with pytest.raises(ReadError, match="cannot read"):
        pebigrid.read(path)


def test_npz_without_grid_arrays(tmp_path):
    path = tmp_path / "other.npz"
    np.savez(path, x=np.arange(3))
    with pytest.raises(ReadError, match="missing arrays"):
        pebigrid.read(path)


def test_npz_with_out_of_range_indices(tmp_path):
    g = labelled_2d()
    path = tmp_path / "bad.npz"
    pebigrid.write(g, path)
    with np.load(path) as data:
        arrays = dict(data)
    arrays["face_nodes_indices"] = arrays["face_nodes_indices"] + 1000
    np.savez(path, **arrays)
    with pytest.raises(ReadError, match=r"face node indices must lie in \[0, 20\)"):
        pebigrid.read(path)


def test_write_rejects_non_grid(tmp_path):
    with pytest.raises(TypeError, match="expects a pebigrid.Grid"):
        pebigrid.write(np.zeros(3), tmp_path / "x.vtu")


# --------------------------------------------------------------------------- structured
def test_structured_grids_follow_the_conventions():
    for g in (cartesian_grid_2d((4, 3), (2.0, 1.5), (10.0, 20.0)),
              cartesian_grid_3d((3, 2, 2), (3.0, 1.0, 2.0), (1.0, 2.0, 3.0))):
        geo = g.geometry
        cell_vol = np.prod(np.array(g.nodes.max(0) - g.nodes.min(0))) / g.num_cells
        np.testing.assert_allclose(geo.cell_volumes, cell_vol, rtol=1e-12)
        np.testing.assert_allclose(geo.cell_centroids, g.sites, atol=1e-12)
        inner = np.flatnonzero((g.neighbors >= 0).all(axis=1))
        d = geo.cell_centroids[g.neighbors[inner, 1]] - geo.cell_centroids[g.neighbors[inner, 0]]
        assert np.all(np.einsum("ij,ij->i", d, geo.face_normals[inner]) > 0)
        b = g.boundary_faces
        assert np.all(g.neighbors[b, 1] == -1)
        out = geo.face_centroids[b] - geo.cell_centroids[g.neighbors[b, 0]]
        assert np.all(np.einsum("ij,ij->i", out, geo.face_normals[b]) > 0)
        assert np.all((g.boundary_segment >= 0) == (g.neighbors[:, 1] < 0))
        assert np.array_equal(np.bincount(g.cell_faces.indices, minlength=g.num_faces),
                              1 + (g.neighbors[:, 1] >= 0))


def test_structured_2d_cells_are_counter_clockwise():
    g = cartesian_grid_2d((3, 2), (3.0, 2.0))
    cn = g.cell_nodes
    x = g.nodes[cn.indices].reshape(g.num_cells, 4, 2)
    area = 0.5 * np.sum(x[:, :, 0] * np.roll(x[:, :, 1], -1, 1)
                        - np.roll(x[:, :, 0], -1, 1) * x[:, :, 1], axis=1)
    np.testing.assert_allclose(area, 1.0)
    # The box sides, counter-clockwise from the bottom.
    fc = g.geometry.face_centroids
    for segment, (axis, value) in enumerate([(1, 0.0), (0, 3.0), (1, 2.0), (0, 0.0)]):
        on = g.boundary_segment == segment
        assert on.sum() == (3 if axis == 1 else 2)
        np.testing.assert_array_equal(fc[on, axis], value)


@pytest.mark.parametrize("bad", [{"shape": (0, 2)}, {"shape": (2.5, 2)},
                                 {"domain_size": (1.0, -1.0)}, {"shape": (2, 2, 2)}])
def test_structured_rejects_bad_input(bad):
    kw = {"shape": (2, 2), "domain_size": (1.0, 1.0)} | bad
    with pytest.raises(pebigrid.InvalidGeometryError, match="must"):
        cartesian_grid_2d(**kw)


# --------------------------------------------------------------------------- vtu details
def _vtk_read(path):
    vtk = pytest.importorskip("vtk")
    reader = vtk.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    assert reader.GetErrorCode() == 0
    return vtk, reader.GetOutput()


def _vtk_cell_sizes(vtk, ug, dim):
    from vtk.util.numpy_support import vtk_to_numpy

    f = vtk.vtkCellSizeFilter()
    f.SetInputData(ug)
    f.Update()
    return vtk_to_numpy(f.GetOutput().GetCellData().GetArray("Area" if dim == 2 else "Volume"))


VTK_GRIDS = {
    "2d": lambda: sheared(labelled_2d()),
    "2d_jittered_map": lambda: jittered(labelled_2d((1e6, 1e6)), 0.3),
    "3d": lambda: sheared(labelled_3d()),
    "3d_cube": lambda: cartesian_grid_3d((1, 1, 1), (2.0, 2.0, 2.0)),
    "3d_map": lambda: sheared(cartesian_grid_3d((3, 2, 2), (30.0, 20.0, 5.0), (1e6, 2e6, 0))),
}


@pytest.mark.parametrize("name", VTK_GRIDS)
def test_vtk_reads_cells_types_and_sizes(tmp_path, name):
    g = VTK_GRIDS[name]()
    path = tmp_path / "grid.vtu"
    pebigrid.write(g, path)
    vtk, ug = _vtk_read(path)
    from vtk.util.numpy_support import vtk_to_numpy

    assert ug.GetNumberOfCells() == g.num_cells
    assert ug.GetNumberOfPoints() == g.num_nodes
    types = np.array([ug.GetCellType(i) for i in range(g.num_cells)])
    assert np.all(types == (vtu_io.VTK_POLYGON if g.dim == 2 else vtu_io.VTK_POLYHEDRON))
    np.testing.assert_array_equal(vtk_to_numpy(ug.GetPoints().GetData())[:, : g.dim], g.nodes)
    sizes = _vtk_cell_sizes(vtk, ug, g.dim)
    np.testing.assert_allclose(sizes, g.geometry.cell_volumes, rtol=1e-9)
    cd = ug.GetCellData()
    np.testing.assert_array_equal(vtk_to_numpy(cd.GetArray("sites"))[:, : g.dim], g.sites)
    for name_ in ("cell_constraint", "site_index", "cell_layer"):
        np.testing.assert_array_equal(vtk_to_numpy(cd.GetArray(name_)), getattr(g, name_))
    np.testing.assert_array_equal(vtk_to_numpy(cd.GetArray("cell_volumes")),
                                  g.geometry.cell_volumes)
    fd = ug.GetFieldData()
    np.testing.assert_array_equal(vtk_to_numpy(fd.GetArray("neighbors")), g.neighbors)
    np.testing.assert_array_equal(vtk_to_numpy(fd.GetArray("face_constraint")),
                                  g.face_constraint)
    assert fd.GetAbstractArray("kind").GetValue(0) == g.kind


@pytest.mark.parametrize("name", ["2d", "2d_jittered_map"])
def test_vtk_polygons_are_counter_clockwise_with_cell_nodes(tmp_path, name):
    g = VTK_GRIDS[name]()
    pebigrid.write(g, tmp_path / "grid.vtu")
    _, ug = _vtk_read(tmp_path / "grid.vtu")
    cn = g.cell_nodes
    for c in range(g.num_cells):
        ids = ug.GetCell(c).GetPointIds()
        got = [ids.GetId(k) for k in range(ids.GetNumberOfIds())]
        assert got == cn.row(c).tolist()


@pytest.mark.parametrize("name", ["3d", "3d_cube", "3d_map"])
def test_vtk_polyhedron_faces_point_outward(tmp_path, name):
    """Signed volume from the face stream VTK hands back (divergence theorem) > 0."""
    g = VTK_GRIDS[name]()
    pebigrid.write(g, tmp_path / "grid.vtu")
    _, ug = _vtk_read(tmp_path / "grid.vtu")
    pts = g.nodes
    for c in range(g.num_cells):
        cell = ug.GetCell(c)
        assert cell.GetNumberOfFaces() == g.cell_faces.counts[c]
        volume = 0.0
        for k in range(cell.GetNumberOfFaces()):
            ids = cell.GetFace(k).GetPointIds()
            x = pts[[ids.GetId(i) for i in range(ids.GetNumberOfIds())]]
            centre = x.mean(axis=0)
            area_vec = 0.5 * np.cross(x - centre, np.roll(x, -1, axis=0) - centre).sum(axis=0)
            volume += area_vec @ (centre - pts.min(axis=0)) / 3.0
        assert volume == pytest.approx(g.geometry.cell_volumes[c], rel=1e-9)


def test_vtu_2d_faces_in_any_order(tmp_path):
    """An L-shaped cell and a U-shaped cell whose faces are listed unordered."""
    g = cartesian_grid_2d((3, 3), (3.0, 3.0))
    part = np.array([0, 1, 1, 0, 1, 2, 0, 0, 2])
    c = coarsened(g, part)
    order, _ = vtu_io.traversal_order_2d(c)
    assert not np.array_equal(order, np.arange(order.size))  # the faces were unordered
    path = tmp_path / "coarse.vtu"
    pebigrid.write(c, path)
    vtk, ug = _vtk_read(path)
    # vtkCellSizeFilter (VTK 9.7) misjudges non-convex polygons (5 or 6 for this L of area
    # 4, depending on the first node); the triangulation VTK renders them with is right.
    for k, want in enumerate([4.0, 3.0, 2.0]):
        cell = ug.GetCell(k)
        assert cell.GetNumberOfPoints() == c.cell_faces.counts[k]
        ids = vtk.vtkIdList()  # point ids of the triangles, into the file's Float64 points
        cell.Triangulate(0, ids, vtk.vtkPoints())
        x = c.nodes[[ids.GetId(i) for i in range(ids.GetNumberOfIds())]].reshape(-1, 3, 2)
        u, v = x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]
        area = 0.5 * (u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])
        assert np.all(area > 0)  # counter-clockwise triangles of a counter-clockwise polygon
        assert area.sum() == pytest.approx(want, rel=1e-12)
    np.testing.assert_allclose(c.geometry.cell_volumes, [4.0, 3.0, 2.0])
    assert_identical(c, pebigrid.read(path))


def test_vtu_rejects_a_cell_with_a_hole(tmp_path):
    g = cartesian_grid_2d((3, 3), (3.0, 3.0))
    ring = coarsened(g, np.array([0, 0, 0, 0, 1, 0, 0, 0, 0]))
    np.testing.assert_allclose(ring.geometry.cell_volumes, [8.0, 1.0])
    path = tmp_path / "ring.vtu"
    with pytest.raises(PebigridError, match="cell 0 .*more than one cycle.*hole"):
        pebigrid.write(ring, path)
    assert not path.exists()
    for ext in (".mat", ".npz"):  # the Grid itself is fine and other formats keep it
        pebigrid.write(ring, tmp_path / f"ring{ext}")
        assert_identical(ring, pebigrid.read(tmp_path / f"ring{ext}"))


def test_vtu_rejects_a_pinched_cell(tmp_path):
    g = cartesian_grid_2d((2, 2), (2.0, 2.0))
    pinched = coarsened(g, np.array([0, 1, 2, 0]))  # cells touching at one corner
    with pytest.raises(PebigridError, match="cell 0 .*two of its faces start at the same node"):
        pebigrid.write(pinched, tmp_path / "pinched.vtu")


def test_vtu_rejects_open_cell(tmp_path):
    g = cartesian_grid_2d((2, 1), (2.0, 1.0))
    cf = g.cell_faces
    broken = dataclasses.replace(g, cell_faces=Csr([0, 3, 7], np.delete(cf.indices, 1)))
    with pytest.raises(PebigridError, match="cell 0 .*do not close up"):
        pebigrid.write(broken, tmp_path / "open.vtu")


def test_vtu_text_is_plain_xml(tmp_path):
    """The reader needs only the standard library: check the file's own structure."""
    import xml.etree.ElementTree as ET

    g = labelled_3d()
    pebigrid.write(g, tmp_path / "g.vtu", compress=False)
    root = ET.parse(tmp_path / "g.vtu").getroot()
    assert root.get("type") == "UnstructuredGrid"
    names = [e.get("Name") for e in root.iter() if e.tag in ("DataArray", "Array")]
    for name in ("faces", "faceoffsets", "connectivity", "offsets", "types", "Points",
                 "cell_volumes", "sites", "face_nodes_indptr", "kind"):
        assert name in names
    floats = [e for e in root.iter("DataArray") if e.get("type", "").startswith("Float")]
    assert floats and all(e.get("type") == "Float64" for e in floats)


def test_vtu_is_compressed_by_default_deterministic_and_read_back(tmp_path):
    """VTK's own layout (appended raw, zlib): several times smaller than inline base64,
    the same bytes for the same grid, read back exactly by pebigrid and by VTK."""
    g = sheared(cartesian_grid_3d((12, 10, 8), (1.2e3, 1e3, 80.0), (4.5e5, 6.2e6, 1e3)))
    pebigrid.write(g, tmp_path / "a.vtu")
    pebigrid.write(g, tmp_path / "b.vtu")
    pebigrid.write(g, tmp_path / "plain.vtu", compress=False)
    a = (tmp_path / "a.vtu").read_bytes()
    assert a == (tmp_path / "b.vtu").read_bytes()
    assert b'compressor="vtkZLibDataCompressor"' in a and b'encoding="raw"' in a
    assert len(a) * 3 < (tmp_path / "plain.vtu").stat().st_size
    assert_identical(g, pebigrid.read(tmp_path / "a.vtu"))
    vtk, ug = _vtk_read(tmp_path / "a.vtu")
    assert ug.GetNumberOfCells() == g.num_cells and ug.GetNumberOfPoints() == g.num_nodes


def test_vtu_foreign_file_is_rejected(tmp_path):
    path = tmp_path / "foreign.vtu"
    path.write_text('<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid" version="1.0">'
                    '<UnstructuredGrid><Piece NumberOfPoints="0" NumberOfCells="0"><Points>'
                    '<DataArray type="Float64" NumberOfComponents="3" format="ascii">'
                    '</DataArray></Points></Piece></UnstructuredGrid></VTKFile>')
    with pytest.raises(ReadError, match="field data lacks .*written by pebigrid"):
        pebigrid.read(path)
    path.write_text('<?xml version="1.0"?>\n<VTKFile type="PolyData"></VTKFile>')
    with pytest.raises(ReadError, match="UnstructuredGrid"):
        pebigrid.read(path)


@pytest.mark.parametrize("mode", ["Ascii", "Binary", "Appended"])
@pytest.mark.parametrize("compressor", ["None", "ZLib", "LZMA"])
@pytest.mark.parametrize("encode", [False, True])
def test_vtu_resaved_by_vtk_reads_back(tmp_path, mode, compressor, encode):
    """A file re-saved by VTK (as ParaView does) keeps the field data; read restores it."""
    g = jittered(labelled_3d((1e6, 2e6, 0.0)), 0.01)
    pebigrid.write(g, tmp_path / "ours.vtu")
    vtk, ug = _vtk_read(tmp_path / "ours.vtu")
    writer = vtk.vtkXMLUnstructuredGridWriter()
    writer.SetInputData(ug)
    writer.SetFileName(str(tmp_path / "vtk.vtu"))
    getattr(writer, f"SetDataModeTo{mode}")()
    getattr(writer, f"SetCompressorTypeTo{compressor}")()
    writer.SetEncodeAppendedData(encode)
    writer.SetBlockSize(256)  # several compressed blocks per array
    assert writer.Write() == 1
    assert_identical(g, pebigrid.read(tmp_path / "vtk.vtu"))


def test_polyhedron_face_stream_reverses_faces_of_column_1():
    g = cartesian_grid_3d((2, 1, 1), (2.0, 1.0, 1.0))
    _, offsets, faces, faceoffsets = vtu_io.polyhedron_face_stream(g)
    assert offsets.tolist() == [8, 16]
    assert faceoffsets.tolist() == [31, 62]
    shared = int(np.flatnonzero((g.neighbors >= 0).all(axis=1))[0])
    nodes = g.face_nodes.row(shared).tolist()
    stream = faces.tolist()
    assert stream[0] == 6 and stream[31] == 6

    def faces_of(part):
        out, k = [], 1
        while k < len(part):
            out.append(part[k + 1:k + 1 + part[k]])
            k += 1 + part[k]
        return out

    assert nodes in faces_of(stream[:31])  # cell 0 = neighbors[shared, 0]: as stored
    assert nodes[::-1] in faces_of(stream[31:])  # cell 1: reversed


# --------------------------------------------------------------------------- mrst details
def _loadmat(path):
    from scipy.io import loadmat

    return loadmat(path, squeeze_me=False, struct_as_record=True)["G"][0, 0]


def _field(struct, *names):
    value = struct
    for name in names:
        value = value[name]
        if value.dtype.names is not None:
            value = value[0, 0]
    return value


@pytest.mark.parametrize("make", [labelled_2d, labelled_3d])
def test_mrst_structure(tmp_path, make):
    g = make()
    pebigrid.write(g, tmp_path / "g.mat", vertical="as-is")
    G = _loadmat(tmp_path / "g.mat")
    geo = g.geometry
    assert _field(G, "griddim")[0, 0] == g.dim
    for part, n in (("cells", g.num_cells), ("faces", g.num_faces), ("nodes", g.num_nodes)):
        num = _field(G, part, "num")
        assert num.dtype == np.float64 and num.shape == (1, 1) and num[0, 0] == n
    face_pos = _field(G, "cells", "facePos")
    assert face_pos.dtype == np.float64 and face_pos.shape == (g.num_cells + 1, 1)
    np.testing.assert_array_equal(face_pos[:, 0], g.cell_faces.indptr + 1)
    cell_faces = _field(G, "cells", "faces")
    assert cell_faces.shape == (g.cell_faces.indices.size, 1)
    np.testing.assert_array_equal(cell_faces[:, 0], g.cell_faces.indices + 1)
    np.testing.assert_array_equal(_field(G, "faces", "nodePos")[:, 0], g.face_nodes.indptr + 1)
    np.testing.assert_array_equal(_field(G, "faces", "nodes")[:, 0], g.face_nodes.indices + 1)
    nb = _field(G, "faces", "neighbors")
    assert nb.shape == (g.num_faces, 2) and nb.dtype == np.float64
    np.testing.assert_array_equal(nb, g.neighbors + 1)
    assert np.all((nb == 0) == (g.neighbors == -1))
    np.testing.assert_array_equal(_field(G, "nodes", "coords"), g.nodes)
    # tags: label + 1, 0 for none; pebigrid labels unchanged
    np.testing.assert_array_equal(_field(G, "faces", "tag")[:, 0], g.face_constraint + 1)
    np.testing.assert_array_equal(_field(G, "cells", "tag")[:, 0], g.cell_constraint + 1)
    np.testing.assert_array_equal(_field(G, "faces", "constraint")[:, 0], g.face_constraint)
    np.testing.assert_array_equal(_field(G, "cells", "constraint")[:, 0], g.cell_constraint)
    np.testing.assert_array_equal(_field(G, "faces", "boundarySegment")[:, 0],
                                  g.boundary_segment)
    np.testing.assert_array_equal(_field(G, "cells", "siteIndex")[:, 0], g.site_index)
    np.testing.assert_array_equal(_field(G, "cells", "layer")[:, 0], g.cell_layer)
    np.testing.assert_array_equal(_field(G, "cells", "sites"), g.sites)
    # computeGeometry's fields: area-weighted normals
    np.testing.assert_array_equal(_field(G, "cells", "volumes")[:, 0], geo.cell_volumes)
    np.testing.assert_array_equal(_field(G, "cells", "centroids"), geo.cell_centroids)
    np.testing.assert_array_equal(_field(G, "faces", "areas")[:, 0], geo.face_areas)
    np.testing.assert_array_equal(_field(G, "faces", "centroids"), geo.face_centroids)
    normals = _field(G, "faces", "normals")
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), geo.face_areas, rtol=1e-14)
    np.testing.assert_allclose(normals / geo.face_areas[:, None], geo.face_normals, atol=1e-15)
    # type: MRST's constructor name in a cell array; kind kept as well
    mrst_type = _field(G, "type")
    assert mrst_type.dtype == object and mrst_type.shape == (1, 1)
    assert str(mrst_type[0, 0][0]) == mrst_io.MRST_TYPES[g.kind]
    assert str(_field(G, "kind")[0]) == g.kind


def test_mrst_2d_normals_follow_mrst_rule():
    """MRST: the 2D normal is [dy, -dx] of node2 - node1, from neighbors(:,1) to (:,2)."""
    g = labelled_2d()
    G = mrst_io.to_mrst(g)
    nodes = G["faces"]["nodes"][:, 0].astype(int).reshape(-1, 2) - 1
    d = g.nodes[nodes[:, 1]] - g.nodes[nodes[:, 0]]
    np.testing.assert_allclose(G["faces"]["normals"], np.column_stack([d[:, 1], -d[:, 0]]),
                               atol=1e-15)


@pytest.mark.parametrize("kind,mrst_type", [("clipped_pebi_2d", "clippedPebi2D"),
                                            ("clippedPebi2D", "clippedPebi2D"),
                                            ("cpg_2d", "CPG2D"),
                                            ("something_new", "something_new")])
def test_mrst_type_from_kind(kind, mrst_type):
    g = dataclasses.replace(cartesian_grid_2d((1, 1), (1.0, 1.0)), kind=kind)
    assert mrst_io.to_mrst(g)["type"][0, 0] == mrst_type


def test_mrst_file_saved_without_pebigrid_fields(tmp_path):
    """Read a grid as MRST itself would save it.

    Our labels take their defaults, kind comes from G.type, and the unordered 2D cell faces
    are put in counter-clockwise order.
    """
    from scipy.io import savemat

    g = cartesian_grid_2d((3, 2), (3.0, 2.0), (5.0, 5.0))
    rng = np.random.default_rng(3)
    cf = g.cell_faces
    shuffled = np.concatenate([rng.permutation(cf.row(c)) for c in range(g.num_cells)])
    mrst_type = np.empty((1, 2), dtype=object)
    mrst_type[0, 0], mrst_type[0, 1] = "clippedPebi2D", "computeGeometry"
    G = {"cells": {"num": 6.0, "facePos": (cf.indptr + 1.0)[:, None],
                   "faces": np.column_stack([shuffled + 1.0, np.ones(shuffled.size)])},
         "faces": {"num": float(g.num_faces), "nodePos": (g.face_nodes.indptr + 1.0)[:, None],
                   "nodes": (g.face_nodes.indices + 1.0)[:, None],
                   "neighbors": g.neighbors + 1.0, "tag": np.zeros((g.num_faces, 1), bool)},
         "nodes": {"num": float(g.num_nodes), "coords": g.nodes},
         "griddim": 2.0, "type": mrst_type}
    savemat(tmp_path / "mrst.mat", {"G": G}, do_compression=True)
    back = pebigrid.read(tmp_path / "mrst.mat")
    assert back.kind == "clippedPebi2D"
    assert np.all(back.face_constraint == -1) and np.all(back.cell_constraint == -1)
    assert np.all(back.boundary_segment == -1) and np.all(back.cell_layer == -1)
    assert np.array_equal(back.site_index, np.arange(6)) and np.isnan(back.sites).all()
    np.testing.assert_array_equal(back.neighbors, g.neighbors)
    np.testing.assert_array_equal(back.geometry.cell_volumes, g.geometry.cell_volumes)
    # counter-clockwise again: same polygons as the original, up to the starting node
    for c in range(g.num_cells):
        got, want = back.cell_nodes.row(c).tolist(), g.cell_nodes.row(c).tolist()
        k = want.index(got[0])
        assert got == want[k:] + want[:k]


def test_mrst_errors(tmp_path):
    from scipy.io import savemat

    savemat(tmp_path / "other.mat", {"H": np.eye(2)})
    with pytest.raises(ReadError, match=r"expected a variable G, got \['H'\]"):
        pebigrid.read(tmp_path / "other.mat")
    G = mrst_io.to_mrst(labelled_2d())
    G["cells"]["num"] = 99.0
    savemat(tmp_path / "num.mat", {"G": G})
    with pytest.raises(ReadError, match="G.cells.num is 99 but its arrays give 12"):
        pebigrid.read(tmp_path / "num.mat")
    G = mrst_io.to_mrst(labelled_2d())
    del G["faces"]["neighbors"]
    savemat(tmp_path / "nb.mat", {"G": G})
    with pytest.raises(ReadError, match="G.faces.neighbors is missing"):
        pebigrid.read(tmp_path / "nb.mat")
    G = mrst_io.to_mrst(labelled_2d())
    G["faces"]["nodes"] = G["faces"]["nodes"] + 0.5
    savemat(tmp_path / "frac.mat", {"G": G})
    with pytest.raises(ReadError, match="must hold integers"):
        pebigrid.read(tmp_path / "frac.mat")


# ----------------------------------------------------- real clipped grids through every format
def _clipped_grids():
    import shapely

    import pebigrid

    rng = np.random.default_rng(7)
    bnd = pebigrid.load_example("branets")["boundary"]
    x0, y0, x1, y1 = shapely.Polygon(bnd).bounds
    sites = np.column_stack([rng.uniform(x0, x1, 1500), rng.uniform(y0, y1, 1500)])
    comb = [[0.0, 0.0], [5.0, 0.0], [5.0, 3.0]]
    for k in range(5, 0, -1):
        comb += [[k - 0.3, 3.0], [k - 0.3, 0.5], [k - 0.7, 0.5], [k - 0.7, 3.0]]
    comb = np.array(comb[:-1] + [[0.0, 3.0]])
    return [pebigrid.clipped_pebi_2d(sites * 1e3 + 5e5, bnd * 1e3 + 5e5),
            pebigrid.clipped_pebi_2d(rng.random((30, 2)) * [5, 3], comb)]


@pytest.mark.parametrize("ext", [".vtu", ".mat", ".npz"])
def test_clipped_grids_round_trip(tmp_path, ext):
    import pebigrid

    for k, g in enumerate(_clipped_grids()):
        path = tmp_path / f"g{k}{ext}"
        pebigrid.write(g, path)
        back = pebigrid.read(path)
        for name in ("nodes", "neighbors", "sites", "boundary_segment", "site_index",
                     "face_constraint", "cell_constraint"):
            assert np.array_equal(getattr(back, name), getattr(g, name)), name
        assert np.array_equal(back.cell_faces.indices, g.cell_faces.indices)
        np.testing.assert_array_equal(back.geometry.cell_volumes, g.geometry.cell_volumes)


def test_vtk_reads_clipped_grids_with_split_cells(tmp_path):
    vtk = pytest.importorskip("vtk")
    import pebigrid

    for k, g in enumerate(_clipped_grids()):
        path = tmp_path / f"g{k}.vtu"
        pebigrid.write(g, path)
        reader = vtk.vtkXMLUnstructuredGridReader()
        reader.SetFileName(str(path))
        reader.Update()
        ug = reader.GetOutput()
        assert ug.GetNumberOfCells() == g.num_cells
        assert ug.GetNumberOfPoints() == g.num_nodes
        sizes = [ug.GetCell(c).GetNumberOfPoints() for c in range(g.num_cells)]
        assert sizes == g.cell_faces.counts.tolist()


# ------------------------------------------------------------- vtu cell data: labels, quality
def _vtk_cell_arrays(path):
    _, ug = _vtk_read(path)
    from vtk.util.numpy_support import vtk_to_numpy

    cd = ug.GetCellData()
    return {cd.GetArrayName(i): vtk_to_numpy(cd.GetArray(i))
            for i in range(cd.GetNumberOfArrays())}


@pytest.mark.parametrize("name", ["2d", "3d"])
def test_vtu_quality_fields_read_by_vtk(tmp_path, name):
    g = labelled_2d() if name == "2d" else sheared(labelled_3d())
    path = tmp_path / "grid.vtu"
    pebigrid.write(g, path, quality=True)
    cells = _vtk_cell_arrays(path)
    for label in ("cell_constraint", "site_index", "cell_layer"):
        np.testing.assert_array_equal(cells[label], getattr(g, label))
    np.testing.assert_array_equal(cells["num_faces"], g.cell_faces.counts)
    geo = g.geometry
    offset = np.linalg.norm(geo.cell_centroids - g.sites, axis=1) / \
        geo.cell_volumes ** (1 / g.dim)
    np.testing.assert_allclose(cells["centroid_offset"], offset, rtol=1e-12)
    from pebigrid.checks.metrics import face_orthogonality_angles

    fa = np.degrees(face_orthogonality_angles(g))
    for c in range(g.num_cells):
        faces = g.cell_faces.row(c)
        expected = np.nanmax(fa[faces])
        assert cells["max_orthogonality_angle"][c] == pytest.approx(expected, abs=1e-12)
    assert cells["max_orthogonality_angle"].max() > 1.0  # jittered sites, sheared cells
    # the fault-side label: the smallest fault index among the cell's faces
    adj = cells["adjacent_face_constraint"]
    for c in range(g.num_cells):
        fc = g.face_constraint[g.cell_faces.row(c)]
        assert adj[c] == (fc[fc >= 0].min() if (fc >= 0).any() else -1)
    assert_identical(g, pebigrid.read(path))  # extra cell data is ignored on read


def test_vtu_quality_fields_are_optional(tmp_path):
    g = labelled_3d()
    pebigrid.write(g, tmp_path / "a.vtu")
    cells = _vtk_cell_arrays(tmp_path / "a.vtu")
    assert {"cell_constraint", "site_index", "cell_layer", "adjacent_face_constraint",
            "cell_volumes", "sites"} <= set(cells)
    assert "centroid_offset" not in cells and "max_orthogonality_angle" not in cells
    with pytest.raises(TypeError, match="takes no option 'quality'"):
        pebigrid.write(g, tmp_path / "a.mat", quality=True)


def test_vtu_writes_compartments_and_areal_cells_of_layered_grids(tmp_path):
    from pebigrid.geomodel import erode_layers
    from pebigrid.grid.layered import make_layered_grid

    g2 = cartesian_grid_2d((3, 2), (3.0, 2.0))
    G, _ = erode_layers(make_layered_grid(g2, 1.0, num_layers=3), [0, 0, 1, 1, 1, 0],
                        remove_top=[1, 0])
    path = tmp_path / "layered.vtu"
    pebigrid.write(G, path, quality=True)
    cells = _vtk_cell_arrays(path)
    np.testing.assert_array_equal(cells["compartment"], G.info["compartment"])
    np.testing.assert_array_equal(cells["cell_2d"], G.info["cell_2d"])
    np.testing.assert_array_equal(cells["cell_layer"], G.cell_layer)
    np.testing.assert_allclose(cells["cell_volumes"], 1.0)
    np.testing.assert_allclose(cells["centroid_offset"], 0.0, atol=1e-12)
    np.testing.assert_allclose(cells["max_orthogonality_angle"], 0.0, atol=1e-9)
    assert_identical(G, pebigrid.read(path))


def test_cell_quality_fields_nan_without_interior_faces():
    q = vtu_io.cell_quality_fields(cartesian_grid_3d((1, 1, 1), (1.0, 1.0, 1.0)))
    assert np.isnan(q["max_orthogonality_angle"]).all()
    assert np.isnan(q["max_bisector_offset"]).all()
    assert q["num_faces"].tolist() == [6] and q["centroid_offset"][0] < 1e-12


@pytest.mark.parametrize("layered", [False, True])
def test_depth_and_elevation_in_the_files(tmp_path, layered):
    """MRST files hold depth, VTU files elevation, whatever the grid's z: the grid whose z
    means the other is mirrored (faces re-oriented, volumes and normals consistent) and
    read back as it was, bit for bit."""
    if layered:
        g = pebigrid.make_layered_grid(pebigrid.cartesian_grid_2d((3, 2), (3.0, 2.0)),
                                       [1.0, 2.0], z_top=100.0)
    else:
        g = labelled_3d()
    own = g.info.get("vertical", "elevation")
    for name, file_z in (("g.mat", "depth"), ("g.vtu", "elevation")):
        pebigrid.write(g, tmp_path / name)
        back = pebigrid.read(tmp_path / name)
        assert np.array_equal(back.nodes, g.nodes), name
        assert np.array_equal(back.face_nodes.indices, g.face_nodes.indices), name
        assert back.info.get("vertical", "elevation") == own, name
        flipped = file_z != own
        if name == "g.mat":
            G = _loadmat(tmp_path / name)
            z = _field(G, "nodes", "coords")[:, 2]
            np.testing.assert_array_equal(z, -g.nodes[:, 2] if flipped else g.nodes[:, 2])
            np.testing.assert_allclose(_field(G, "cells", "volumes")[:, 0],
                                       g.geometry.cell_volumes, rtol=1e-12)
            n = _field(G, "faces", "normals")
            want = g.geometry.face_normals * g.geometry.face_areas[:, None]
            if flipped:
                want = want * [1.0, 1.0, -1.0]
            np.testing.assert_allclose(n, want, atol=1e-12 * np.abs(want).max())
    with pytest.raises(OptionError, match="vertical"):
        pebigrid.write(g, tmp_path / "x.vtu", vertical="up")
