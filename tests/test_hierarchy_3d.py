"""The 0D-3D PEBI-conformity hierarchy (chapter 1.4.3): surface_intersections_3d,
line_grid_3d, surface_grid_3d, volume_grid_3d."""

import numpy as np
import pytest
import shapely

from pebigrid.errors import (
    ConstraintConflictError,
    InvalidGeometryError,
    OptionError,
    PebigridError,
)
from pebigrid.hierarchy import (
    elliptic_surface_3d,
    line_grid_3d,
    surface_grid_3d,
    surface_intersections_3d,
    volume_grid_3d,
)
from pebigrid.checks.metrics import tpfa_linear_pressure_error
from pebigrid.testing import assert_valid_grid

DS = 0.25
GAMMA = DS / np.array([1.0, 4.0, 8.0])
SIZE = np.array([6.0, 6.0, 6.0])
L = float(np.linalg.norm(SIZE))


def chapter_surfaces(shift=0.0):
    return [elliptic_surface_3d(np.array([3, 3, 3]) + shift, 1.5, 1.5, 0, 0, np.pi / 2),
            np.array([[2, 2, 3.3], [5, 2, 3.3], [5, 4, 3.3], [2, 4, 3.3]]) + shift,
            np.array([[3, 1, 1], [3, 5, 1], [3, 5, 5], [3, 1, 5]], float) + shift]


def build(surf, ds=DS, gamma=GAMMA, origin=(0.0, 0.0, 0.0), size=SIZE):
    I = surface_intersections_3d(surf)
    g1 = line_grid_3d(I, gamma[0], ds)
    g2 = surface_grid_3d(surf, g1, I, ds, gamma[1])
    G = volume_grid_3d(size, surf, g2, ds, gamma[2], origin=origin)
    return I, g1, g2, G


@pytest.fixture(scope="module")
def chapter():
    return build(chapter_surfaces())


# --------------------------------------------------------------------------- surfaces
def test_elliptic_surface_chapter_call_is_vertical_circle():
    p = elliptic_surface_3d([3, 3, 3], 1.5, 1.5, 0, 0, np.pi / 2)
    assert p.shape == (16, 3)
    np.testing.assert_allclose(p[:, 1], 3.0, atol=1e-14)       # the plane y = 3
    np.testing.assert_allclose(np.linalg.norm(p - 3.0, axis=1), 1.5, rtol=1e-14)


def test_elliptic_surface_rotations():
    p = elliptic_surface_3d([0, 0, 0], 2.0, 1.0, np.pi / 2, 0, 0, num_points=8)
    np.testing.assert_allclose(p[0], [0, 2, 0], atol=1e-14)    # a axis turned to y
    p = elliptic_surface_3d([0, 0, 0], 2.0, 1.0, 0, np.pi / 2, np.pi / 2, num_points=8)
    # strike along y, dip 90: the plane x = 0
    np.testing.assert_allclose(p[:, 0], 0, atol=1e-14)
    with pytest.raises(InvalidGeometryError):
        elliptic_surface_3d([0, 0], 1, 1, 0, 0, 0)
    with pytest.raises(InvalidGeometryError):
        elliptic_surface_3d([0, 0, 0], -1, 1, 0, 0, 0)


# --------------------------------------------------------------------------- 0D / 1D
def test_chapter_intersections(chapter):
    I = chapter[0]
    assert I.num_lines == 6
    np.testing.assert_allclose(I.points, [[3, 3, 3.3]], atol=1e-12)
    # every line has exactly one end at the 0D point, exactly at its coordinates
    assert sorted((I.line_points >= 0).sum(axis=1).tolist()) == [1] * 6
    ends = I.lines[I.line_points >= 0]
    assert np.all(ends == I.points[0])
    # two lines per pair of surfaces, four lines per surface
    assert sorted(map(tuple, I.line_surfaces.tolist())) == [(0, 1)] * 2 + [(0, 2)] * 2 + \
        [(1, 2)] * 2
    assert [len(s) for s in I.surface_lines] == [4, 4, 4]
    # lines meet only at end points
    for a in range(6):
        for b in range(a + 1, 6):
            pa = I.lines[a][0] + np.linspace(0.01, 0.99, 50)[:, None] * np.diff(I.lines[a], axis=0)
            pb = I.lines[b][0] + np.linspace(0.01, 0.99, 50)[:, None] * np.diff(I.lines[b], axis=0)
            assert np.linalg.norm(pa[:, None] - pb[None], axis=2).min() > 1e-3
    # the chapter's geometry: rectangle x rectangle from y = 2 to 4 at x = 3, z = 3.3
    ln = I.lines[(I.line_surfaces == [1, 2]).all(axis=1)]
    np.testing.assert_allclose(sorted(ln[:, :, 1].ravel()), [2, 3, 3, 4], atol=1e-12)


