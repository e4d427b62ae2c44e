"""Random fault and well networks (a sweep that found real bugs): every case gives a
valid, conforming grid or a clear ConstraintConflictError -- never an internal error."""

import warnings

import numpy as np
import pytest

import pebigrid
from pebigrid.errors import ConstraintConflictError
from pebigrid.testing import (assert_face_conformity, assert_face_conformity_3d,
                              assert_valid_grid)


def _network_2d(seed):
    """Up to 6 polylines of 2-4 segments turning by ~35 degrees, starting inside the
    unit square (they may leave it); a cell size and whether to interpolate."""
    rng = np.random.default_rng(seed)
    lines = []
    for _ in range(rng.integers(1, 7)):
        pts = [rng.random(2) * 0.9 + 0.05]
        ang = rng.random() * 2 * np.pi
        for _ in range(rng.integers(2, 5) - 1):
            ang += rng.normal() * 0.6
            step = rng.choice([0.1, 0.2, 0.4]) * np.array([np.cos(ang), np.sin(ang)])
            pts.append(pts[-1] + step)
        lines.append(np.array(pts))
    return lines, float(rng.choice([0.05, 0.08, 0.12])), bool(rng.random() < 0.3)


# 122: a polyline whose first vertices jumped in size (failed after 16 refinements);
# 270: a near-cocircular fault-site quadruple that broke clipped_pebi_2d in map coordinates
@pytest.mark.parametrize("seed", [122, 270, 3, 11, 17, 29, 44, 58])
@pytest.mark.parametrize("frame", ["unit", "map"])
def test_random_fault_networks_2d(seed, frame):
    lines, h, interp = _network_2d(seed)
    scale, shift = (1e3, 5e5) if frame == "map" else (1.0, 0.0)
    lines = [p * scale + shift for p in lines]
    box = np.array([[0, 0], [1, 0], [1, 1], [0, 1]]) * scale + shift
    build = pebigrid.pebi_grid_2d if seed % 2 == 0 else pebigrid.composite_pebi_grid_2d
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            G = build(h * scale, boundary=box, face_constraints=lines, interpolate_fc=interp)
    except ConstraintConflictError:
        assert seed not in (122, 270)
        return
    assert_valid_grid(G, domain_measure=scale * scale)
    if not interp:
        # (the faces trace the polylines with their sub-resolution gaps joined)
        assert_face_conformity(G, G.info.get("joined_face_constraints", lines), boundary=box)


def _network_3d(seed):
    rng = np.random.default_rng(seed)
    faults = []
    for _ in range(rng.integers(0, 3)):
        c = rng.random(3) * 0.6 + 0.2
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        e1 = np.cross(n, [0, 0, 1.0])
        e1 = e1 / np.linalg.norm(e1) if np.linalg.norm(e1) > 1e-3 else np.array([1.0, 0, 0])
        e2 = np.cross(n, e1)
        r = rng.choice([0.2, 0.3, 2.0])
        faults.append(np.array([c + r * (a * e1 + b * e2)
                                for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]))
    wells = [np.array([rng.random(3) * 0.8 + 0.1, rng.random(3) * 0.8 + 0.1])
             for _ in range(rng.integers(0, 3))]
    if not faults and not wells:
        wells = [np.array([[0.2, 0.5, 0.5], [0.8, 0.5, 0.5]])]
    return faults, wells, float(rng.choice([0.08, 0.1, 0.125]))


# 9, 25, 58: the clipping kernel's vertices of a near-degenerate fault face sat 4e-9 off
# the plane (the builder falls back to mirrored_pebi_3d there)
@pytest.mark.parametrize("seed", [9, 25, 58, 2, 3, 6, 12, 21])
def test_random_faults_and_wells_3d(seed):
    faults, wells, h = _network_3d(seed)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            G = pebigrid.composite_pebi_grid_3d(h, (1, 1, 1), face_constraints=faults,
                                                cell_constraints=wells)
    except ConstraintConflictError:
        assert seed not in (9, 58)
        return
    assert_valid_grid(G, domain_measure=1.0)
    assert G.info["builder"] in ("clipped_pebi_3d", "mirrored_pebi_3d")
    # every labelled face on its fault polygon, the fault covered, except where the
    # builder reports (and warns) that a fault's faces run past its outline: seed 25's
    # rim runs 0.003 (0.026 h) from the box face x = 0, too close for its tip sites
    reach = np.nan_to_num(G.info.get("fault_overreach", [0.0]))
    assert (reach.max() > 0) == (seed == 25) and reach.max() < 0.05 * h
    assert any("past its outline" in str(w.message) for w in caught) == (seed == 25)
    assert_face_conformity_3d(G, faults, box=((0, 0, 0), (1, 1, 1)),
                              tol=max(1e-7, 1.01 * reach.max() / np.sqrt(3)),
                              min_fraction=1 - 1e-7)


