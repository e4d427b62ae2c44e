"""Tests of pebigrid.checks.metrics and pebigrid.testing.assert_valid_grid.

Grids are built here by hand (vectorised numpy) so that these tests depend on nothing but
Grid itself: tensor-product PEBI grids in 2D and 3D, Voronoi grids from scipy.spatial in 2D
and 3D, and clipped-looking 2D grids whose sites lie behind their boundary faces or are
shared by the two pieces of a cell cut by a slit.
"""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull, Voronoi

from pebigrid import Csr, Grid, InvalidGridError
from pebigrid.checks.metrics import (
    QualityReport,
    cell_closure_errors,
    duplicate_nodes,
    face_orthogonality_angles,
    quality,
    sites_inside_cells,
    tpfa_linear_pressure_error,
)
from pebigrid.testing import assert_valid_grid, example_grid_2d


# ----------------------------------------------------------------------------- builders
def _polygon_grid_2d(polygons, sites, site_index=None) -> Grid:
    """2D grid from counter-clockwise polygons given by vertex coordinates.

    Vertices with equal coordinates (to 1e-9) become one node; an edge shared by two
    polygons becomes an interior face, an edge of one polygon a boundary face.
    """
    counts = np.array([len(p) for p in polygons])
    coords = np.vstack(polygons).astype(float)
    indptr = np.concatenate([[0], np.cumsum(counts)])
    cell = np.repeat(np.arange(counts.size), counts)
    nxt = np.arange(1, coords.shape[0] + 1)
    nxt[indptr[1:] - 1] = indptr[:-1]
    # Every polygon counter-clockwise (positive shoelace area).
    x, y = coords[:, 0], coords[:, 1]
    area = np.bincount(cell, weights=x * y[nxt] - x[nxt] * y)
    assert (area > 0).all()
    _, first, vid = np.unique(np.round(coords, 9), axis=0, return_index=True,
                              return_inverse=True)
    vid = vid.ravel()
    nodes = coords[first]
    a, b = vid, vid[nxt]
    _, fidx, fid = np.unique(np.sort(np.column_stack([a, b]), axis=1), axis=0,
                             return_index=True, return_inverse=True)
    fid = fid.ravel()
    face_nodes = np.column_stack([a[fidx], b[fidx]])
    side = (a != face_nodes[fid, 0]).astype(int)  # 0: traverses the face as stored
    neighbors = np.full((fidx.size, 2), -1)
    neighbors[fid, side] = cell
    assert np.bincount(fid * 2 + side, minlength=2 * fidx.size).max() == 1
    return Grid(nodes=nodes, face_nodes=Csr.from_counts(np.full(fidx.size, 2), face_nodes.ravel()),
                cell_faces=Csr(indptr, fid), neighbors=neighbors, sites=sites,
                site_index=site_index, kind="test_polygons")


def _tensor_pebi_2d(sx, sy, pad=0.3):
    """Rectangles whose interior faces bisect the given site coordinates."""
    sx, sy = np.asarray(sx, float), np.asarray(sy, float)
    X, Y = _planes(sx, pad), _planes(sy, pad)
    i, j = (m.ravel() for m in np.meshgrid(np.arange(sx.size), np.arange(sy.size), indexing="xy"))
    polys = np.stack([np.column_stack([X[i], Y[j]]), np.column_stack([X[i + 1], Y[j]]),
                      np.column_stack([X[i + 1], Y[j + 1]]), np.column_stack([X[i], Y[j + 1]])],
                     axis=1)
    sites = np.column_stack([sx[i], sy[j]])
    measure = (X[-1] - X[0]) * (Y[-1] - Y[0])
    return _polygon_grid_2d(list(polys), sites), measure


def _planes(s, pad):
    """Face positions: midpoints between sites, boundaries ``pad`` spacings beyond the ends."""
    return np.concatenate([[s[0] - pad * (s[1] - s[0])], 0.5 * (s[1:] + s[:-1]),
                           [s[-1] + pad * (s[-1] - s[-2])]])


