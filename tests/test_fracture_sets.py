"""Stochastic fracture networks (pebigrid.geometry.fracture_sets): densities reached,
distributions honoured, truncation to the domain, the same seed the same network."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

import pebigrid
from pebigrid.geometry.fracture_sets import (FractureSet, fracture_network_2d,
                                             fracture_network_3d)

SETS_2D = [FractureSet(0.05, (30.0, 10.0), ("power_law", 2.5, 2.0, 40.0), "NE"),
           FractureSet(0.03, (120.0, 5.0), ("lognormal", np.log(8.0), 0.4), "NW")]


def _lengths(lines):
    return np.array([np.linalg.norm(l[1] - l[0]) for l in lines])


def test_p21_is_reached_inside_a_non_convex_domain():
    ell = [[0, 0], [200, 0], [200, 60], [80, 60], [80, 150], [0, 150]]
    area = shapely.Polygon(ell).area
    lines = fracture_network_2d(None, SETS_2D, boundary=ell, seed=4)
    p21 = _lengths(lines).sum() / area
    assert 0.08 <= p21 < 0.08 + 2 * 40.0 / area  # each set overshoots by one trace at most
    poly = shapely.Polygon(ell).buffer(1e-9)
    assert all(poly.contains(shapely.LineString(l)) for l in lines)


def test_same_seed_same_network_other_seed_another():
    a = fracture_network_2d((100.0, 80.0), SETS_2D, seed=7)
    b = fracture_network_2d((100.0, 80.0), SETS_2D, seed=7)
    c = fracture_network_2d((100.0, 80.0), SETS_2D, seed=8)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
    assert len(a) != len(c) or not all(np.array_equal(x, y) for x, y in zip(a, c))


def test_orientations_and_sizes_follow_their_laws():
    one = [FractureSet(0.2, (30.0, 50.0), ("power_law", 2.0, 1.0, 5.0))]
    lines = fracture_network_2d((400.0, 400.0), one, seed=2)
    d = np.array([l[1] - l[0] for l in lines])
    ang = np.arctan2(d[:, 1], d[:, 0])
    mean = 0.5 * np.angle(np.exp(2j * ang).mean())  # the axial mean direction
    assert abs(np.degrees(mean) - 30.0) < 2.0
    length = _lengths(lines)
    assert length.max() <= 5.0 + 1e-9
    whole = length[length > 1.0 - 1e-9]  # truncated traces may be shorter than l_min
    assert len(whole) > 0.9 * len(length)
    # a power law of exponent 2 on [1, 5]: median 1 / (1 - 0.5 (1 - 1/5)) = 1.667
    assert abs(np.median(whole) - 1.667) < 0.1


def test_3d_discs_reach_p32_are_planar_inside_the_box_and_follow_fisher():
    box = np.array([20.0, 20.0, 10.0])
    sets = [FractureSet(0.4, (90.0, 60.0, 40.0), ("constant", 4.0))]
    polys = fracture_network_3d(box, sets, seed=5)
    area = 0.0
    poles = []
    for p in polys:
        assert np.all(p >= -1e-12) and np.all(p <= box + 1e-12)
        n = np.cross(p[1] - p[0], p[2] - p[0])
        n /= np.linalg.norm(n)
        assert np.abs((p - p[0]) @ n).max() < 1e-9  # planar
        area += 0.5 * np.linalg.norm(np.cross(p - p[0], np.roll(p, -1, axis=0) - p[0])
                                     .sum(axis=0))
        poles.append(n if n[2] >= 0 else -n)
    p32 = area / np.prod(box)
    assert 0.4 <= p32 < 0.4 + 4.0 ** 2 / np.prod(box)
    mean = np.mean(poles, axis=0)
    mean /= np.linalg.norm(mean)
    # dip direction 90 (east), dip 60: pole (sin 60, 0, cos 60)
    assert np.degrees(np.arccos(mean @ [np.sin(np.pi / 3), 0.0, 0.5])) < 5.0


def test_a_realisation_is_a_grid_input():
    lines = fracture_network_2d((100.0, 60.0), [FractureSet(0.03, (20.0, 4.0),
                                                             ("constant", 25.0))], seed=1)
    G = pebigrid.pebi_grid_2d(5.0, (100.0, 60.0), face_constraints=lines)
    traced = set(np.unique(G.face_constraint[G.face_constraint >= 0]).tolist())
    # a trace the truncation left far below the cell size (a corner clipped) is trimmed
    # by the builder, and said so
    trimmed = {g["constraint"] for g in G.info["joined_gaps"] if g["action"] == "trimmed"
               and g["gap"] < 0.1 * 5.0}
    assert traced | trimmed == set(range(len(lines)))


@pytest.mark.parametrize("bad, match", [
    (dict(density=0.0, orientation=(0.0, 1.0), size=("constant", 1.0)), "density"),
    (dict(density=1.0, orientation=(0.0, 1.0), size=("power_law", 0.5, 1.0, 2.0)), "size"),
    (dict(density=1.0, orientation=(0.0, 1.0), size=("gamma", 1.0)), "size"),
])
def test_bad_sets_are_refused(bad, match):
    with pytest.raises(pebigrid.OptionError, match=match):
        FractureSet(**bad)


def test_wrong_orientation_arity_is_refused():
    with pytest.raises(pebigrid.OptionError, match="orientation"):
        fracture_network_2d((10.0, 10.0), [FractureSet(0.1, (0.0, 1.0, 2.0),
                                                       ("constant", 1.0))])
    with pytest.raises(pebigrid.OptionError, match="orientation"):
        fracture_network_3d((10.0, 10.0, 10.0), [FractureSet(0.1, (0.0, 1.0),
                                                             ("constant", 1.0))])


def test_an_unreachable_density_is_refused_quickly():
    # traces of 1e-3 m cannot make P21 = 1e3 in a 100 m box within the draw budget
    with pytest.raises(pebigrid.OptionError, match="lower the density or raise the sizes"):
        fracture_network_2d((100.0, 100.0), [FractureSet(1e3, (0.0, 1.0),
                                                         ("constant", 1e-3))])
    with pytest.raises(pebigrid.OptionError, match="lower the density"):
        fracture_network_3d((10.0, 10.0, 10.0), [FractureSet(1e3, (0.0, 10.0, 1.0),
                                                             ("constant", 1e-2))])