# Seeds of the 3D sweep whose faults' faces ran past their outlines (0.3-0.5 h, returned
# silently): a rim's tip site did not fit and was dropped.  The builder measures that
# and halves the fault triangles; 11, 27 and 34 then conform exactly, 35 to within a
# reported 0.08 h beside a box face.
@pytest.mark.parametrize("seed", [11, 27, 34, 35])
def test_faults_running_past_their_outline_are_refined_3d(seed):
    from pebigrid.testing import random_fault_network_3d

    faults, wells, h = random_fault_network_3d(seed)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        G = pebigrid.composite_pebi_grid_3d(h, (1, 1, 1), face_constraints=faults,
                                            cell_constraints=wells)
    assert_valid_grid(G, domain_measure=1.0)
    assert G.info["fault_refinements"] >= 1
    reach = max(G.info["fault_overreach"])
    warned = [w for w in caught if "past its outline" in str(w.message)]
    assert (reach > 0) == (seed == 35) == bool(warned)
    assert reach < 0.1 * h
    assert_face_conformity_3d(G, faults, box=((0, 0, 0), (1, 1, 1)),
                              tol=max(1e-9, 1.01 * reach / np.sqrt(3)),
                              min_fraction=1 - 1e-9)


# The seeds of the benchmark sweep (benchmarks/bench_random_networks.py) that ran out of
# time (> 60 s) or memory (> 4 GB) before traces running 1e-4-1e-2 beside another were
# merged, stubs poking into the domain cut back, and gap joins kept off the outline:
# each now builds in seconds.
SWEEP_SEEDS = [2, 13, 18, 22, 58, 61, 64, 72, 73, 75, 87, 99]


@pytest.mark.parametrize("seed", SWEEP_SEEDS)
def test_sweep_regressions_2d(seed):
    from pebigrid.testing import random_fault_network_2d

    net = random_fault_network_2d(seed)
    h, box, lines, wells = net.scaled()
    build = pebigrid.pebi_grid_2d if seed % 2 == 0 else pebigrid.composite_pebi_grid_2d
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        G = build(h, boundary=box, face_constraints=lines, cell_constraints=wells)
    assert_valid_grid(G, domain_measure=float(np.ptp(box[:, 0]) ** 2))
    assert_face_conformity(G, G.info.get("joined_face_constraints", lines), boundary=box)
    assert all(len(c) for c in G.info.get("well_cells", [])), "a well without cells"
    # graded, not blown up: the timeouts had ~90 times the lattice's 1/h^2 cells (98 636
    # at h = 0.03, seed 13); refinement at the junctions of up to 12 lines stays < 30
    assert G.num_cells < 30 * (np.ptp(box[:, 0]) / h) ** 2


# A seeded sweep of small networks (issue 15: "a few hundred cases, seeded, fast"):
# 1-5 lines with every kind of trouble the generator makes, both builders, unit and map
# coordinates.  Each is valid and conforming with every well in a cell, or a
# ConstraintConflictError that names constraints; never anything else.
@pytest.mark.slow
@pytest.mark.parametrize("seed", range(1000, 1200))
def test_sweep_small_networks_2d(seed):
    from pebigrid.testing import random_fault_network_2d

    net = random_fault_network_2d(seed, max_lines=5)
    h, box, lines, wells = net.scaled()
    build = pebigrid.pebi_grid_2d if seed % 2 == 0 else pebigrid.composite_pebi_grid_2d
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            G = build(max(h, 0.05 * np.ptp(box[:, 0])), boundary=box, face_constraints=lines,
                      cell_constraints=wells)
    except ConstraintConflictError as err:
        assert "face constraints [" in str(err), err
        return
    assert_valid_grid(G, domain_measure=float(np.ptp(box[:, 0]) ** 2))
    assert_face_conformity(G, G.info.get("joined_face_constraints", lines), boundary=box)
    assert all(len(c) for c in G.info.get("well_cells", [])), "a well without cells"


