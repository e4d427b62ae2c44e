"""Bad input gets a pebigrid error (a ValueError) naming the problem, at once: options that
are not numbers, seeds that are not seeds, per-constraint flags of the wrong length, and
corrupt files (issue 15)."""

from __future__ import annotations

import time

import numpy as np
import pytest

import pebigrid
from pebigrid.errors import OptionError, ReadError

FAULT = [[[0.2, 0.3], [0.7, 0.6]]]


@pytest.mark.parametrize("call, match", [
    (lambda: pebigrid.pebi_grid_2d("0.1", (1, 1)), "cell_size must be a number, got '0.1'"),
    (lambda: pebigrid.composite_pebi_grid_2d("0.1", (1, 1)), "cell_size must be a number"),
    (lambda: pebigrid.composite_pebi_grid_3d("0.1", (1, 1, 1)), "cell_size must be a number"),
    (lambda: pebigrid.pebi_grid_2d(True, (1, 1)), "cell_size must be a number"),
    (lambda: pebigrid.pebi_grid_2d(0.1, (1, 1), seed="x"), "seed must be None"),
    (lambda: pebigrid.pebi_grid_2d(0.1, (1, 1), seed=-3), "seed must be None"),
    (lambda: pebigrid.pebi_grid_2d(0.1, (1, 1), seed=1.5), "seed must be None"),
    (lambda: pebigrid.pebi_grid_2d(0.1, (1, 1), face_constraints=FAULT,
                                   interpolate_fc=[True, False]),
     r"interpolate_fc must be one bool or one per constraint \(1\)"),
    (lambda: pebigrid.pebi_grid_2d(0.1, (1, 1), face_constraints=FAULT,
                                   interpolate_fc="yes"), "interpolate_fc must be one bool"),
    (lambda: pebigrid.pebi_grid_2d(0.1, (1, 1), cell_constraints=[[[0.5, 0.5]]],
                                   interpolate_cc=[1, 1]), "interpolate_cc must be one bool"),
    (lambda: pebigrid.pebi_grid_2d(0.1, (1, 1), fc_factor="1"), "fc_factor"),
])
def test_bad_options_are_named_at_once(call, match):
    t0 = time.perf_counter()
    with pytest.raises(OptionError, match=match) as info:
        call()
    assert isinstance(info.value, ValueError)
    assert time.perf_counter() - t0 < 1.0


def test_seeds_that_are_seeds_give_the_same_grid():
    a = pebigrid.pebi_grid_2d(0.2, (1, 1), seed=np.int64(7))
    b = pebigrid.pebi_grid_2d(0.2, (1, 1), seed=7)
    assert np.array_equal(a.nodes, b.nodes)


# --------------------------------------------------------------------------- corrupt files
def _grid():
    return pebigrid.cartesian_grid_3d((2, 2, 2), (2.0, 2.0, 2.0))


def _npz_with(tmp_path, **changes):
    path = tmp_path / "g.npz"
    pebigrid.write(_grid(), path)
    data = dict(np.load(path, allow_pickle=False))
    data.update(changes)
    np.savez(path, **data)
    return path


def _quick_read_error(path, match):
    t0 = time.perf_counter()
    with pytest.raises(ReadError, match=match):
        pebigrid.read(path)
    assert time.perf_counter() - t0 < 1.0


def test_npz_with_nan_nodes(tmp_path):
    nodes = _grid().nodes.copy()
    nodes[3, 1] = np.nan
    _quick_read_error(_npz_with(tmp_path, nodes=nodes), "node 3 has a NaN")


def test_npz_of_a_future_version(tmp_path):
    path = _npz_with(tmp_path, pebigrid_npz_version=np.array(99, dtype=np.int64))
    _quick_read_error(path, "pebigrid_npz_version 99")


def test_npz_whose_header_claims_a_huge_shape(tmp_path):
    import zipfile

    path = tmp_path / "g.npz"
    pebigrid.write(_grid(), path)
    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    raw = members["nodes.npy"]
    n = _grid().num_nodes
    members["nodes.npy"] = raw.replace(f"({n}, 3)".encode(), b"(40000000000, 3)", 1)
    with zipfile.ZipFile(path, "w") as z:
        for name, blob in members.items():
            z.writestr(name, blob)
    _quick_read_error(path, "claims shape")


