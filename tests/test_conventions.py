"""The public API follows docs/conventions.md: the signatures use the agreed names, the
retired names are gone from them, and calls with a retired name still work and warn."""

from __future__ import annotations

import inspect
import warnings

import numpy as np
import pytest

import pebigrid
import pebigrid.testing as T
from pebigrid.checks import conformity, metrics

#: names docs/conventions.md retires (old name -> the name that replaced it)
RETIRED = {
    "G": "grid", "g": "grid", "ds": "cell_size", "grading": "gradation",
    "cc_size_function": "cc_rho", "fc_offset": "offset_factor", "lines": "face_constraints",
    "paths": "cell_constraints", "interpolate": "interpolate_fc / interpolate_cc",
    "domain": "bbox", "size": "domain_size",
}
#: roles a Grid argument may have besides "the grid" (docs/conventions.md)
GRID_ROLES = {"grid", "grid_2d", "tri_grid", "areal"}


def _public_functions():
    mods = [pebigrid, T, metrics, conformity]
    seen = {}
    for mod in mods:
        for name in getattr(mod, "__all__", []):
            obj = getattr(mod, name)
            if callable(obj) and not isinstance(obj, type) and id(obj) not in seen:
                seen[id(obj)] = (f"{mod.__name__}.{name}", obj)
    return sorted(seen.values())


PUBLIC = _public_functions()


def test_the_walk_sees_the_api():
    names = {n for n, _ in PUBLIC}
    assert {"pebigrid.pebi_grid_2d", "pebigrid.quality", "pebigrid.surface_sites_3d",
            "pebigrid.testing.assert_valid_grid"} <= names
    assert len(PUBLIC) > 60


@pytest.mark.parametrize("name, func", PUBLIC, ids=[n for n, _ in PUBLIC])
def test_signature_uses_the_agreed_names(name, func):
    params = inspect.signature(func).parameters
    retired = [p for p in params if p in RETIRED]
    assert retired == [], f"{name} still takes {retired} (now {[RETIRED[p] for p in retired]})"
    for p in params.values():
        if "Grid" in str(p.annotation) and "Grid3D" not in str(p.annotation):
            assert p.name in GRID_ROLES, f"{name}: a Grid argument named {p.name!r}"
    if "size_function" in params and name != "pebigrid.distmesh_2d":
        assert name.split(".")[-1] in ("pebi_grid_2d",), \
            f"{name}: size factors along constraints are fc_rho / cc_rho"


def test_box_builders_take_domain_size_and_origin():
    for f in (pebigrid.pebi_grid_2d, pebigrid.composite_pebi_grid_2d,
              pebigrid.composite_pebi_grid_3d, pebigrid.cartesian_grid_2d,
              pebigrid.cartesian_grid_3d, pebigrid.fracture_grid_3d):
        params = inspect.signature(f).parameters
        assert "domain_size" in params and "origin" in params, f.__name__


def test_a_2d_box_at_an_origin_is_the_box_moved():
    a = pebigrid.composite_pebi_grid_2d(0.25, (1.0, 1.0))
    b = pebigrid.composite_pebi_grid_2d(0.25, (1.0, 1.0), origin=(5e5, 6e6))
    assert a.num_cells == b.num_cells
    assert np.allclose(b.nodes - [5e5, 6e6], a.nodes, atol=1e-6)
    with pytest.raises(pebigrid.OptionError, match="origin"):
        pebigrid.composite_pebi_grid_2d(0.25, boundary=[[0, 0], [1, 0], [0, 1]],
                                        origin=(1.0, 0.0))


def test_result_types_are_exported_under_their_functions_names():
    from pebigrid.sites.cell_sites import CellSites
    from pebigrid.sites.face_sites import FaceSites

    F = pebigrid.surface_sites_2d([[[0.2, 0.5], [0.8, 0.5]]], 0.1)
    assert type(F) is pebigrid.SurfaceSites2D is FaceSites
    W = pebigrid.line_sites_2d([[[0.2, 0.2], [0.8, 0.8]]], 0.1)
    assert type(W) is pebigrid.LineSites2D is CellSites
    for name in ("SurfaceSites3D", "LineSites3D", "QualityReport", "DistMeshResult"):
        assert isinstance(getattr(pebigrid, name), type)


def _warns_and_equals(call_old, call_new):
    with pytest.warns(DeprecationWarning, match="deprecated"):
        old = call_old()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        new = call_new()
    return old, new


def test_old_names_still_work_and_warn():
    G = pebigrid.cartesian_grid_2d((3, 2), (3.0, 2.0))
    old, new = _warns_and_equals(lambda: pebigrid.cartesian_grid_2d((3, 2), size=(3.0, 2.0)),
                                 lambda: pebigrid.cartesian_grid_2d((3, 2), domain_size=(3.0, 2.0)))
    assert np.array_equal(old.nodes, new.nodes)
    old, new = _warns_and_equals(lambda: pebigrid.quality(g=G), lambda: pebigrid.quality(G))
    assert old.max_elongation == new.max_elongation
    line = [[[0.2, 0.5], [0.8, 0.5]]]
    old, new = _warns_and_equals(
        lambda: pebigrid.surface_sites_2d(lines=line, cell_size=0.1, grading=0.3),
        lambda: pebigrid.surface_sites_2d(line, 0.1, gradation=0.3))
    assert np.array_equal(old.sites, new.sites)
    with pytest.raises(pebigrid.OptionError, match="old name"):
        pebigrid.surface_sites_2d(line, 0.1, gradation=0.3, grading=0.3)


def test_surface_sites_3d_old_size_in_metres_is_converted():
    square = [[[0.5, 0, 0], [0.5, 1, 0], [0.5, 1, 1], [0.5, 0, 1]]]
    box = ([0, 0, 0], [1, 1, 1])
    old, new = _warns_and_equals(
        lambda: pebigrid.surface_sites_3d(square, 0.25, size_function=lambda x: 0.125 + 0 * x[:, 0],
                                          domain=box),
        lambda: pebigrid.surface_sites_3d(square, 0.25, fc_rho=lambda x: 0.5 + 0 * x[:, 0],
                                          bbox=box))
    assert np.array_equal(old.sites, new.sites) and new.num_sites > 100


def test_old_module_paths_still_import_and_warn():
    import importlib
    import sys

    sys.modules.pop("pebigrid.build", None)
    with pytest.warns(DeprecationWarning, match="pebigrid.build moved to pebigrid.builders"):
        old = importlib.import_module("pebigrid.build")
    assert old.pebi_grid_2d is pebigrid.pebi_grid_2d


def test_case_files_accept_an_old_option_name_with_a_warning():
    from pebigrid.cases.casefile import parse_case

    data = {"grid": {"builder": "composite3d", "cell_size": 0.25, "fc_offset": 0.3},
            "domain": {"size": [1, 1, 1]}}
    with pytest.warns(DeprecationWarning, match="grid.fc_offset is deprecated"):
        case = parse_case(data)
    assert case.options == {"offset_factor": 0.3}
