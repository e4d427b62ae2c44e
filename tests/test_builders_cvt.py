"""``optimize="cvt"`` on the conforming builders: background sites on their centroids,
constraints still exact."""

from __future__ import annotations

import dataclasses
import functools
import warnings

import numpy as np
import pytest
import shapely

import pebigrid
from pebigrid.testing import assert_face_conformity, assert_valid_grid, well_cell_offsets

FAULTS = [np.array([[0.2, 0.2], [0.7, 0.05]]), np.array([[0.2, 0.05], [0.7, 0.2]]),
          np.array([[0.1, 0.4], [0.6, 0.6]]), np.array([[0.1, 0.7], [0.45, 0.7], [0.55, 0.3]])]
WELLS = [np.array([[0.1, 0.6], [0.2, 0.6], [0.3, 0.5], [0.4, 0.3]]), np.array([[0.8, 0.8]])]
BUILDERS = {"composite": pebigrid.composite_pebi_grid_2d, "pebi": pebigrid.pebi_grid_2d}
UNIT = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)


@functools.cache
def grid(builder, optimize, wells=False, max_iter=50):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return BUILDERS[builder](0.05, (1, 1), face_constraints=FAULTS,
                                 cell_constraints=WELLS if wells else (),
                                 optimize=optimize,
                                 optimize_options=dict(max_iter=max_iter) if optimize else None)


def _free_offsets(G):
    """|centroid - site| over the cell size, for background cells away from the boundary."""
    nfix = G.info["num_face_sites"] + G.info["num_cell_sites"] + \
        G.info["num_protection_sites"]
    bg = G.site_index >= nfix
    interior = np.ones(G.num_cells, bool)
    nb = G.neighbors[(G.neighbors < 0).any(axis=1)]
    interior[nb[nb >= 0]] = False
    sel = bg & interior
    d = np.linalg.norm(G.geometry.cell_centroids[sel] - G.sites[sel], axis=1)
    return d / np.sqrt(G.geometry.cell_volumes[sel])


@pytest.mark.parametrize("builder", BUILDERS)
def test_cvt_keeps_conformity_and_validity(builder):
    G = grid(builder, "cvt", wells=True)
    assert_valid_grid(G, domain_measure=1.0)
    assert_face_conformity(G, FAULTS, boundary=UNIT)
    off = well_cell_offsets(G, WELLS)
    assert off is not None
    cvt = G.info["cvt"]
    assert cvt["iterations"] >= 1
    e = np.asarray(cvt["energies"])
    assert np.all(np.diff(e) <= 1e-12 * abs(e[0])), "energy must not increase"


@pytest.mark.parametrize("builder", BUILDERS)
def test_cvt_puts_background_sites_on_their_centroids(builder):
    before = _free_offsets(grid(builder, None))
    after = _free_offsets(grid(builder, "cvt"))
    print(f"\n[{builder}] background centroid offset / cell size: mean {before.mean():.3g}"
          f" -> {after.mean():.3g}, max {before.max():.3g} -> {after.max():.3g}")
    # the background is already centroidal near the constraints (a few density-weighted
    # steps there); the full optimisation goes on from it.  Mass centroids of the size
    # field's density h^-4, not the geometric ones, so graded cells keep an offset of a
    # few percent of their size
    assert after.mean() < before.mean()
    assert after.mean() < 0.03


@pytest.mark.parametrize("builder", BUILDERS)
def test_cvt_reports_and_is_deterministic(builder):
    a = grid(builder, "cvt")
    b = grid.__wrapped__(builder, "cvt")
    assert a.sites.tobytes() == b.sites.tobytes()
    assert np.array_equal(a.face_nodes.indices, b.face_nodes.indices)
    assert "cvt" not in grid(builder, None).info


def test_cvt_callback_and_options():
    seen = []

    def cb(it, energy, gnorm):
        seen.append((it, energy, gnorm))
        return it >= 4  # stop early

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        G = pebigrid.composite_pebi_grid_2d(0.05, (1, 1), face_constraints=FAULTS,
                                            optimize="cvt",
                                            optimize_options=dict(callback=cb))
    assert 1 <= len(seen) <= 6 and G.info["cvt"]["iterations"] <= 5


@pytest.mark.parametrize("builder", BUILDERS)
def test_bad_optimize_value(builder):
    with pytest.raises(pebigrid.OptionError, match="optimize"):
        BUILDERS[builder](0.1, (1, 1), face_constraints=FAULTS[:1], optimize="lloyd-ish")


def test_branets_workflow_of_example_1_6_1():
    """The chapter's workflow: fault sites fixed, random background sites inside the
    polygon with conflicts removed, then 10 CVT iterations (timed in
    benchmarks/bench_cvt.py: well under a second, against ~90 s in the chapter)."""
    br = pebigrid.load_example("branets")
    h = float(np.abs(br["boundary"]).max() / 50)
    F = pebigrid.surface_sites_2d(br["faults"], h, interpolate_fc=True,
                                  boundary=br["boundary"])
    lo, hi = br["boundary"].min(axis=0), br["boundary"].max(axis=0)
    pts = lo + (hi - lo) * np.random.default_rng(0).random((3000, 2))
    pts = pts[shapely.contains_xy(shapely.Polygon(br["boundary"]), pts[:, 0], pts[:, 1])]
    bg = pebigrid.remove_conflict_points(pts, F.vertices, F.radii)
    G = pebigrid.cpg_2d(bg, br["boundary"], fixed_points=F.sites,
                        forbidden_circles=(F.vertices, F.radii), max_iter=10)
    cvt = G.info["cvt"]
    assert cvt["iterations"] == 10
    assert np.all(np.diff(cvt["energies"]) <= 0)
    assert_valid_grid(G)
    # label the faces of every 1D cell and check coverage of every fault
    cell = np.full(G.site_index.max() + 1, -1)
    cell[G.site_index] = np.arange(G.num_cells)
    key = {tuple(sorted(nb)): f for f, nb in enumerate(G.neighbors.tolist()) if min(nb) >= 0}
    label = np.full(G.num_faces, -1)
    for (a, b), c in zip(F.pairs, F.segment_constraint):
        label[key[tuple(sorted((int(cell[a]), int(cell[b]))))]] = c
    L = dataclasses.replace(G, face_constraint=label)
    # the traced 1D cells of each fault, chained (interpolate_fc cuts corners by design)
    traced = [np.vstack([s[:, 0], s[-1:, 1]]) for s in F.traced]
    for s in F.traced:
        assert np.array_equal(s[1:, 0], s[:-1, 1]), "traced cells form one chain"
    assert_face_conformity(L, traced, boundary=br["boundary"])
