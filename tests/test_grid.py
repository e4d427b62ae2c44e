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