def _hex_box(sx, sy, sz, pad=0.3):
    """3D box of hexahedra whose interior faces bisect the given site coordinates."""
    s = [np.asarray(v, float) for v in (sx, sy, sz)]
    nx, ny, nz = (v.size for v in s)
    X, Y, Z = (_planes(v, pad) for v in s)

    def grid(*shape):
        return [m.ravel() for m in np.meshgrid(*map(np.arange, shape), indexing="ij")]

    def node(i, j, k):
        return (i * (ny + 1) + j) * (nz + 1) + k

    def cell(i, j, k):
        ok = (i >= 0) & (i < nx) & (j >= 0) & (j < ny) & (k >= 0) & (k < nz)
        return np.where(ok, (i * ny + j) * nz + k, -1)

    gi, gj, gk = grid(nx + 1, ny + 1, nz + 1)
    nodes = np.column_stack([X[gi], Y[gj], Z[gk]])
    # Node cycles with right-hand normals +x, +y, +z; normals point from the lower cell.
    i, j, k = grid(nx + 1, ny, nz)
    fx = np.column_stack([node(i, j, k), node(i, j + 1, k), node(i, j + 1, k + 1),
                          node(i, j, k + 1)])
    nbx = np.column_stack([cell(i - 1, j, k), cell(i, j, k)])
    i, j, k = grid(nx, ny + 1, nz)
    fy = np.column_stack([node(i, j, k), node(i, j, k + 1), node(i + 1, j, k + 1),
                          node(i + 1, j, k)])
    nby = np.column_stack([cell(i, j - 1, k), cell(i, j, k)])
    i, j, k = grid(nx, ny, nz + 1)
    fz = np.column_stack([node(i, j, k), node(i + 1, j, k), node(i + 1, j + 1, k),
                          node(i, j + 1, k)])
    nbz = np.column_stack([cell(i, j, k - 1), cell(i, j, k)])
    ox, oy = fx.shape[0], fx.shape[0] + fy.shape[0]
    i, j, k = grid(nx, ny, nz)
    cell_faces = np.column_stack([
        (i * ny + j) * nz + k, ((i + 1) * ny + j) * nz + k,
        oy - fy.shape[0] + (i * (ny + 1) + j) * nz + k, ox + (i * (ny + 1) + j + 1) * nz + k,
        oy + (i * ny + j) * (nz + 1) + k, oy + (i * ny + j) * (nz + 1) + k + 1])
    faces = np.vstack([fx, fy, fz])
    G = Grid(nodes=nodes, face_nodes=Csr.from_counts(np.full(faces.shape[0], 4), faces.ravel()),
             cell_faces=Csr.from_counts(np.full(i.size, 6), cell_faces.ravel()),
             neighbors=np.vstack([nbx, nby, nbz]),
             sites=np.column_stack([s[0][i], s[1][j], s[2][k]]), kind="test_hex")
    measure = (X[-1] - X[0]) * (Y[-1] - Y[0]) * (Z[-1] - Z[0])
    return G, measure