# Map coordinates (issue 15): the same network scaled by 1e3-1e4 and shifted by 5e5-6e6
# gives the same grid, cell for cell (matched by site).  Each seed had a tie broken by
# round-off before: 1 a line search at the energy's rounding, 5 parallel copies of equal
# length and a source at exactly the requested size, 14 two size cones equal at a site,
# 151 a first vertex a half-cell short of a stop and an end on the outline; 3 and 16
# (composite) evaluation points a hair apart and arms at equal angles.
@pytest.mark.parametrize("builder, seed", [("pebi", 1), ("pebi", 5), ("pebi", 14),
                                           ("pebi", 151), ("composite", 3),
                                           ("composite", 16)])
def test_map_coordinates_give_the_same_grid(builder, seed):
    from scipy.spatial import cKDTree

    from pebigrid.testing import random_fault_network_2d

    build = pebigrid.pebi_grid_2d if builder == "pebi" else pebigrid.composite_pebi_grid_2d
    h, box, lines, wells = random_fault_network_2d(seed, max_lines=5).scaled("unit")
    h = max(h, 0.05)
    scale, shift = (1e3, np.array([5e5, 6.2e6])) if seed % 2 else (1e4, np.array([1e6, 1e6]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        G0 = build(h, boundary=box, face_constraints=lines, cell_constraints=wells)
        G1 = build(h * scale, boundary=box * scale + shift,
                   face_constraints=[p * scale + shift for p in lines],
                   cell_constraints=[w * scale + shift for w in wells])
    assert G0.num_cells == G1.num_cells
    s1 = (G1.sites - shift) / scale
    d, j = cKDTree(s1).query(G0.sites)
    assert d.max() < 1e-8, d.max()
    assert np.unique(j).size == len(j)
    # the same cells: their volumes agree through the site matching
    assert np.unique(G0.site_index).size == G0.num_cells  # (no cell split in pieces)
    cell_of_site_1 = np.empty(len(G1.sites), np.int64)
    cell_of_site_1[G1.site_index] = np.arange(G1.num_cells)
    partner = cell_of_site_1[j[G0.site_index]]
    np.testing.assert_allclose(G1.geometry.cell_volumes[partner] / scale ** 2,
                               G0.geometry.cell_volumes, rtol=1e-6, atol=1e-12)


# Map coordinates in 3D (issue 15): each of these differed before -- 11, 31 and 48 laid
# the fault's lattice in a mirrored frame (the SVD's sign of the plane normal).  (21, 54
# and 65 still differ: Qhull triangulates a cocircular hexagon rim by round-off.)
@pytest.mark.parametrize("seed", [11, 31, 48])
def test_map_coordinates_give_the_same_grid_3d(seed):
    from scipy.spatial import cKDTree

    from pebigrid.testing import random_fault_network_3d

    faults, wells, h = random_fault_network_3d(seed)
    scale, shift = ((1e3, np.array([5e5, 6.2e6, -3e3])) if seed % 2
                    else (1e4, np.array([1e6, 1e6, 0.0])))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        G0 = pebigrid.composite_pebi_grid_3d(h, (1, 1, 1), face_constraints=faults,
                                             cell_constraints=wells)
        G1 = pebigrid.composite_pebi_grid_3d(
            h * scale, (scale,) * 3, origin=shift,
            face_constraints=[p * scale + shift for p in faults],
            cell_constraints=[w * scale + shift for w in wells])
    assert G0.num_cells == G1.num_cells
    s1 = (G1.sites - shift) / scale
    assert cKDTree(s1).query(G0.sites)[0].max() < 1e-9
    np.testing.assert_array_equal(np.sort(G0.face_constraint), np.sort(G1.face_constraint))

