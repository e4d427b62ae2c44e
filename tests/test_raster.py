"""Property-adapted areal grids (upr 1.6.3): raster size functions, raster contours, the
channelised test field, and the two grids of the chapter on it."""

from __future__ import annotations

import functools
import warnings

import numpy as np
import pytest

import pebigrid
from pebigrid.errors import InvalidGeometryError, OptionError
from pebigrid.geomodel.raster import channelised_field, raster_contours, raster_size_function
from pebigrid.testing import assert_face_conformity, assert_valid_grid

# half an SPE10 Upper Ness layer: 60 x 110 pixels, here of 10 m
SHAPE = (60, 110)
EXT = (0.0, 1100.0, 0.0, 600.0)
BOX = [[0, 0], [1100, 0], [1100, 600], [0, 600]]
DX = 10.0
THR = np.sqrt(1000.0)          # channel: k > sqrt(k_channel k_background)


@functools.cache
def field():
    return channelised_field(SHAPE, seed=0)


def pixel_of(xy):
    i = np.clip((xy[:, 0] // DX).astype(int), 0, SHAPE[1] - 1)
    j = np.clip((xy[:, 1] // DX).astype(int), 0, SHAPE[0] - 1)
    return j, i


def density_grid(size, **kw):
    """The chapter's density-based grid: DistMesh sites with the size function, sent to
    clipped_pebi_2d (upr composes distmesh2d + clippedPebi2D the same way)."""
    from pebigrid.optimize.distmesh import distmesh_2d, rectangle_signed_distance

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # DistMesh's ConvergenceWarning
        res = distmesh_2d(rectangle_signed_distance(0, 0, 1100, 600), size, size.smallest,
                          (0, 0, 1100, 600), max_iter=200, **kw)
    return pebigrid.clipped_pebi_2d(res.points, BOX)


@functools.cache
def adapted():
    size = raster_size_function(field(), EXT, threshold=THR, h_min=DX, h_max=25.0)
    return size, density_grid(size)


@functools.cache
def conforming():
    lines = raster_contours(np.log10(field()), EXT, np.log10(THR), smooth=1.0, min_length=40)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        G = pebigrid.pebi_grid_2d(30.0, boundary=BOX, face_constraints=lines, fc_factor=0.3,
                                  fc_refinement=True, fc_eps=0.07 * 1100, linearize=True)
    return lines, G


def preservation(G):
    """(Wasserstein distance of log10 k, channel components in the grid, in the raster)."""
    from scipy.ndimage import label
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.stats import wasserstein_distance

    k = field()
    kc = k[pixel_of(G.geometry.cell_centroids)]         # nearest pixel (sampleFromBox)
    dist = wasserstein_distance(np.log10(k).ravel(), np.log10(kc),
                                v_weights=G.geometry.cell_volumes)
    ch = kc > THR
    n = G.neighbors
    inner = (n[:, 0] >= 0) & (n[:, 1] >= 0)
    a, b = n[inner, 0], n[inner, 1]
    both = ch[a] & ch[b]
    A = coo_matrix((np.ones(both.sum()), (a[both], b[both])), shape=(G.num_cells,) * 2)
    _, lab = connected_components(A, directed=False)
    grid_channels = np.unique(lab[ch]).size
    raster_channels = label(k > THR)[1]
    return dist, grid_channels, raster_channels


# ------------------------------------------------------------------------------ field

def test_channelised_field_is_deterministic_and_channelised():
    a = channelised_field((40, 80), seed=3)
    b = channelised_field((40, 80), seed=3)
    c = channelised_field((40, 80), seed=4)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert a.shape == (40, 80) and np.all(a > 0)
    ch = a > THR
    assert abs(ch.mean() - 0.3) < 0.01
    # two facies three decades apart, nothing in between
    assert np.all((np.log10(a) < 1.0) | (np.log10(a) > 2.0))
    # elongated along x: the mask changes more often down the columns than along the rows
    assert np.mean(ch[1:] != ch[:-1]) > 2 * np.mean(ch[:, 1:] != ch[:, :-1])


def test_channelised_field_rejects_bad_input():
    with pytest.raises(OptionError, match="fraction"):
        channelised_field((10, 10), fraction=1.0)
    with pytest.raises(InvalidGeometryError, match="shape"):
        channelised_field((1, 10))
    with pytest.raises(OptionError, match="correlation"):
        channelised_field((10, 10), correlation=(0, 2))


# ---------------------------------------------------------------------- size function

def test_size_function_small_in_channels_large_outside():
    k = field()
    size = raster_size_function(k, EXT, threshold=THR, h_min=DX, h_max=25.0)
    j, i = np.mgrid[0:SHAPE[0], 0:SHAPE[1]]
    centres = np.column_stack([(i.ravel() + 0.5) * DX, (j.ravel() + 0.5) * DX])
    h = size(centres).reshape(SHAPE)
    assert np.allclose(h, size.sizes)                 # bilinear is exact at the centres
    assert DX <= h.min() and h.max() <= 25.0
    ch = k > THR
    assert np.median(h[ch]) < 1.3 * DX
    from scipy.ndimage import binary_dilation

    far = ~binary_dilation(ch, iterations=8)
    assert far.any() and np.median(h[far]) > 0.95 * 25.0
    # vectorised over any leading shape, constant beyond the outermost centres
    assert size(centres.reshape(2, -1, 2)).shape == (2, centres.shape[0] // 2)
    assert size([[-50.0, 5.0]])[0] == size([[5.0, 5.0]])[0]


def test_size_function_from_gradient():
    k = field()
    size = raster_size_function(k, EXT, smooth=1.0, h_min=DX, h_max=40.0)
    ch = k > THR
    from scipy.ndimage import binary_dilation, binary_erosion

    edge = binary_dilation(ch) & ~binary_erosion(ch)
    assert np.median(size.sizes[edge]) < 0.5 * np.median(size.sizes[~edge])


def test_size_function_rejects_bad_input():
    k = field()
    with pytest.raises(OptionError, match="h_max"):
        raster_size_function(k, EXT, threshold=THR, h_min=10, h_max=5)
    with pytest.raises(OptionError, match="does not split"):
        raster_size_function(k, EXT, threshold=1e9, h_min=1, h_max=5)
    with pytest.raises(InvalidGeometryError, match="extent"):
        raster_size_function(k, (0, 0, 0, 1), threshold=THR, h_min=1, h_max=5)
    bad = k.copy()
    bad[3, 4] = np.nan
    with pytest.raises(InvalidGeometryError, match="row 3, column 4"):
        raster_size_function(bad, EXT, threshold=THR, h_min=1, h_max=5)
    with pytest.raises(InvalidGeometryError, match="positive"):
        raster_size_function(-k, EXT, h_min=1, h_max=5)


# --------------------------------------------------------------------------- contours

def test_contours_lie_on_the_level_set():
    from scipy.ndimage import gaussian_filter, map_coordinates

    lk = np.log10(field())
    smooth = gaussian_filter(lk, 1.0, mode="nearest")
    level = np.log10(THR)
    for simplify in (0.0, None):
        lines = raster_contours(lk, EXT, level, smooth=1.0, simplify=simplify)
        assert lines and all(line.ndim == 2 and line.shape[1] == 2 for line in lines)
        pts = np.vstack(lines)
        assert np.all((pts >= [0, 0]) & (pts <= [1100, 600]))
        # the padded raster: values constant beyond the outermost pixel centres
        val = map_coordinates(smooth, [pts[:, 1] / DX - 0.5, pts[:, 0] / DX - 0.5], order=1,
                              mode="nearest")
        assert np.abs(val - level).max() < 1e-9
        for line in lines:                               # open, no repeated vertices
            assert not np.array_equal(line[0], line[-1])
            assert np.all(np.any(line[1:] != line[:-1], axis=1))
    # simplification keeps far fewer vertices
    assert sum(map(len, raster_contours(lk, EXT, level, smooth=1.0))) < \
        0.3 * sum(map(len, raster_contours(lk, EXT, level, smooth=1.0, simplify=0)))


def test_contours_cleaning_and_splitting():
    y, x = np.mgrid[0:40, 0:40] + 0.5
    r = np.hypot(x - 20, y - 20)
    ring = raster_contours(r, (0, 40, 0, 40), 10.0, split_closed=False)
    assert len(ring) == 1 and np.array_equal(ring[0][0], ring[0][-1])
    halves = raster_contours(r, (0, 40, 0, 40), 10.0)
    assert len(halves) == 2 and np.array_equal(halves[0][-1], halves[1][0])
    assert np.array_equal(halves[0][0], halves[1][-1])
    # a small loop (two pixels across, 6 m around) is clutter, dropped by min_length
    assert raster_contours(r, (0, 40, 0, 40), 1.0, min_length=10) == []
    assert len(raster_contours(r, (0, 40, 0, 40), 1.0, min_length=0)) == 2
    assert len(raster_contours(r, (0, 40, 0, 40), 10.0, min_length=10)) == 2
    # lines leaving the raster end on the extent's edge
    (line,) = raster_contours(x, (0, 40, 0, 40), 12.3)
    assert sorted(line[[0, -1], 1].tolist()) == [0.0, 40.0]
    with pytest.raises(OptionError, match="level"):
        raster_contours(x, (0, 40, 0, 40), np.nan)


# ------------------------------------------------------------------------------ grids

def test_density_adapted_grid_is_valid_and_finer_in_channels():
    size, G = adapted()
    assert_valid_grid(G, domain_measure=1100 * 600)
    ch = field()[pixel_of(G.geometry.cell_centroids)] > THR
    area = G.geometry.cell_volumes
    a_in, a_out = area[ch].mean(), area[~ch].mean()
    assert a_in < 0.6 * a_out
    # against the Cartesian original (6600 pixels) and a uniform grid of h_min
    from pebigrid.optimize.distmesh import distmesh_2d, rectangle_signed_distance

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        uniform = distmesh_2d(rectangle_signed_distance(0, 0, 1100, 600),
                              lambda p: np.ones(len(p)), DX, (0, 0, 1100, 600),
                              max_iter=1).num_points
    assert G.num_cells < 0.75 * SHAPE[0] * SHAPE[1] and G.num_cells < 0.6 * uniform
    dist, n_grid, n_raster = preservation(G)
    print(f"\ndensity grid: {G.num_cells} cells ({G.num_cells / 6600 - 1:+.0%} vs 6600 "
          f"pixels, {G.num_cells / uniform - 1:+.0%} vs {uniform} uniform h_min), mean "
          f"area {a_in:.0f} m2 in channels, {a_out:.0f} m2 outside; W1(log10 k) = "
          f"{dist:.3f}, channel components {n_grid} (raster {n_raster})")


def test_density_adapted_grid_is_deterministic():
    size, G = adapted()
    H = density_grid(size)
    assert np.array_equal(G.nodes, H.nodes)


def test_contour_conforming_grid():
    lines, G = conforming()
    assert_valid_grid(G, domain_measure=1100 * 600)
    assert_face_conformity(G, lines, boundary=BOX)
    dist, n_grid, n_raster = preservation(G)
    assert G.num_cells < SHAPE[0] * SHAPE[1]
    print(f"\ncontour grid: {G.num_cells} cells ({G.num_cells / 6600 - 1:+.0%} vs 6600 "
          f"pixels), {len(lines)} contour lines; W1(log10 k) = {dist:.3f}, channel "
          f"components {n_grid} (raster {n_raster})")


def test_pebi_grid_2d_with_a_raster_size_function():
    """Contours as faults and the raster density for the background, in one builder."""
    k = channelised_field((40, 60), seed=3)
    extent = (0.0, 600.0, 0.0, 400.0)
    size = raster_size_function(k, extent, threshold=float(np.sqrt(k.max() * k.min())),
                                h_min=15.0, h_max=40.0)
    lines = raster_contours(np.log10(k), extent, 1.5, min_length=120.0)[:3]
    bd = [[0, 0], [600, 0], [600, 400], [0, 400]]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        G = pebigrid.pebi_grid_2d(40.0, boundary=bd, face_constraints=lines,
                                  size_function=lambda p: size(p) / 40.0)
        U = pebigrid.pebi_grid_2d(40.0, boundary=bd, face_constraints=lines)
    assert_valid_grid(G, domain_measure=600 * 400)
    assert_face_conformity(G, lines, boundary=bd)
    assert G.num_cells > 1.3 * U.num_cells      # the channels are refined
    with pytest.raises(pebigrid.OptionError, match="size_function"):
        pebigrid.pebi_grid_2d(40.0, boundary=bd, size_function=lambda p: -np.ones(len(p)))
    with pytest.raises(pebigrid.OptionError, match="size_function"):
        pebigrid.pebi_grid_2d(40.0, boundary=bd, size_function=3.0)


def _turns(line):
    d = np.diff(line, axis=0)
    return np.degrees(np.abs(np.arctan2(d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0],
                                        np.einsum("ij,ij->i", d[:-1], d[1:]))))


def test_contours_split_at_sharp_turns():
    y, x = np.mgrid[0:40, 0:40] + 0.5
    v = y - 2 * np.abs(x - 20.25)                   # a V: the contour turns by ~127 deg
    (whole,) = raster_contours(v, (0, 40, 0, 40), 10.0)
    assert _turns(whole).max() > 120
    parts = raster_contours(v, (0, 40, 0, 40), 10.0, max_turn=90)
    assert len(parts) == 2 and np.array_equal(parts[0][-1], parts[1][0])
    assert all(len(p) < 3 or _turns(p).max() <= 90 for p in parts)
    assert np.array_equal(np.vstack([parts[0], parts[1][1:]]), whole)
    assert len(raster_contours(v, (0, 40, 0, 40), 10.0, max_turn=150)) == 1
    # a closed contour with sharp corners (a square) is split at its corners
    sq = np.maximum(np.abs(x - 20), np.abs(y - 20))
    sides = raster_contours(sq, (0, 40, 0, 40), 10.0, max_turn=60)
    assert len(sides) == 4 and all(len(s) == 2 for s in sides)
    for bad in (0, 180, -5, np.nan):
        with pytest.raises(OptionError, match="max_turn"):
            raster_contours(v, (0, 40, 0, 40), 10.0, max_turn=bad)


@pytest.mark.slow
def test_interpolated_contour_constraints_need_split_sharp_turns():
    """interpolate_fc traces a constraint along a smooth curve and cuts its corners: at a
    hairpin of a simplified contour the two arms' sites conflict (the failure named
    here); split at the sharp turns (max_turn), the corners become exact end points."""
    k = channelised_field(SHAPE, seed=3)
    kw = dict(smooth=1.0, min_length=40)
    lines = raster_contours(np.log10(k), EXT, np.log10(THR), **kw)
    assert max(_turns(c).max() for c in lines if len(c) > 2) > 135

    def build(fc):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return pebigrid.pebi_grid_2d(30.0, boundary=BOX, face_constraints=fc,
                                         fc_factor=0.3, interpolate_fc=True)

    with pytest.raises(pebigrid.ConstraintConflictError, match="cannot be traced"):
        build(lines)
    split = raster_contours(np.log10(k), EXT, np.log10(THR), max_turn=90, **kw)
    assert len(split) > len(lines)
    assert all(len(c) < 3 or _turns(c).max() <= 90 for c in split)
    G = build(split)
    assert_valid_grid(G, domain_measure=1100 * 600)
    # faces lie on their contour; interpolation cuts smooth bends by design, so a few
    # per cent of the length may be traced by chords
    assert_face_conformity(G, split, boundary=BOX, min_fraction=0.9)


def test_example_1_6_3_property_adapted_grids(tmp_path):
    """examples/property_adapted_1_6_3.py at a small size: fewer cells than the pixels,
    the property's distribution kept (small Wasserstein distance), and the channel
    connectivity kept by the contour-conforming grid."""
    import importlib.util
    from pathlib import Path

    from scipy.ndimage import label

    path = Path(__file__).resolve().parents[1] / "examples" / "property_adapted_1_6_3.py"
    spec = importlib.util.spec_from_file_location("property_adapted_1_6_3", path)
    ex = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ex)
    model = ex.build((30, 80), seed=1)
    m = model["metrics"]
    k, thr = model["field"], model["threshold"]
    lab, n_raster = label(k > thr)
    spans = bool(np.intersect1d(lab[:, 0][lab[:, 0] > 0], lab[:, -1][lab[:, -1] > 0]).size)
    assert m["cartesian"]["cells"] == 2400 and m["cartesian"]["w1"] < 1e-12
    assert (m["cartesian"]["components"], m["cartesian"]["spans"]) == (n_raster, spans)
    for name in ("density", "contour"):
        G = model["grids"][name]
        assert_valid_grid(G, domain_measure=800 * 300)
        assert m[name]["cells"] < 0.9 * 2400, name
        assert np.isfinite(m[name]["w1"]) and m[name]["w1"] < 0.05, name
    assert (m["contour"]["components"], m["contour"]["spans"]) == (n_raster, spans)
    assert_face_conformity(model["grids"]["contour"], model["lines"],
                           boundary=[[0, 0], [800, 0], [800, 300], [0, 300]],
                           min_fraction=0.9)
    table = ex.report(model)
    assert "-40%" in table and "-24%" in table
    ex.save_picture(model, tmp_path / "p.png")
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
