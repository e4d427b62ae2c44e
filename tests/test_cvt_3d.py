"""Centroidal 3D PEBI grids: the CVT energy, its gradient, L-BFGS and Lloyd (cpg_3d)."""

from __future__ import annotations

import numpy as np
import pytest

import pebigrid
from scipy.spatial.transform import Rotation

from pebigrid import InvalidGeometryError, cpg_3d, cvt_energy_3d
from pebigrid.errors import OptionError
from pebigrid.checks.metrics import quality
from pebigrid.testing import assert_valid_grid

CUBE = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
TET = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) \
    @ Rotation.from_euler("xyz", [0.2, -0.4, 0.9]).as_matrix().T


def lattice(m):
    g = (np.arange(m) + 0.5) / m
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)


def monotone(e):
    return all(b <= a for a, b in zip(e, e[1:]))


# ------------------------------------------------------------------ the energy
def test_energy_of_a_lattice_is_exact():
    # a cube of side h has ∫ |x - c|^2 = h^5 / 4, and the centroid on its site
    for m in (1, 3):
        E, g, _ = cvt_energy_3d(lattice(m), CUBE)
        assert E == pytest.approx(m**3 * (1 / m) ** 5 / 4, rel=1e-13)
        assert np.abs(g).max() < 1e-14


def test_energy_with_a_linear_density_is_exact():
    # ∫ (1 + x) |x - c|^2 over the unit cube about its centre = 1/4 + 1/8
    E, g, _ = cvt_energy_3d([[0.5, 0.5, 0.5]], CUBE, density=lambda p: 1.0 + p[:, 0])
    assert E == pytest.approx(0.375, rel=1e-13)
    # the gradient 2 m (s - c) = -2 ∫ rho (x - s) = -2 (1/3 - 1/4) along x
    assert g[0] == pytest.approx([-1 / 6, 0, 0], abs=1e-13)


def test_energy_info_gives_the_cells_moments():
    s = np.random.default_rng(4).random((12, 3)) * 0.8 + 0.1
    E, g, info = cvt_energy_3d(s, CUBE)
    assert info["volume"].sum() == pytest.approx(1.0, rel=1e-12)
    assert np.array_equal(info["mass"], info["volume"])          # uniform density
    assert np.allclose(g, 2 * info["mass"][:, None] * (s - info["centroids"]), atol=1e-14)
    assert info["cell_energy"].sum() == pytest.approx(E, rel=1e-13)
    G = pebigrid.mirrored_pebi_3d(s, CUBE)
    assert np.allclose(np.sort(G.geometry.cell_volumes), np.sort(info["volume"]))


@pytest.mark.parametrize("boundary", ["cube", "tet"])
def test_gradient_matches_finite_differences(boundary):
    rng = np.random.default_rng(0)
    poly = CUBE if boundary == "cube" else TET
    if boundary == "cube":
        s = rng.random((40, 3)) * 0.9 + 0.05
    else:
        s = rng.dirichlet(np.ones(4), 40) @ TET
    E, g, _ = cvt_energy_3d(s, poly)
    h = 1e-6
    worst = 0.0
    for i in (0, 7, 23):
        for k in range(3):
            sp, sm = s.copy(), s.copy()
            sp[i, k] += h
            sm[i, k] -= h
            fd = (cvt_energy_3d(sp, poly)[0] - cvt_energy_3d(sm, poly)[0]) / (2 * h)
            worst = max(worst, abs(fd - g[i, k]))
    assert worst < 1e-6 * np.abs(g).max()


# ------------------------------------------------------------------ cpg_3d
def test_lbfgs_converges_monotonically_to_a_valid_centroidal_grid():
    rng = np.random.default_rng(1)
    G = cpg_3d(rng.random((120, 3)), CUBE, max_iter=200, tol=1e-5)
    c = G.info["cvt"]
    assert c["converged"] and c["stop_reason"] == "converged"
    assert monotone(c["energies"])
    assert c["free_mean_offset"] <= 1e-5 and c["free_max_offset"] < 1e-3
    assert c["gradient_norms"][-1] < 1e-3 * c["gradient_norms"][0]
    assert len(c["energies"]) == len(c["gradient_norms"]) == c["iterations"] + 1
    assert c["evaluations"] == c["evaluation_counts"][-1] >= c["iterations"]
    assert c["fixed_mean_offset"] is None and c["num_free"] == 120
    assert_valid_grid(G, domain_measure=1.0)
    q = quality(G, domain_measure=1.0)
    assert q.tpfa_centroid_error < 1e-3  # centroids are (nearly) the sites


def test_lbfgs_beats_lloyd():
    rng = np.random.default_rng(2)
    s = rng.random((100, 3))
    lloyd = cpg_3d(s, CUBE, method="lloyd", max_iter=40, tol=0)
    e_lloyd = lloyd.info["cvt"]["energies"]
    assert monotone(e_lloyd) and lloyd.info["cvt"]["iterations"] == 40
    lb = cpg_3d(s, CUBE, max_iter=40, tol=0)
    c = lb.info["cvt"]
    assert monotone(c["energies"])
    reached = next(k for k, e in enumerate(c["energies"]) if e <= e_lloyd[-1])
    assert c["evaluation_counts"][reached] < 0.6 * lloyd.info["cvt"]["evaluations"]
    assert_valid_grid(lloyd, domain_measure=1.0)


