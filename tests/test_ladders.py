"""Ladders of rung sites in narrow wedges (pebigrid.sites.ladders), on their own."""

import numpy as np
import pytest

from pebigrid.sites.ladders import LADDER_END_WIDTH, Arm, ladder


def _arm(direction, length=10.0, stops=()):
    u = np.array([np.cos(direction), np.sin(direction)])
    curve = np.array([[0.0, 0.0], length * u])
    return Arm(curve, np.array([0.0, length]), 0.4 * length, np.array(stops, float))


def _on_arm(arm, d):
    return arm.curve[0] + d * (arm.curve[1] - arm.curve[0]) / arm.cum[1]


@pytest.mark.parametrize("half", [np.radians(6.0), np.radians(10.0)])
def test_rung_sites_lie_on_both_arms_circles_and_the_wedge_widens_to_a_cell(half):
    A, B = _arm(half), _arm(-half)
    lad = ladder([0.0, 0.0], A, B, 0.5, 0.5, 0.4, lambda x: 0.6)
    assert lad is not None and len(lad.sites) >= 3
    P = lad.sites
    Va = np.array([_on_arm(A, d) for d in lad.dist_a])
    Vb = np.array([_on_arm(B, d) for d in lad.dist_b])
    # vertex k lies between rung sites k-1 and k: equidistant from both
    for V, r in ((Va, lad.radius_a), (Vb, lad.radius_b)):
        assert np.allclose(np.linalg.norm(V - P, axis=1), r, rtol=1e-12)
        assert np.allclose(np.linalg.norm(V[:-1] - P[1:], axis=1), r[:-1], rtol=1e-9)
    # a straight symmetric wedge: the rungs on its bisector, the arms' vertices in step
    assert np.abs(P[:, 1]).max() < 1e-12
    assert np.allclose(lad.dist_a, lad.dist_b, rtol=1e-12)
    assert np.all(np.diff(P[:, 0]) > 0) and np.all(np.diff(lad.dist_a) > 0)
    # every rung site between its two faces; the last rung's face narrower than the end
    faces = lad.dist_a * np.cos(half)
    assert np.all(P[1:, 0] > faces[:-1]) and np.all(P[:, 0] < faces)
    assert 2 * faces[-2] * np.tan(half) < LADDER_END_WIDTH * 0.6


def test_a_rung_line_passes_through_a_mandatory_vertex():
    half = np.radians(8.0)
    A, B = _arm(half, stops=[2.0]), _arm(-half)
    lad = ladder([0.0, 0.0], A, B, 0.5, 0.5, 0.4, lambda x: 0.6)
    assert lad is not None
    assert 2.0 in lad.dist_a.tolist()            # exactly, so the corner is a 1D vertex
    P = lad.sites
    Va = np.array([_on_arm(A, d) for d in lad.dist_a])
    assert np.allclose(np.linalg.norm(Va - P, axis=1), lad.radius_a, rtol=1e-12)
    assert np.allclose(np.linalg.norm(Va[:-1] - P[1:], axis=1), lad.radius_a[:-1], rtol=1e-9)


def test_a_wedge_already_a_cell_wide_gets_no_ladder():
    A, B = _arm(np.radians(20.0)), _arm(-np.radians(20.0))
    assert ladder([0.0, 0.0], A, B, 2.0, 2.0, 1.6, lambda x: 0.5) is None