def test_mat_with_nan_coordinates(tmp_path):
    from scipy.io import loadmat, savemat

    path = tmp_path / "g.mat"
    pebigrid.write(_grid(), path, vertical="as-is")
    m = loadmat(path)
    m["G"][0, 0]["nodes"][0, 0]["coords"][2, 0] = np.nan
    savemat(path, {"G": m["G"]})
    _quick_read_error(path, "node 2 has a NaN")


def test_vtu_whose_tuple_counts_lie(tmp_path):
    path = tmp_path / "g.vtu"
    pebigrid.write(_grid(), path, compress=False)
    text = path.read_text()
    n = _grid().num_faces
    lie = text.replace(f'Name="face_constraint" NumberOfComponents="1" '
                       f'NumberOfTuples="{n}"',
                       f'Name="face_constraint" NumberOfComponents="1" '
                       f'NumberOfTuples="{n + 5}"', 1)
    assert lie != text
    path.write_text(lie)
    _quick_read_error(path, "declares .* tuples")


# --------------------------------------------------------------------------- work budget
@pytest.mark.parametrize("call, match", [
    (lambda: pebigrid.pebi_grid_2d(1e-9, (1, 1)), "cell_size 1e-09 .* about 1e\\+18 cells"),
    (lambda: pebigrid.composite_pebi_grid_2d(1e-5, (1, 1)), "about 1e\\+10 cells"),
    (lambda: pebigrid.pebi_grid_2d(0.1, (1, 1), face_constraints=FAULT, fc_factor=1e-8),
     "fc_factor 1e-08"),
    (lambda: pebigrid.composite_pebi_grid_3d(1e-4, (1, 1, 1)), "about 1e\\+12 cells"),
    (lambda: pebigrid.pebi_grid_2d(1.0, (1e6, 1e6), origin=(4e5, 6e6)), "max_cells"),
    (lambda: pebigrid.pebi_grid_2d(0.05, (1, 1), max_cells=10), "more than max_cells = 10"),
])
def test_builds_past_the_cell_budget_are_refused_before_allocating(call, match):
    t0 = time.perf_counter()
    with pytest.raises(OptionError, match=match):
        call()
    assert time.perf_counter() - t0 < 1.0


def test_the_budget_can_be_raised():
    g = pebigrid.pebi_grid_2d(0.25, (1, 1), max_cells=float("inf"))
    assert g.num_cells > 0
    with pytest.raises(OptionError, match="max_cells must be"):
        pebigrid.pebi_grid_2d(0.25, (1, 1), max_cells="many")


def test_case_file_cell_size_past_the_budget(tmp_path):
    from pebigrid.cli import main

    case = tmp_path / "c.toml"
    case.write_text('[domain]\nsize = [1.0, 1.0]\n[grid]\ncell_size = 1e-9\n')
    t0 = time.perf_counter()
    assert main(["build", str(case), "-o", str(tmp_path / "g.vtu"), "-q"]) != 0
    assert time.perf_counter() - t0 < 5.0


# --------------------------------------------------------------------------- no silent loss
BUILDERS = [pebigrid.pebi_grid_2d, pebigrid.composite_pebi_grid_2d]


@pytest.mark.parametrize("builder", BUILDERS)
@pytest.mark.parametrize("well", [[[0.5, 0.53]], [[0.5, 0.5]], [[0.3, 0.505]],
                                  [[0.25, 0.5], [0.7, 0.5]]])
def test_a_well_at_a_fault_keeps_its_cells_and_says_so(builder, well):
    """A well closer to a fault than the fault's circles (or along it) gets no sites of
    its own; the fault cells it lies in carry its label, with a warning."""
    with pytest.warns(UserWarning, match="too close to a face constraint"):
        g = builder(0.05, (1, 1), face_constraints=[[[0.2, 0.5], [0.8, 0.5]]],
                    cell_constraints=[well])
    cells = g.info["well_cells"][0]
    assert cells.size > 0 and np.all(g.cell_constraint[cells] == 0)
    assert g.info["wells_in_fault_cells"] == [0]
    if len(well) == 1:   # the cell holding the point: its site is the nearest
        d = np.linalg.norm(g.sites - well[0], axis=1)
        assert cells.tolist() == [int(np.argmin(d))]
    from pebigrid.testing import assert_valid_grid

    assert_valid_grid(g)