def test_line_grids_gamma_at_0d_points(chapter):
    I, g1 = chapter[0], chapter[1]
    assert len(g1) == 6
    for g in g1:
        for side, node, site in ((0, g.nodes[0], g.sites[0]), (1, g.nodes[-1], g.sites[-1])):
            if g.end_points[side] >= 0:
                np.testing.assert_allclose(node, I.points[g.end_points[side]], atol=0)
                assert abs(np.linalg.norm(site - node) - GAMMA[0]) <= 1e-12 * L
        # nodes are the midpoints; spacing about ds
        np.testing.assert_allclose(g.nodes[1:-1], 0.5 * (g.sites[1:] + g.sites[:-1]))
        step = np.linalg.norm(np.diff(g.sites, axis=0), axis=1)
        assert np.all((step > 0.6 * DS) & (step < 1.5 * DS))
        d = np.linalg.norm(g.sites - g.nodes[0], axis=1)
        assert np.all(np.diff(d) > 0)                             # ordered along the line


def test_line_grid_refuses_short_line():
    surf = [[[0, 0, 0], [2, 0, 0], [2, 0, 2], [0, 0, 2]],
            [[1, -1, 0], [1, 1, 0], [1, 1, 2], [1, -1, 2]],
            [[0, -1, 1.9], [2, -1, 1.9], [2, 1, 1.9], [0, 1, 1.9]]]
    I = surface_intersections_3d(surf)
    with pytest.raises(ConstraintConflictError, match="gamma"):
        line_grid_3d(I, 0.25)


# --------------------------------------------------------------------------- 2D
def test_surface_grids_conform_to_1d(chapter):
    I, g1, g2, _ = chapter
    for k, g in enumerate(g2):
        G2 = g.grid
        area = shapely.Polygon(g.polygon).area
        assert_valid_grid(G2, domain_measure=area)
        assert np.isclose(G2.geometry.cell_volumes.sum(), area, rtol=1e-12)
        np.testing.assert_allclose(g.to_3d(g.polygon), I.polygons[k], atol=1e-12 * L)
        assert sorted(g.lines.tolist()) == sorted(I.surface_lines[k].tolist())
        fn = G2.face_nodes.indices.reshape(-1, 2)
        for li, faces in zip(g.lines, g.line_faces):
            nd = g1[li].nodes
            assert len(faces) == g1[li].num_cells
            a, b = g.to_3d(G2.nodes[fn[faces, 0]]), g.to_3d(G2.nodes[fn[faces, 1]])
            d = np.linalg.norm
            err = np.minimum(np.maximum(d(a - nd[:-1], axis=1), d(b - nd[1:], axis=1)),
                             np.maximum(d(b - nd[:-1], axis=1), d(a - nd[1:], axis=1)))
            assert err.max() <= 1e-9 * L
            assert np.all(G2.face_constraint[faces] == li)


def test_surface_grid_refuses_lines_at_sharp_angle():
    # two vertical planes crossing a horizontal one: on it, the lines meet at 10 degrees
    a = np.radians(10)
    surf = [[[0, 0, 1], [4, 0, 1], [4, 4, 1], [0, 4, 1]],
            [[0.5, 2, 0], [3.5, 2, 0], [3.5, 2, 2], [0.5, 2, 2]],
            [[2 - 1.5 * np.cos(a), 2 - 1.5 * np.sin(a), 0],
             [2 + 1.5 * np.cos(a), 2 + 1.5 * np.sin(a), 0],
             [2 + 1.5 * np.cos(a), 2 + 1.5 * np.sin(a), 2],
             [2 - 1.5 * np.cos(a), 2 - 1.5 * np.sin(a), 2]]]
    I = surface_intersections_3d(surf)
    g1 = line_grid_3d(I, GAMMA[0], DS)
    with pytest.raises(ConstraintConflictError,
                       match=r"surfaces\[0\]: lines .* too sharp an angle near \("):
        surface_grid_3d(surf, g1, I, DS, GAMMA[1])


# --------------------------------------------------------------------------- 3D
def _labelled(G, k, g2):
    """Plane offsets, coverage and overshoot of the faces labelled k."""
    f = np.flatnonzero(G.face_constraint == k)
    fn = G.face_nodes
    polys, off = [], 0.0
    for i in f:
        x = G.nodes[fn.indices[fn.indptr[i]:fn.indptr[i + 1]]] - g2.centre
        off = max(off, float(np.abs(x @ g2.normal).max()))
        polys.append(shapely.Polygon(np.column_stack([x @ g2.e1, x @ g2.e2])))
    union = shapely.union_all(polys)
    target = shapely.Polygon(g2.polygon)
    return (off, union.intersection(target).area / target.area,
            union.difference(target).area / target.area)