def _voronoi_grid(points, lo=0.0, hi=1.0):
    """Grid of the bounded Voronoi cells of ``points`` that lie inside the box [lo, hi]^dim.

    Ridges between two kept cells are interior faces; ridges between a kept cell and any
    other are boundary faces.  Returns the grid and its area/volume from scipy's ConvexHull
    of each cell (an independent measure).
    """
    vor = Voronoi(points)
    dim = points.shape[1]
    rv = Csr.from_lists(vor.ridge_vertices)
    rp = vor.ridge_points
    verts = rv.indices
    out = (verts < 0) | ((vor.vertices[verts] < lo) | (vor.vertices[verts] > hi)).any(axis=1)
    bad_ridge = np.bincount(rv.row_of_entry, weights=out, minlength=rp.shape[0]) > 0
    keep = np.bincount(rp[bad_ridge].ravel(), minlength=points.shape[0]) == 0
    cell_id = np.where(keep, np.cumsum(keep) - 1, -1)
    ridges = np.flatnonzero(keep[rp].any(axis=1))
    entry_mask = np.isin(rv.row_of_entry, ridges)
    counts = rv.counts[ridges]
    face_of = np.repeat(np.arange(ridges.size), counts)
    fverts = rv.indices[entry_mask]
    v = points[rp[ridges, 1]] - points[rp[ridges, 0]]
    x = vor.vertices[fverts]
    if dim == 2:
        pair = fverts.reshape(-1, 2)
        d = x[1::2] - x[0::2]
        flip = d[:, 1] * v[:, 0] - d[:, 0] * v[:, 1] < 0
        pair[flip] = pair[flip][:, ::-1]
        fverts = pair.ravel()
    else:
        # Order each ridge's vertices counter-clockwise about v = s1 - s0.
        centre = np.column_stack([np.bincount(face_of, weights=x[:, c]) for c in range(3)])
        centre /= counts[:, None]
        vhat = v / np.linalg.norm(v, axis=1)[:, None]
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        e1 = x[starts] - centre
        e1 -= np.einsum("ij,ij->i", e1, vhat)[:, None] * vhat
        e1 /= np.linalg.norm(e1, axis=1)[:, None]
        e2 = np.cross(vhat, e1)
        r = x - centre[face_of]
        angle = np.arctan2(np.einsum("ij,ij->i", r, e2[face_of]),
                           np.einsum("ij,ij->i", r, e1[face_of]))
        fverts = fverts[np.lexsort((angle, face_of))]
    used, fnodes = np.unique(fverts, return_inverse=True)
    neighbors = cell_id[rp[ridges]]
    sides_f, sides_c = np.nonzero(neighbors >= 0)
    cells = neighbors[sides_f, sides_c]
    sites = points[keep]
    if dim == 2:
        # 2D cells list their faces counter-clockwise: sort by angle of the face midpoint.
        mid = 0.5 * (vor.vertices[fverts[0::2]] + vor.vertices[fverts[1::2]])
        rel = mid[sides_f] - sites[cells]
        key = np.arctan2(rel[:, 1], rel[:, 0])
    else:
        key = sides_f
    order = np.lexsort((key, cells))
    G = Grid(nodes=vor.vertices[used], face_nodes=Csr.from_counts(counts, fnodes.ravel()),
             cell_faces=Csr.from_counts(np.bincount(cells, minlength=keep.sum()),
                                        sides_f[order]),
             neighbors=neighbors, sites=sites, kind="test_voronoi")
    regions = [vor.regions[r] for r in vor.point_region[keep]]
    measure = sum(ConvexHull(vor.vertices[r]).volume for r in regions)
    return G, measure


def _jittered(n, dim, seed, jitter=0.3):
    """Jittered lattice covering [-1/n, 1 + 1/n]^dim with spacing 1/n."""
    rng = np.random.default_rng(seed)
    axes = [(np.arange(-1, n + 1) + 0.5) / n] * dim
    pts = np.column_stack([m.ravel() for m in np.meshgrid(*axes, indexing="ij")])
    return pts + rng.uniform(-jitter, jitter, pts.shape) / n


def _with(G: Grid, **changes) -> Grid:
    """A copy of G with some arrays replaced."""
    args = dict(nodes=G.nodes, face_nodes=G.face_nodes, cell_faces=G.cell_faces,
                neighbors=G.neighbors, sites=G.sites, site_index=G.site_index, kind=G.kind)
    args.update(changes)
    return Grid(**args)


def _named(message: str, kind: str) -> set[int]:
    """Indices the message names as ``kind N`` or ``kinds N, M``."""
    found = set()
    for group in re.findall(rf"\b{kind}s? (\d+(?:, \d+)*)", message):
        found.update(int(v) for v in group.split(", "))
    return found


@pytest.fixture(scope="module")
def voronoi_2d():
    return _voronoi_grid(_jittered(12, 2, seed=1))


@pytest.fixture(scope="module")
def voronoi_3d():
    return _voronoi_grid(_jittered(7, 3, seed=2))


@pytest.fixture(scope="module")
def hex_box():
    rng = np.random.default_rng(3)
    s = [np.cumsum(rng.uniform(0.5, 1.5, n)) for n in (5, 4, 6)]
    return _hex_box(*s)


