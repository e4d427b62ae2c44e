"""The Grid's derived connectivity."""

from __future__ import annotations

import numpy as np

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