def _check_3d(G, g2, origin=np.zeros(3), size=SIZE):
    Lg = float(np.linalg.norm(size))
    assert_valid_grid(G, domain_measure=float(np.prod(size)))
    assert tpfa_linear_pressure_error(G) < 1e-10
    for k, g in enumerate(g2):
        off, cover, over = _labelled(G, k, g)
        assert off <= 1e-9 * Lg
        assert cover >= 0.98
        assert over <= 0.05
        # the 3D faces reproduce the 2D cells: exactly away from the rim
        f = G.info["surface_faces"][k]
        assert np.all(G.face_constraint[f] == k)
        assert (G.face_constraint == k).sum() == g.grid.num_cells
        a3 = G.geometry.face_areas[f]
        a2 = g.grid.geometry.cell_volumes
        rim = np.zeros(g.grid.num_cells, bool)
        bf = g.grid.boundary_faces
        rim[g.grid.neighbors[bf].max(axis=1)] = True
        np.testing.assert_allclose(a3[~rim], a2[~rim], rtol=1e-9)
        assert np.all(a3[rim] >= a2[rim] * (1 - 1e-9))
        c3 = G.geometry.face_centroids[f]
        c2 = g.to_3d(g.grid.geometry.cell_centroids)
        assert np.abs(c3 - c2)[~rim].max() <= 1e-9 * Lg


def test_chapter_volume_grid(chapter):
    I, g1, g2, G = chapter
    assert G.dim == 3 and G.kind == "volumeGrid3D"
    _check_3d(G, g2)
    assert max(G.info["surface_area_ratio"]) <= 1.05
    assert min(G.info["surface_area_ratio"]) >= 1 - 1e-9


@pytest.mark.parametrize("ds", [0.3])
def test_other_spacing(ds):
    _, _, g2, G = build(chapter_surfaces(), ds=ds, gamma=ds / np.array([1.0, 4.0, 8.0]))
    _check_3d(G, g2)


@pytest.mark.slow
def test_map_coordinates():
    shift = 5e5
    o = np.full(3, shift)
    _, _, g2, G = build(chapter_surfaces(shift), origin=o)
    _check_3d(G, g2, origin=o)


def test_deterministic(chapter):
    G = chapter[3]
    G2 = build(chapter_surfaces())[3]
    assert np.array_equal(G.nodes, G2.nodes)
    assert np.array_equal(G.face_nodes.indices, G2.face_nodes.indices)
    assert np.array_equal(G.neighbors, G2.neighbors)
    assert np.array_equal(G.face_constraint, G2.face_constraint)


# --------------------------------------------------------------------------- sharp angles
def _crossing(deg, x0=1.5, x1=4.5, half=2.0):
    """A horizontal rectangle and a rectangle through its mid-line at ``deg`` degrees; by
    default the line ends inside the horizontal one (T), with ``x0=1, x1=5`` it runs
    through both (X)."""
    t = np.radians(deg)
    c, s = np.cos(t), np.sin(t)
    return [[[1, 1, 3], [5, 1, 3], [5, 5, 3], [1, 5, 3]],
            [[x0, 3 - half * c, 3 - half * s], [x1, 3 - half * c, 3 - half * s],
             [x1, 3 + half * c, 3 + half * s], [x0, 3 + half * c, 3 + half * s]]]


@pytest.mark.parametrize("deg", [90, 80])
@pytest.mark.slow
def test_crossing_fractures_handled(deg):
    _, _, g2, G = build(_crossing(deg))
    _check_3d(G, g2)
    assert G.info["surface_gamma"] == (GAMMA[2], GAMMA[2])      # no reduction needed


@pytest.mark.parametrize("deg", [70, 45, 30])
@pytest.mark.slow
def test_crossing_sharp_t(deg):
    # the line ends inside the horizontal rectangle: the end sites and the background
    # sites near the other surface are placed so that both keep their faces
    _, _, g2, G = build(_crossing(deg))
    _check_3d(G, g2)
    gam = G.info["surface_gamma"]
    assert gam[0] == gam[1] <= GAMMA[2]
    assert gam[0] < GAMMA[1] * np.tan(np.radians(deg) / 2)