# ----------------------------------------------------------------------------- valid grids
def test_example_grid_passes_and_reports_exact_values():
    G = example_grid_2d(5, 4)
    assert_valid_grid(G, domain_measure=20.0)
    q = quality(G, domain_measure=20.0)
    assert (q.num_cells, q.num_faces, q.num_nodes, q.num_boundary_faces) == (20, 49, 30, 18)
    assert q.num_interior_cells == 6 and q.max_faces_per_cell == 4
    assert q.min_cell_volume == q.max_cell_volume == 1.0 and q.total_volume == 20.0
    assert q.relative_volume_error == 0.0 and q.face_area_ratio == 1.0
    assert q.max_closure_error == 0.0 and q.num_duplicate_nodes == 0
    assert q.max_orthogonality_angle == 0.0 and q.max_bisector_offset == 0.0
    assert q.num_split_cells == 0 and q.num_sites_outside_cell == 0
    assert q.tpfa_site_error < 1e-14 and q.tpfa_centroid_error < 1e-14


def test_tensor_2d_passes_with_off_centre_boundary_sites():
    G, measure = _tensor_pebi_2d(np.cumsum([0, 1, 0.5, 2, 1, 0.7]), [0, 0.4, 1.5, 2, 3.1])
    assert_valid_grid(G, domain_measure=measure)
    q = quality(G, domain_measure=measure)
    assert q.tpfa_site_error < 1e-13
    assert q.relative_volume_error < 1e-15


def test_voronoi_2d_site_tpfa_exact_centroid_tpfa_not(voronoi_2d):
    G, measure = voronoi_2d
    assert G.num_cells > 80
    assert_valid_grid(G, domain_measure=measure)
    q = quality(G, domain_measure=measure)
    assert q.num_interior_cells > 40
    assert q.relative_volume_error < 1e-13
    assert q.max_closure_error < 1e-14
    assert q.max_orthogonality_angle < 1e-12 and q.max_bisector_offset < 1e-12
    assert q.tpfa_site_error < 1e-11
    # What an MRST-like simulator sees: centroids are not the sites.
    assert q.tpfa_centroid_error > 1e-4 > 1e4 * q.tpfa_site_error
    assert q.num_sites_outside_cell == 0 and q.num_split_cells == 0
    assert q.max_faces_per_cell >= 6 and q.face_area_ratio > 2


def test_voronoi_3d_passes(voronoi_3d):
    G, measure = voronoi_3d
    assert G.num_cells > 20
    assert_valid_grid(G, domain_measure=measure)
    q = quality(G, domain_measure=measure)
    assert q.num_interior_cells > 0
    assert q.tpfa_site_error < 1e-11 < q.tpfa_centroid_error
    assert q.num_sites_outside_cell == 0


def test_hex_box_passes_with_3d_gradient(hex_box):
    G, measure = hex_box
    assert_valid_grid(G, domain_measure=measure)
    q = quality(G, domain_measure=measure, pressure_gradient=(0.3, -1.0, 2.0))
    assert q.pressure_gradient == (0.3, -1.0, 2.0)
    assert (q.num_cells, q.max_faces_per_cell, q.num_interior_cells) == (120, 6, 24)
    assert q.num_boundary_faces == 2 * (5 * 4 + 4 * 6 + 5 * 6)
    assert q.tpfa_site_error < 1e-13
    assert tpfa_linear_pressure_error(G, gradient=(0.3, -1.0, 2.0)) < 1e-13
    # Sites are not the centroids of the boundary cells; on a tensor grid the centroid
    # TPFA is still consistent.
    assert tpfa_linear_pressure_error(G, points="centroids") < 1e-12