@pytest.mark.parametrize("builder", BUILDERS)
@pytest.mark.parametrize("shift", [0.0, 5e5])
def test_a_fault_ending_5e_9_from_the_boundary(builder, shift):
    """It used to stop on an internal topology error; now a valid grid."""
    from pebigrid.testing import assert_valid_grid

    g = builder(0.05, (1, 1), origin=(shift, shift),
                face_constraints=[[[5e-9 + shift, 0.3 + shift], [0.7 + shift, 0.6 + shift]]])
    assert_valid_grid(g, domain_measure=1.0)
    assert (g.face_constraint == 0).any()


# --------------------------------------------------------------------------- 3D messages
def test_a_two_vertex_fault_is_not_read_as_a_triangulated_surface():
    with pytest.raises(pebigrid.InvalidGeometryError, match="has 2 vertices"):
        pebigrid.composite_pebi_grid_3d(0.2, (1, 1, 1),
                                        face_constraints=[[[0.2, 0.2, 0.2], [0.8, 0.8, 0.8]]])


def test_fracture_grid_3d_advice_names_its_own_options():
    """The hierarchy's steps take gamma and h0; fracture_grid_3d takes gamma_factors and
    cell_size, and its messages say so."""
    # (a fracture 0.02 x 0.1 at cell size 0.1 used to be refused too; it now takes a
    # finer background and builds: this one is 0.002 x 0.01)
    surf = [[[0.1, 0.1, 0.5], [0.9, 0.1, 0.5], [0.9, 0.9, 0.5], [0.1, 0.9, 0.5]],
            [[0.5, 0.5, 0.495], [0.5, 0.502, 0.495], [0.5, 0.502, 0.505], [0.5, 0.5, 0.505]]]
    with pytest.raises(pebigrid.PebigridError, match="cell_size") as info:
        pebigrid.fracture_grid_3d(0.1, (1, 1, 1), face_constraints=surf)
    text = str(info.value)
    assert "fracture_grid_3d" in text
    if "gamma" in text:
        assert "gamma_factors" in text


def test_box_angle_message_does_not_contradict_itself():
    from pebigrid.sites.face_sites_3d import _sharp_box_message

    steep = _sharp_box_message(0, np.array([0.5, 0.5, 0.0]), np.array([0.0, 0.92, 0.38]),
                               np.zeros(3), np.ones(3))
    assert "68 degrees" in steep and "60 degrees and more" not in steep
    assert "edge of the box" in steep
    flat = _sharp_box_message(0, np.array([0.5, 0.5, 0.0]), np.array([0.0, 0.38, 0.92]),
                              np.zeros(3), np.ones(3))
    assert "23 degrees" in flat and "so sharp an angle" in flat


def test_conformity_check_takes_round_off_on_a_short_piece_as_covered():
    """A fault piece 2e-5 long inside the domain, its face 3e-11 short of the boundary
    (round-off of the clipping), is conforming; 1e-8 short it is not (the sweep's three
    'invalid' cases were the former)."""
    from dataclasses import replace

    from pebigrid.errors import InvalidGridError
    from pebigrid.testing import assert_face_conformity

    box = [[0, 0], [2, 0], [2, 1], [0, 1]]
    ny = 50000                            # rows 2e-5 high
    piece = [[[1.0, 1.0 - 2e-5], [1.0, 1.0 + 1e-5]]]
    base = pebigrid.cartesian_grid_2d((2, ny), (2.0, 1.0))
    fn = base.face_nodes.indices.reshape(-1, 2)
    xy = base.nodes[fn]
    top_face = int(np.flatnonzero(np.all(np.isclose(xy[:, :, 0], 1.0), axis=1) &
                                  np.isclose(xy[:, :, 1].max(axis=1), 1.0))[0])
    for gap, ok in ((3e-11, True), (1e-8, False)):
        nodes = base.nodes.copy()
        top = int(np.flatnonzero((nodes[:, 0] == 1.0) & (nodes[:, 1] == 1.0))[0])
        nodes[top, 1] -= gap
        label = np.full(base.num_faces, -1)
        label[top_face] = 0               # the interior face x = 1 of the top row
        g = replace(base, nodes=nodes, face_constraint=label)
        if ok:
            assert_face_conformity(g, piece, boundary=box)
        else:
            with pytest.raises(InvalidGridError, match="covered to a fraction"):
                assert_face_conformity(g, piece, boundary=box)
