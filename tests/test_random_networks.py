"""Random fault and well networks (a sweep that found real bugs): every case gives a
valid, conforming grid or a clear ConstraintConflictError -- never an internal error."""

import warnings

import numpy as np
import pytest

import pebigrid
from pebigrid.errors import ConstraintConflictError
from pebigrid.testing import assert_face_conformity, assert_valid_grid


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
        G = pebigrid.composite_pebi_grid_3d(h, (1, 1, 1), face_constraints=faults,
                                            cell_constraints=wells)
    except ConstraintConflictError:
        assert seed not in (9, 58)
        return
    assert_valid_grid(G, domain_measure=1.0)
    assert G.info["builder"] in ("clipped_pebi_3d", "mirrored_pebi_3d")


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