def test_sites_behind_their_boundary_faces():
    """Stepped bottom: some sites lie below their cell, behind its boundary face."""
    nx, ny = 6, 4
    bottom = np.array([0.7, 0.2, 0.6, 0.3, 0.8, 0.1])
    polys, sites = [], []
    for i in range(nx):  # small fixture: a loop over six columns
        poly = [(i, bottom[i]), (i + 1, bottom[i])]
        if i + 1 < nx and bottom[i + 1] > bottom[i]:
            poly.append((i + 1, bottom[i + 1]))
        poly += [(i + 1, 1), (i, 1)]
        if i > 0 and bottom[i - 1] > bottom[i]:
            poly.append((i, bottom[i - 1]))
        polys.append(np.array(poly, float))
    i, j = (m.ravel() for m in np.meshgrid(np.arange(nx), np.arange(1, ny), indexing="xy"))
    polys += list(np.stack([np.column_stack([i, j]), np.column_stack([i + 1, j]),
                            np.column_stack([i + 1, j + 1]), np.column_stack([i, j + 1])], 1))
    sites = np.vstack([np.column_stack([np.arange(nx) + 0.5, np.full(nx, 0.5)]),
                       np.column_stack([i + 0.5, j + 0.5])])
    G = _polygon_grid_2d(polys, sites)
    measure = nx * ny - bottom.sum()
    assert_valid_grid(G, domain_measure=measure)
    q = quality(G, domain_measure=measure)
    assert q.num_sites_outside_cell == 3
    assert not sites_inside_cells(G)[[0, 2, 4]].any() and sites_inside_cells(G)[[1, 3, 5]].all()
    assert q.tpfa_site_error < 1e-13
    # Every cell is a rectangle here, so the centroid TPFA is consistent as well.
    assert q.tpfa_centroid_error < 1e-13


def test_split_cells_share_a_site_outside_both_pieces():
    """A slit cuts the top two cells of the middle column into pieces sharing a site."""
    n, x0, x1 = 5, 2.4, 2.6
    i, j = (m.ravel() for m in np.meshgrid(np.arange(n), np.arange(n), indexing="xy"))
    whole = ~((i == 2) & (j >= 2))
    polys = list(np.stack([np.column_stack([i, j]), np.column_stack([i + 1, j]),
                           np.column_stack([i + 1, j + 1]), np.column_stack([i, j + 1])],
                          1)[whole].astype(float))
    sites = list(np.column_stack([i + 0.5, j + 0.5])[whole])
    index = list(np.flatnonzero(whole))
    polys.append(np.array([(2, 2), (3, 2), (3, 3), (x1, 3), (x0, 3), (2, 3)], float))
    sites.append((2.5, 2.5))
    index.append(12)
    for row in (3, 4):
        polys += [np.array([(2, row), (x0, row), (x0, row + 1), (2, row + 1)], float),
                  np.array([(x1, row), (3, row), (3, row + 1), (x1, row + 1)], float)]
        sites += [(2.5, row + 0.5)] * 2
        index += [5 * row + 2] * 2
    G = _polygon_grid_2d(polys, np.array(sites), site_index=index)
    measure = n * n - (x1 - x0) * 2
    assert_valid_grid(G, domain_measure=measure)
    q = quality(G, domain_measure=measure)
    assert q.num_split_cells == 4 and q.num_sites_outside_cell == 4
    assert q.num_interior_cells == 7
    assert q.tpfa_site_error < 1e-13


@pytest.mark.parametrize("which", ["voronoi_2d", "voronoi_3d"])
def test_map_coordinates_pass_identically(which, request):
    G, measure = request.getfixturevalue(which)
    offset, scale = np.array([1e6, 2e6, -3e6])[: G.dim], 1e4
    H = _with(G, nodes=offset + scale * G.nodes, sites=offset + scale * G.sites)
    assert_valid_grid(H, domain_measure=measure * scale**G.dim)
    q, r = quality(G), quality(H, domain_measure=measure * scale**G.dim)
    assert r.relative_volume_error < 1e-12
    assert r.num_duplicate_nodes == q.num_duplicate_nodes == 0
    assert r.max_closure_error < 1e-11 and r.max_bisector_offset < 1e-11
    assert r.tpfa_site_error < 1e-10
    # Normals of the tiniest 3D Voronoi faces (1e-8 of the largest) carry round-off of
    # eps * 3e6 / 0.1: the reason orthogonality is checked as 1 - cos(angle).
    assert r.max_orthogonality_angle < 1e-8
    assert r.tpfa_centroid_error == pytest.approx(q.tpfa_centroid_error, rel=1e-6)
    assert r.face_area_ratio == pytest.approx(q.face_area_ratio, rel=1e-8)
    # ... and a defect is found the same way.
    f = int(np.flatnonzero((G.neighbors >= 0).all(axis=1))[10])
    bumped = G.nodes.copy()
    bumped[G.face_nodes.row(f)[0]] += 1e-3 * (measure / G.num_cells) ** (1 / G.dim)
    for nodes in (bumped, offset + scale * bumped):
        K = _with(G, nodes=nodes, sites=G.sites if nodes is bumped else H.sites)
        with pytest.raises(InvalidGridError, match="^orthogonality"):
            assert_valid_grid(K)