def test_fixed_points_stay_put():
    rng = np.random.default_rng(3)
    fixed = np.array([[0.5, 0.5, 0.3], [0.5, 0.5, 0.7], [0.21, 0.77, 0.5]])
    free = rng.random((60, 3))
    G = cpg_3d(free, CUBE, fixed_points=fixed, max_iter=60, tol=1e-6)
    c = G.info["cvt"]
    assert np.array_equal(G.sites[:3], fixed)
    assert c["num_fixed"] == 3 and c["num_free"] == 60
    assert c["fixed_mean_offset"] is not None and c["fixed_max_offset"] >= c["fixed_mean_offset"]
    assert monotone(c["energies"])
    assert_valid_grid(G, domain_measure=1.0)


def test_non_axis_aligned_domain_and_density():
    from pebigrid.geometry.polyhedra import as_convex_polyhedron

    rng = np.random.default_rng(4)
    s = rng.dirichlet(np.ones(4), 80) @ TET
    vol = as_convex_polyhedron(TET).volume
    G = cpg_3d(s, TET, max_iter=40, tol=1e-5)
    assert monotone(G.info["cvt"]["energies"])
    assert_valid_grid(G, domain_measure=vol)
    # graded: a density growing along x gives smaller cells there
    x0 = TET[:, 0].min()
    D = cpg_3d(s, TET, max_iter=40, tol=1e-5, density=lambda p: np.exp(6 * (p[:, 0] - x0)))
    assert monotone(D.info["cvt"]["energies"])
    assert_valid_grid(D, domain_measure=vol)
    v, x = D.geometry.cell_volumes, D.sites[:, 0]
    assert np.corrcoef(x, np.log(v))[0, 1] < -0.5


def test_callback_progress_and_stop():
    calls = []

    def cb(it, energy, gnorm):
        calls.append((it, energy, gnorm))
        return it == 3

    G = cpg_3d(np.random.default_rng(5).random((40, 3)), CUBE, callback=cb)
    c = G.info["cvt"]
    assert c["stop_reason"] == "callback" and c["iterations"] == 3
    assert [k for k, _, _ in calls] == [1, 2, 3]
    assert [e for _, e, _ in calls] == c["energies"][1:]
    assert [g for _, _, g in calls] == c["gradient_norms"][1:]


def test_deterministic_bit_for_bit():
    s = np.random.default_rng(6).random((60, 3))
    a = cpg_3d(s, CUBE, max_iter=15, tol=0)
    b = cpg_3d(s.copy(), CUBE, max_iter=15, tol=0)
    assert np.array_equal(a.sites, b.sites) and np.array_equal(a.nodes, b.nodes)
    assert a.info["cvt"]["energies"] == b.info["cvt"]["energies"]


def test_map_coordinates():
    rng = np.random.default_rng(7)
    shift, scale = np.array([5e5, 6e6, 100.0]), 1e3
    s = rng.random((50, 3))
    G = cpg_3d(s * scale + shift, CUBE * scale + shift, max_iter=30, tol=1e-5)
    U = cpg_3d(s, CUBE, max_iter=30, tol=1e-5)
    assert monotone(G.info["cvt"]["energies"])
    assert G.info["cvt"]["iterations"] == U.info["cvt"]["iterations"]
    assert np.allclose((G.sites - shift) / scale, U.sites, atol=1e-8)
    assert_valid_grid(G, domain_measure=scale**3)


def test_zero_iterations_returns_the_grid_of_the_sites():
    s = np.random.default_rng(8).random((30, 3))
    G = cpg_3d(s, CUBE, max_iter=0)
    assert np.array_equal(G.sites, s) and G.info["cvt"]["iterations"] == 0


@pytest.mark.parametrize("kwargs, match", [
    (dict(density=lambda p: 1.0 - 2 * p[:, 0]), "finite and positive"),
    (dict(density=lambda p: np.full(len(p), np.nan)), "finite and positive"),
    (dict(density=3.0), "callable"),
    (dict(method="newton"), "method"),
    (dict(max_iter=-1), "max_iter"),
    (dict(tol=np.nan), "tol"),
    (dict(callback=1), "callback"),
])
def test_bad_input(kwargs, match):
    s = np.random.default_rng(9).random((10, 3)) * 0.8 + 0.1
    with pytest.raises(OptionError, match=match):
        cpg_3d(s, CUBE, **{"max_iter": 2, **kwargs})


def test_fixed_point_outside_is_a_geometry_error():
    s = np.random.default_rng(9).random((10, 3)) * 0.8 + 0.1
    with pytest.raises(InvalidGeometryError, match="fixed point"):
        cpg_3d(s, CUBE, max_iter=2, fixed_points=[[0.5, 0.5, 1.5]])


def test_bad_sites_and_domains():
    with pytest.raises(InvalidGeometryError, match="outside"):
        cpg_3d([[0.5, 0.5, 0.5], [2.0, 0.5, 0.5]], CUBE)
    with pytest.raises(InvalidGeometryError, match="coincide"):
        cpg_3d([[0.5, 0.5, 0.5], [0.5, 0.5, 0.5]], CUBE)
    with pytest.raises(InvalidGeometryError, match="convex"):
        cpg_3d([[0.2, 0.2, 0.2]], np.vstack([CUBE, [[0.5, 0.5, 0.5]]]))
