"""The Grid's derived connectivity."""

from __future__ import annotations

import numpy as np
import pytest

import pebigrid


def test_cell_nodes_3d_are_the_distinct_nodes_of_each_cells_faces():
    g = pebigrid.cartesian_grid_3d((3, 2, 2), (3.0, 2.0, 2.0), origin=(1e6, 0.0, -5.0))
    cn = g.cell_nodes
    assert cn.num_rows == g.num_cells
    for c in range(g.num_cells):
        faces = g.cell_faces.row(c)
        want = np.unique(np.concatenate([g.face_nodes.row(f) for f in faces]))
        assert cn.row(c).tolist() == want.tolist()
    # unit cubes: 8 corners each, the lowest corner half a cell below the centroid
    assert np.all(cn.counts == 8)
    lo = np.minimum.reduceat(g.nodes[cn.indices], cn.indptr[:-1])
    np.testing.assert_allclose(lo + 0.5, g.geometry.cell_centroids, rtol=0, atol=1e-9)


def test_compiled_3d_geometry_matches_the_numpy_reference_on_every_3d_builder():
    """G.geometry of 3D grids (compiled, no temporaries) against the numpy reference
    fan_geometry_3d on grids of every 3D builder."""
    import pebigrid
    from pebigrid.grid.geometry import fan_geometry_3d

    rng = np.random.default_rng(5)
    cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    outline = [[0, 0], [1, 0], [1, 0.5], [0.5, 0.5], [0.5, 1], [0, 1]]
    pts = rng.random((1500, 3))
    grids = [
        pebigrid.mirrored_pebi_3d(rng.random((800, 3)), cube),
        pebigrid.clipped_pebi_3d(pts[(pts[:, 0] < 0.5) | (pts[:, 1] < 0.5)],
                                 (outline, 0.0, 1.0)),
        pebigrid.composite_pebi_grid_3d(
            0.2, (1, 1, 1), face_constraints=[[[0.5, -1, -1], [0.5, 2, -1], [0.5, 2, 2],
                                               [0.5, -1, 2]]],
            cell_constraints=[[[0.1, 0.3, 0.3], [0.9, 0.3, 0.3]]]),
        pebigrid.cartesian_grid_3d((3, 2, 2), (1.0, 2.0, 3.0)),
    ]
    for G in grids:
        a, b = G.geometry, fan_geometry_3d(G)
        for name in ("face_areas", "face_normals", "face_centroids", "cell_volumes",
                     "cell_centroids"):
            x, y = getattr(a, name), getattr(b, name)
            assert np.abs(x - y).max() <= 1e-13 * np.abs(y).max(), (G.kind, name)


# --------------------------------------------------------------------- cell and face data
def _with_data():
    from pebigrid.testing import example_grid_2d

    G = example_grid_2d(3, 2)
    return G.with_data(cell_data={"porosity": np.linspace(0.1, 0.3, G.num_cells),
                                  "active": np.arange(G.num_cells) % 2 == 0,
                                  "perm": np.ones((G.num_cells, 2)),
                                  "sites": np.arange(G.num_cells)},
                       face_data={"multiplier": np.arange(G.num_faces, dtype=float)})


def test_cell_and_face_data_are_checked_and_read_only():
    import pickle

    G = _with_data()
    assert set(G.cell_data) == {"porosity", "active", "perm", "sites"}
    with pytest.raises(ValueError, match="read-only"):
        G.cell_data["porosity"][0] = 1.0
    with pytest.raises(TypeError):
        G.cell_data["new"] = np.zeros(G.num_cells)
    with pytest.raises(pebigrid.InvalidGridError, match=r"cell_data\['x'\] has 3 rows, expected 6"):
        G.with_data(cell_data={"x": np.zeros(3)})
    with pytest.raises(pebigrid.InvalidGridError, match="numbers or booleans"):
        G.with_data(face_data={"name": np.array(["a"] * G.num_faces)})
    H = pickle.loads(pickle.dumps(G))
    assert np.array_equal(H.cell_data["perm"], G.cell_data["perm"])
    assert G.info["porosity"] is G.cell_data["porosity"]      # as before 0.2


@pytest.mark.parametrize("ext", ["npz", "vtu"])
def test_cell_and_face_data_survive_the_files(tmp_path, ext):
    G = _with_data()
    pebigrid.write(G, tmp_path / f"g.{ext}")
    H = pebigrid.read(tmp_path / f"g.{ext}")
    for mine, theirs in ((G.cell_data, H.cell_data), (G.face_data, H.face_data)):
        assert set(mine) == set(theirs)
        for k, v in mine.items():
            assert theirs[k].dtype == v.dtype and np.array_equal(theirs[k], v), k


def test_edits_and_layers_carry_the_data():
    G = _with_data()
    L = pebigrid.make_layered_grid(G, [1.0, 2.0])
    assert np.array_equal(L.cell_data["porosity"], np.tile(G.cell_data["porosity"], 2))
    assert set(L.face_data) == {"face_interface"}
    drop = np.zeros(L.num_cells, bool)
    drop[[0, 7]] = True
    R, maps = pebigrid.remove_cells(L, drop)
    for k, v in L.cell_data.items():
        assert np.array_equal(R.cell_data[k], v[maps.cell]), k
    assert np.array_equal(R.face_data["face_interface"], L.face_data["face_interface"][maps.face])


def test_info_copied_into_a_new_grid_does_not_shadow_its_data():
    # shift_depth and other edits copy G.info into the new grid's builder facts; after
    # removing cells the grid's own (re-indexed) cell_2d must be the one info shows
    G = pebigrid.make_layered_grid(_with_data(), [1.0, 2.0])
    H = pebigrid.shift_depth(G, lambda x, y: 0.1 * x)
    drop = np.zeros(H.num_cells, bool)
    drop[3] = True
    R, maps = pebigrid.remove_cells(H, drop)
    assert R.info["cell_2d"].shape == (R.num_cells,)
    assert np.array_equal(R.info["cell_2d"], G.cell_data["cell_2d"][maps.cell])


def test_short_edge_removal_and_the_areal_grid_keep_the_data():
    G = _with_data()
    E = pebigrid.remove_short_edges(G, 1e-9)
    assert set(E.cell_data) == set(G.cell_data) and set(E.face_data) == set(G.face_data)
    L = pebigrid.make_layered_grid(G, [1.0, 2.0])
    A = pebigrid.areal_grid(L)
    assert set(A.cell_data) == set(G.cell_data)
    assert np.array_equal(A.cell_data["porosity"], G.cell_data["porosity"])