# ----------------------------------------------------------------------------- defects
@pytest.mark.parametrize("which", ["voronoi_2d", "voronoi_3d", "hex_box"])
def test_perturbed_node_fails_naming_its_faces(which, request):
    G, measure = request.getfixturevalue(which)
    # A face between two cells that touch no boundary: the TPFA solve sees it.
    nb = G.neighbors
    fixed = np.zeros(G.num_cells, bool)
    fixed[nb[(nb < 0).any(axis=1)].max(axis=1)] = True
    free_faces = np.flatnonzero((nb >= 0).all(axis=1) & ~fixed[nb].any(axis=1))
    f = int(free_faces[free_faces.size // 2])
    node = int(G.face_nodes.row(f)[0])
    nodes = G.nodes.copy()
    h = (measure / G.num_cells) ** (1 / G.dim)
    nodes[node] += 1e-3 * h * np.array([0.6, -0.8, 0.3][: G.dim])
    K = _with(G, nodes=nodes)
    with pytest.raises(InvalidGridError, match="^(orthogonality|closure)") as err:
        assert_valid_grid(K)
    incident = set(G.face_nodes.row_of_entry[G.face_nodes.indices == node].tolist())
    assert _named(str(err.value), "face") & incident
    assert quality(K).tpfa_site_error > 1e-7
    assert_valid_grid(K, pebi=False)  # still a valid (non-PEBI) grid


@pytest.mark.parametrize("which", ["voronoi_2d", "voronoi_3d", "hex_box"])
def test_flipped_face_fails_naming_it(which, request):
    G, _ = request.getfixturevalue(which)
    f = int(np.flatnonzero((G.neighbors >= 0).all(axis=1))[7])
    fn = G.face_nodes
    lo, hi = fn.indptr[f], fn.indptr[f + 1]
    indices = fn.indices.copy()
    indices[lo:hi] = indices[lo:hi][::-1]
    K = _with(G, face_nodes=Csr(fn.indptr, indices))
    with pytest.raises(InvalidGridError, match="^closed cells") as err:
        assert_valid_grid(K, pebi=False)
    assert f in _named(str(err.value), "face")
    assert set(G.neighbors[f]) & _named(str(err.value), "cell")
    assert quality(K).max_closure_error > 0.1


def test_swapped_neighbors_fail():
    G = example_grid_2d()
    nb = G.neighbors.copy()
    nb[5] = nb[5, ::-1]
    with pytest.raises(InvalidGridError, match="^closed cells"):
        assert_valid_grid(_with(G, neighbors=nb))


def test_inside_out_cells_fail_on_volume(hex_box):
    G, _ = hex_box
    K = _with(G, nodes=G.nodes * np.array([1.0, 1.0, -1.0]), sites=G.sites * [1, 1, -1])
    with pytest.raises(InvalidGridError, match="^positive volumes: 120 cells"):
        assert_valid_grid(K)
    assert quality(K).num_nonpositive_volume_cells == 120


def test_structural_defects_are_named():
    G = example_grid_2d()
    nb = G.neighbors.copy()
    nb[3, 0] = 12
    with pytest.raises(InvalidGridError, match=r"^index ranges: neighbors .*entry 6 = 12"):
        assert_valid_grid(_with(G, neighbors=nb))
    with pytest.raises(InvalidGridError, match="^index ranges"):
        quality(_with(G, neighbors=nb))
    nb = G.neighbors.copy()
    nb[0] = -1  # face 0 was a boundary face of cell 0
    with pytest.raises(InvalidGridError, match="^neighbors: 1 faces have -1 on both sides: "
                       "face 0"):
        assert_valid_grid(_with(G, neighbors=nb))
    nb = G.neighbors.copy()
    nb[0, 0] = 1
    with pytest.raises(InvalidGridError,
                       match="^cell-face consistency.*face 0 names cell 1, which does not"):
        assert_valid_grid(_with(G, neighbors=nb))
    cf = G.cell_faces
    with pytest.raises(InvalidGridError, match="^cell-face consistency.*cell 0 lists face 0 twice"
                       "|^cell-face consistency: 1 faces are listed twice by a cell: cell 0"):
        faces = cf.indices.copy()
        faces[1] = faces[0]
        assert_valid_grid(_with(G, cell_faces=Csr(cf.indptr, faces)))


def test_duplicate_and_degenerate_nodes():
    G = example_grid_2d()
    # A copy of node 19 (never referenced) sits on top of it.
    K = _with(G, nodes=np.vstack([G.nodes, G.nodes[19] + 1e-14]))
    assert duplicate_nodes(K).tolist() == [[19, 20]]
    with pytest.raises(InvalidGridError,
                       match=r"^duplicate nodes: 1 node pairs .*nodes 19 and 20"):
        assert_valid_grid(K)
    assert quality(K).num_duplicate_nodes == 1
    # Collapse face 0 (nodes 0 -> 1) to a point.
    nodes = G.nodes.copy()
    nodes[1] = nodes[0]
    with pytest.raises(InvalidGridError, match="^degenerate faces: .*face 0"):
        assert_valid_grid(_with(G, nodes=nodes))


def test_wrong_face_order_and_domain_measure():
    G = example_grid_2d()
    cf = G.cell_faces
    faces = cf.indices.copy()
    faces[[0, 1]] = faces[[1, 0]]
    with pytest.raises(InvalidGridError, match="^2D face order: .*cell 0"):
        assert_valid_grid(_with(G, cell_faces=Csr(cf.indptr, faces)))
    with pytest.raises(InvalidGridError, match="^domain measure: .*relative error 0.0909"):
        assert_valid_grid(G, domain_measure=11.0)


def test_grid_without_sites():
    G = _with(example_grid_2d(), sites=None)
    assert_valid_grid(G, pebi=False)
    with pytest.raises(InvalidGridError, match="^sites: 12 cells have no finite site"):
        assert_valid_grid(G)
    q = quality(G)
    assert q.tpfa_site_error is None and q.max_orthogonality_angle is None
    assert q.num_sites_outside_cell is None and q.tpfa_centroid_error < 1e-14
    with pytest.raises(InvalidGridError, match="no finite sites"):
        tpfa_linear_pressure_error(G)


def test_non_pebi_sites_fail_orthogonality_then_bisector():
    G = example_grid_2d()
    sites = G.sites.copy()
    sites[5, 1] += 0.1  # cell 5 = (1, 1): faces to its left/right neighbours tilt
    with pytest.raises(InvalidGridError, match="^orthogonality") as err:
        assert_valid_grid(_with(G, sites=sites))
    assert _named(str(err.value), "face") == {22, 23}  # x = 1 and x = 2 beside cell 5
    sites = G.sites.copy()
    sites[[1, 5, 9], 0] += 0.1  # column 1 moves along x: its side faces leave the bisectors
    K = _with(G, sites=sites)
    with pytest.raises(InvalidGridError, match="^bisector: 6 interior faces") as err:
        assert_valid_grid(K)
    named = _named(str(err.value), "face")
    assert len(named) == 5 and named <= {17, 18, 22, 23, 27, 28}
    assert np.nanmax(face_orthogonality_angles(K)) == 0.0


def test_tpfa_without_interior_cells_and_argument_checks():
    G = example_grid_2d(2, 2)
    assert tpfa_linear_pressure_error(G) == 0.0
    assert tpfa_linear_pressure_error(G, points="centroids") == 0.0
    with pytest.raises(ValueError, match="points"):
        tpfa_linear_pressure_error(G, points="nodes")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="2 finite components"):
        tpfa_linear_pressure_error(G, gradient=(1, 2, 3))
    assert cell_closure_errors(G).tolist() == [0.0] * 4


def test_report_formats():
    q = quality(example_grid_2d(), domain_measure=12.0)
    assert isinstance(q, QualityReport)
    d = q.as_dict()
    assert list(d)[:4] == ["dim", "num_cells", "num_faces", "num_nodes"]
    assert {"tpfa_site_error", "tpfa_centroid_error", "max_orthogonality_angle",
            "max_bisector_offset", "num_split_cells", "num_sites_outside_cell",
            "relative_volume_error", "face_area_ratio", "max_closure_error"} <= set(d)
    md = q.to_markdown().splitlines()
    assert md[0].startswith("| metric") and len(md) == len(d) + 2
    assert "| num_cells " in q.to_markdown() and "num_cells" in str(q)
    assert "n/a" in str(quality(example_grid_2d()))  # no domain measure
    with pytest.raises(AttributeError):
        q.num_cells = 3  # type: ignore[misc]


def test_public_quality_is_the_function_after_importing_testing():
    code = ("import pebigrid.testing, pebigrid; "
            "assert callable(pebigrid.quality), type(pebigrid.quality)")
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)


