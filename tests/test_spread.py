"""Face-constraint sites moved off near-cocircular configurations (``spread``)."""

from __future__ import annotations

import functools
import warnings

import numpy as np
import pytest

import pebigrid
from pebigrid.sites.spread import dual_edge_lengths, on_common_circle


@functools.cache
def fracture_sites(spread):
    fr = pebigrid.load_example("fractures")
    return pebigrid.surface_sites_2d(fr["fractures"], 2.0, boundary=fr["boundary"],
                                     spread=spread)


def _near_cocircular(fs, cf=0.6, h0=2.0, short=0.02):
    """Voronoi edges of the face sites shorter than ``short`` of their length scale,
    exact degeneracies (one circle, or round-off) aside, between sites < 2 h0 apart."""
    X, sc = fs.sites, fs.site_circles
    local = np.where(sc >= 0, fs.radii[np.maximum(sc, 0)], np.inf).min(axis=1) / cf
    a, b, c, d, L = dual_edge_lengths(X)
    dab = np.linalg.norm(X[a] - X[b], axis=1)
    scale = np.maximum(np.minimum(local[a], local[b]), dab)
    r = L / scale
    return int(((r < short) & (r > 1e-6) & (dab <= 2 * h0) &
                ~on_common_circle(sc, a, b, c, d)).sum())


def test_spread_keeps_the_traced_constraints():
    a, b = fracture_sites(False), fracture_sites(True)
    assert np.array_equal(a.vertices, b.vertices)
    assert np.array_equal(a.segments, b.segments)
    assert np.array_equal(a.segment_constraint, b.segment_constraint)
    assert np.array_equal(a.site_circles, b.site_circles)
    changed = np.flatnonzero(a.radii != b.radii)
    assert changed.size > 0
    # only radii of 1D-cell vertices change (never node circles), by 8 to 25 percent
    # per round, in at most five rounds
    f = b.radii[changed] / a.radii[changed]
    assert np.all((f >= 0.75 ** 5 - 1e-12) & (f <= 1.25 ** 5 + 1e-12))
    deg = np.bincount(a.segments.ravel(), minlength=len(a.vertices))
    assert np.all(deg[changed] == 2)


def test_spread_sites_lie_on_their_circles_and_no_foreign_circle():
    fs = fracture_sites(True)
    X, V, R, sc = fs.sites, fs.vertices, fs.radii, fs.site_circles
    for col in range(sc.shape[1]):   # (a third circle: a site shared by a merged wedge)
        k = sc[:, col]
        ok = k >= 0
        if not ok.any():
            continue
        err = np.abs(np.linalg.norm(X[ok] - V[k[ok]], axis=1) - R[k[ok]]) / R[k[ok]]
        assert err.max() <= 1e-10
    # empty-circle property: a site strictly inside a circle must be one of its own
    d = np.linalg.norm(X[:, None, :] - V[None], axis=2)
    inside = d < R[None] * (1 - 1e-9)
    own = (sc[:, :, None] == np.arange(len(V))[None, None, :]).any(axis=1)
    assert not np.any(inside & ~own)


def test_spread_removes_most_near_cocircular_quadruples():
    before = _near_cocircular(fracture_sites(False))
    after = _near_cocircular(fracture_sites(True))
    print(f"\n[spread] near-cocircular face-site edges: {before} -> {after}")
    assert before > 20
    assert after <= 0.5 * before


@functools.cache
def _branets(builder):
    br = pebigrid.load_example("branets")
    h = float(np.abs(br["boundary"]).max() / 50)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return builder(h, boundary=br["boundary"], face_constraints=br["faults"],
                       interpolate_fc=True)


@pytest.mark.parametrize("builder", [pebigrid.composite_pebi_grid_2d,
                                     pebigrid.pebi_grid_2d], ids=["composite", "pebi"])
def test_branets_has_no_sliver_faces(builder):
    """Without spreading, Branets' curved faults give faces of 3e-5 of their cell's size
    (measured); with it, none below 3e-3."""
    q = pebigrid.quality(_branets(builder))
    print(f"\n[Branets {builder.__name__}] shortest face / cell size "
          f"{q.min_relative_face_area:.3g}, face ratio {q.face_area_ratio:.3g}")
    assert q.min_relative_face_area > 3e-3


def test_dual_edge_lengths_of_a_square_lattice_are_degenerate():
    x, y = np.meshgrid(np.arange(4.0), np.arange(4.0))
    a, b, c, d, L = dual_edge_lengths(np.column_stack([x.ravel(), y.ravel()]))
    # the diagonals of every square have zero-length Voronoi edges, the sides unit ones
    side = np.isclose(np.linalg.norm(np.column_stack([x.ravel(), y.ravel()])[a] -
                                     np.column_stack([x.ravel(), y.ravel()])[b], axis=1), 1)
    assert np.allclose(L[side], 1.0) and np.all(L[~side] <= 1e-12)