@pytest.mark.parametrize("deg", [60, 45, 30])
@pytest.mark.slow
def test_crossing_sharp_x(deg):
    # the line runs through both rectangles (of different widths: different 2D grids)
    _, _, g2, G = build(_crossing(deg, 1.0, 5.0, 1.7))
    _check_3d(G, g2)


def test_sharp_angle_min_gamma_refused():
    # at 30 degrees the faces need gamma_3 < gamma_2 tan(15 deg): refused if not allowed
    with pytest.raises(ConstraintConflictError,
                       match=r"surfaces\[0\] and surfaces\[1\] meet at too sharp an "
                             r"angle.* below min_gamma"):
        I = surface_intersections_3d(_crossing(30))
        g1 = line_grid_3d(I, GAMMA[0], DS)
        g2 = surface_grid_3d(_crossing(30), g1, I, DS, GAMMA[1])
        volume_grid_3d(SIZE, _crossing(30), g2, DS, GAMMA[2], min_gamma=GAMMA[2])


@pytest.mark.parametrize("deg", [10, 5])
def test_sharp_angle_refused(deg):
    with pytest.raises(ConstraintConflictError,
                       match=r"surfaces\[0\] and surfaces\[1\] meet at too sharp an "
                             r"angle.* near \("):
        build(_crossing(deg))


# --------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("poly, what", [
    ([[0, 0, 0], [1, 0, 0], [np.nan, 1, 0]], "NaN"),
    ([[0, 0, 0], [1, 0, 0], [1, 1, 0.1], [0, 1, 0]], "not planar"),
    ([[0, 0, 0], [2, 0, 0], [1, 0.2, 0], [2, 2, 0], [0, 2, 0]], "not convex"),
    ([[0, 0, 0], [1, 0, 0], [2, 0, 0]], "zero area"),
    ([[0, 0, 0], [0, 0, 0], [0, 0, 0]], "zero area"),
    ([[0, 0], [1, 0], [1, 1]], "shape"),
])
def test_bad_polygons(poly, what):
    with pytest.raises(InvalidGeometryError, match=what):
        surface_intersections_3d([poly])


def test_coplanar_overlap_refused():
    a = [[0, 0, 1], [2, 0, 1], [2, 2, 1], [0, 2, 1]]
    b = [[1, 1, 1], [3, 1, 1], [3, 3, 1], [1, 3, 1]]
    with pytest.raises(ConstraintConflictError, match="coplanar"):
        surface_intersections_3d([a, b])
    # coplanar but apart: no intersection
    c = [[5, 5, 1], [6, 5, 1], [6, 6, 1]]
    assert surface_intersections_3d([a, c]).num_lines == 0


def test_bad_sizes_and_domain(chapter):
    I, g1, g2, _ = chapter
    surf = chapter_surfaces()
    with pytest.raises(OptionError):
        line_grid_3d(I, 0.0)
    with pytest.raises(OptionError):
        surface_grid_3d(surf, g1, I, -1.0, 0.1)
    with pytest.raises(InvalidGeometryError):
        surface_grid_3d(surf[:2], g1, I, DS, 0.1)
    with pytest.raises(InvalidGeometryError, match="leaves the domain"):
        volume_grid_3d([4, 4, 4], surf, g2, DS, GAMMA[2])
    with pytest.raises(PebigridError):
        volume_grid_3d([6, 6, 6], surf, g2[:2], DS, GAMMA[2])
    assert issubclass(ConstraintConflictError, ValueError)


def test_example_script(tmp_path):
    import importlib.util
    from pathlib import Path

    pytest.importorskip("matplotlib")
    path = Path(__file__).resolve().parents[1] / "examples" / "hierarchy_3d.py"
    spec = importlib.util.spec_from_file_location("example_hierarchy_3d", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    png, vtu = mod.main(["--out", str(tmp_path), "--small", "--backend", "matplotlib"])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert vtu.stat().st_size > 0


# A fracture only one or two cells across held too few DistMesh points for its
# background ("only 2 point(s) fit in the domain with h0 = 0.2", 7 of 40 random
# networks of the sweep): it now takes a finer background (seeds 11 and 21 build, exact).
@pytest.mark.parametrize("seed", [11, 21])
def test_small_fracture_takes_a_finer_background(seed):
    from pebigrid.testing import assert_face_conformity_3d, random_fault_network_3d

    faults, _, h = random_fault_network_3d(seed)
    assert h == 0.2
    from pebigrid.hierarchy import fracture_grid_3d

    G = fracture_grid_3d(h, (1, 1, 1), face_constraints=faults)
    assert_valid_grid(G, domain_measure=1.0)
    assert_face_conformity_3d(G, faults, box=((0, 0, 0), (1, 1, 1)))