def test_centroid_tpfa_matches_a_hand_computed_solve():
    """One free cell: its pressure is the T-weighted mean of its neighbours' (MRST style)."""
    G = example_grid_2d(3, 3)
    nodes = G.nodes.copy()
    nodes[5] += (0.2, 0.1)  # a corner of the middle cell 4 (and of cells 0, 1, 3)
    G = _with(G, nodes=nodes)
    geo, g = G.geometry, np.array([1.0, 0.37])
    c = geo.cell_centroids
    num = den = 0.0
    for f in G.cell_faces.row(4):  # the four faces of the one free cell
        other = int(G.neighbors[f][G.neighbors[f] != 4][0])
        half = []
        for cell in (4, other):
            out = geo.face_normals[f] * (1 if G.neighbors[f, 0] == cell else -1)
            d = geo.face_centroids[f] - c[cell]
            half.append(geo.face_areas[f] * d @ out / (d @ d))
        t = 1 / (1 / half[0] + 1 / half[1])
        num, den = num + t * (c[other] @ g), den + t
    exact = c @ g
    expected = abs(num / den - exact[4]) / (exact.max() - exact.min())
    assert expected > 1e-4
    got = tpfa_linear_pressure_error(G, points="centroids", gradient=g)
    assert got == pytest.approx(expected, rel=1e-10)
    assert quality(G).tpfa_centroid_error == pytest.approx(expected, rel=1e-10)


