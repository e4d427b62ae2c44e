"""The scripts and case files in examples/ run, at small sizes, and give valid grids."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

import pebigrid
from pebigrid.testing import assert_valid_grid

pytest.importorskip("matplotlib")

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
# the upr chapter's worked examples 1.3, 1.12 and 1.6.1-1.6.5 (geothermal_1_6_6.py, 1.6.6,
# is run by test_geomodel.py)
SCRIPTS = ["branets_fault_network", "example_1_3_four_lines", "figure_1_12_wells",
           "multilateral_well_3d", "statistical_fractures", "two_curved_faults_3d"]
CASES = [f"{stem}.toml" for stem in SCRIPTS if not stem.endswith("_3d")]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
# domain measure of each example (None: the boundary polygon's area, not checked here)
MEASURE = {"example_1_3_four_lines": 1.0, "figure_1_12_wells": 1.0,
           "statistical_fractures": 35.0 * 120.0, "two_curved_faults_3d": 1.0,
           "multilateral_well_3d": 1.0}


def _load(stem: str):
    spec = importlib.util.spec_from_file_location(f"example_{stem}", EXAMPLES / f"{stem}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_every_worked_example_has_a_script():
    assert set(SCRIPTS) <= {p.stem for p in EXAMPLES.glob("*.py")}
    # the 2D ones come with a case file
    for name in CASES:
        assert (EXAMPLES / name).is_file(), name


@pytest.mark.parametrize("stem", SCRIPTS)
@pytest.mark.slow
def test_example_script_runs_small(stem, tmp_path, capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")            # DistMesh convergence at coarse sizes
        written = _load(stem).main(["--out", str(tmp_path), "--small"])
    capsys.readouterr()
    pngs = [p for p in written if p.suffix == ".png"]
    grids = [p for p in written if p.suffix == ".vtu"]
    assert pngs and grids
    for png in pngs:
        assert png.parent == tmp_path and png.read_bytes()[:8] == PNG_MAGIC
    for path in grids:
        G = pebigrid.read(path)
        assert_valid_grid(G, domain_measure=MEASURE.get(stem))
        if stem.endswith("_3d"):
            assert G.dim == 3
        if stem == "two_curved_faults_3d":
            assert set(G.face_constraint[G.face_constraint >= 0].tolist()) == {0, 1}
        if stem in ("figure_1_12_wells", "multilateral_well_3d"):
            assert (G.cell_constraint >= 0).any()
        if stem != "multilateral_well_3d":
            assert (G.face_constraint >= 0).any()


# coarse sizes for the case-file builds
SMALL = {"example_1_3_four_lines.toml": {"grid.cell_size": 0.08},
         "figure_1_12_wells.toml": {"grid.cell_size": 0.08},
         "branets_fault_network.toml": {"grid.cell_size": 28.8},
         "statistical_fractures.toml": {"grid.cell_size": 6.0}}


@pytest.mark.parametrize("name", CASES)
@pytest.mark.slow
def test_example_case_file_builds(name):
    case = pebigrid.load_case(EXAMPLES / name, overrides=SMALL.get(name, {}))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        G = pebigrid.build_case(case)
    assert_valid_grid(G)
    assert (G.face_constraint >= 0).any()


def test_example_script_runs_as_a_program(tmp_path):
    """As a user runs it: ``python examples/NAME.py --out DIR --small``."""
    r = subprocess.run([sys.executable, str(EXAMPLES / "example_1_3_four_lines.py"),
                        "--out", str(tmp_path), "--small"], capture_output=True, text=True,
                       timeout=300, check=False)
    assert r.returncode == 0, r.stderr
    assert "composite: " in r.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "example_1_3_composite.png", "example_1_3_composite.vtu",
        "example_1_3_pebi.png", "example_1_3_pebi.vtu"]


@pytest.mark.parametrize("backend", ["matplotlib", "pyvista"])
def test_save_grid_3d_png(tmp_path, backend):
    if backend == "pyvista":
        pytest.importorskip("pyvista")
    import pebigrid
    from pebigrid.plot.plot_3d import save_grid_3d_png

    G = pebigrid.composite_pebi_grid_3d(0.2, (1, 1, 1),
                                        cell_constraints=[[[0.2, 0.5, 0.5], [0.8, 0.5, 0.5]]])
    used = save_grid_3d_png(G, tmp_path / "g.png", backend=backend,
                            cutaway=([0.5, 0.5, 0.5], [0, -1, 0]), title="box")
    assert used == backend
    assert (tmp_path / "g.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_save_grid_3d_png_errors(tmp_path):
    import pebigrid
    from pebigrid.plot.plot_3d import save_grid_3d_png

    with pytest.raises(pebigrid.PebigridError, match="3D"):
        save_grid_3d_png(pebigrid.cartesian_grid_2d((2, 2), (1, 1)), tmp_path / "x.png")
    G = pebigrid.cartesian_grid_3d((2, 2, 2), (1, 1, 1))
    with pytest.raises(pebigrid.PebigridError, match="backend"):
        save_grid_3d_png(G, tmp_path / "x.png", backend="povray")


@pytest.mark.parametrize("name", sorted(p.name for p in EXAMPLES.glob("*.toml")))
@pytest.mark.slow
def test_example_case_file_builds_without_a_warning(name):
    """Every bundled case file, at its own settings, builds with no warning: a warning
    there would be noise the user cannot act on (a raw numpy ``invalid value`` from the
    background-site thinning did leak from the geothermal case)."""
    case = pebigrid.load_case(EXAMPLES / name)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # (not the user's: the import system's, where the test session imported a module
        # by another route first; Python ignores it by default)
        warnings.simplefilter("ignore", ImportWarning)
        G = pebigrid.build_case(case)
    assert G.num_cells > 0