def test_bad_domain_measure_argument():
    with pytest.raises(ValueError, match="positive"):
        assert_valid_grid(example_grid_2d(), domain_measure=0.0)
    with pytest.raises(ValueError, match="positive"):
        quality(example_grid_2d(), domain_measure=-1.0)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), jitter=st.floats(0.05, 0.45), dim=st.sampled_from([2, 3]))
def test_random_voronoi_grids_pass(seed, jitter, dim):
    G, measure = _voronoi_grid(_jittered(6 if dim == 2 else 4, dim, seed=seed, jitter=jitter))
    if G.num_cells == 0:
        return
    assert_valid_grid(G, domain_measure=measure)
    assert tpfa_linear_pressure_error(G) < 1e-11


def test_face_with_three_nodes_in_2d():
    G = example_grid_2d()
    fn = G.face_nodes
    counts = fn.counts.copy()
    counts[3] = 3
    indices = np.insert(fn.indices, fn.indptr[4], 7)
    K = _with(G, face_nodes=Csr.from_counts(counts, indices))
    with pytest.raises(InvalidGridError,
                       match="^face nodes: 2D faces need exactly 2 nodes.*face 3"):
        assert_valid_grid(K)
    with pytest.raises(InvalidGridError, match="^face nodes"):
        quality(K)
