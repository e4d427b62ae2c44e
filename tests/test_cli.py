"""The command line, the bundled examples, the light import, and the README's commands."""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

import pebigrid
from pebigrid import PebigridError
from pebigrid.cli import main
from pebigrid.cases.examples import demo_grid, list_examples, load_example
from pebigrid.geometry.polygons import as_boundary

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
CI_RUN = ROOT / ".ci" / "run"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
HEAVY = ("numba", "matplotlib", "vtk")


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """``python -m pebigrid ARGS`` in a subprocess, as a user would run ``pebigrid ARGS``."""
    return subprocess.run([sys.executable, "-m", "pebigrid", *args], check=False, cwd=cwd,
                          capture_output=True, text=True, timeout=600)


def heavy_modules_after(code: str) -> list[str]:
    """Top-level heavy modules loaded after running ``code`` in a fresh interpreter."""
    probe = (f"import sys\n{code}\n"
             f"print(sorted({{m.split('.')[0] for m in sys.modules}} & {set(HEAVY)!r}))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         timeout=120, check=True).stdout
    return json.loads(out.strip().splitlines()[-1].replace("'", '"'))


STAGE_LINE = re.compile(r"^pebigrid: \[ *[0-9.]+ s\] ")  # a build stage, off a terminal


def assert_one_line_error(err: str, *fragments: str) -> None:
    lines = [ln for ln in err.strip().splitlines() if not STAGE_LINE.match(ln)]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


# ----------------------------------------------------------------------- light import
def test_import_pebigrid_loads_no_heavy_module():
    assert heavy_modules_after("import pebigrid") == []


def test_help_loads_no_heavy_module():
    code = ("import contextlib, io\nfrom pebigrid.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    assert main(['--help']) == 0\n    assert main(['demo', '--help']) == 0")
    assert heavy_modules_after(code) == []


def test_lazy_names_resolve():
    for name in ("load_example", "list_examples", "cartesian_grid_2d", "cartesian_grid_3d",
                 "save_grid_png", "clipped_pebi_2d", "write", "read", "plot_grid"):
        assert name in pebigrid.__all__
        assert callable(getattr(pebigrid, name))


# ------------------------------------------------------------------- version and help
def test_version():
    r = run_cli("--version")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"pebigrid {pebigrid.__version__}"


@pytest.mark.parametrize("args", [("--help",), ("-h",), ("demo", "--help")])
def test_help(args):
    r = run_cli(*args)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("usage: pebigrid")
    assert "demo" in r.stdout
    assert r.stderr == ""


def test_no_command_prints_usage_and_exits_2(capsys):
    assert main([]) == 2
    assert "usage: pebigrid" in capsys.readouterr().err


# ----------------------------------------------------------------------------- demo
def test_demo_writes_grid_and_picture(tmp_path, capsys):
    out, png = tmp_path / "g.vtu", tmp_path / "g.png"
    assert main(["demo", "branets", "-o", str(out), "--plot", str(png), "--cells", "300"]) == 0
    report = capsys.readouterr().out
    expected = demo_grid("branets", 300, seed=0)
    back = pebigrid.read(out)
    assert back.num_cells == expected.num_cells
    assert 0 < back.num_cells < 300  # the sites outside the boundary were dropped
    np.testing.assert_array_equal(back.nodes, expected.nodes)
    np.testing.assert_array_equal(back.neighbors, expected.neighbors)
    assert f"cells {back.num_cells}," in report
    assert f"faces {back.num_faces}," in report
    assert str(out) in report and str(png) in report
    assert png.read_bytes()[:8] == PNG_MAGIC


def test_demo_defaults_write_name_vtu_and_png(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["demo", "--cells", "200", "-q"]) == 0
    assert pebigrid.read(tmp_path / "branets.vtu").num_cells == \
        demo_grid("branets", 200).num_cells
    assert (tmp_path / "branets.png").read_bytes()[:8] == PNG_MAGIC


@pytest.mark.parametrize("suffix", [".mat", ".npz"])
def test_demo_format_by_extension(tmp_path, capsys, suffix):
    out = tmp_path / f"grid{suffix}"
    assert main(["demo", "fractures", "-o", str(out), "--no-plot", "--cells", "150",
                 "--seed", "3", "-q"]) == 0
    assert capsys.readouterr().out == ""  # -q
    assert pebigrid.read(out).num_cells == 150  # a box: every site is kept
    assert list(tmp_path.iterdir()) == [out]


def test_demo_grid_is_reproducible_per_seed():
    a = demo_grid("fractures", 50, seed=1)
    b = demo_grid("fractures", 50, seed=2)
    assert a.num_cells == b.num_cells == 50
    assert not np.allclose(a.sites, b.sites)
    np.testing.assert_array_equal(demo_grid("fractures", 50, seed=1).sites, a.sites)


def test_demo_unknown_name_exits_2_with_one_line(tmp_path):
    r = run_cli("demo", "nowhere", cwd=tmp_path)
    assert r.returncode == 2
    assert_one_line_error(r.stderr, "unknown example 'nowhere'", *list_examples())
    assert r.stdout == ""
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args, fragment", [
    (["--cells", "0"], "--cells: expected a positive integer, got '0'"),
    (["--cells", "many"], "--cells: expected a positive integer, got 'many'"),
    (["--seed", "x"], "--seed"),
    (["-o", "grid.xyz"], "cannot choose a file format for 'grid.xyz'"),
    (["-o", "no/such/folder/grid.vtu"], "folder 'no/such/folder' does not exist"),
    (["--plot", "a.png", "--no-plot"], "not allowed with argument"),
    (["--bogus"], "unrecognized arguments: --bogus"),
])
def test_demo_bad_input_exits_2_before_any_work(tmp_path, monkeypatch, capsys, args,
                                                fragment):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr("pebigrid.cases.examples.demo_grid", _must_not_run)
    assert main(["demo", *args]) == 2
    assert_one_line_error(capsys.readouterr().err, fragment)
    assert list(tmp_path.iterdir()) == []


def _must_not_run(*args, **kwargs):
    raise AssertionError("the grid was built although the input was bad")


def _boom(*args, **kwargs):
    raise RuntimeError("boom\nsecond line")


def test_internal_error_exits_1_with_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr("pebigrid.cases.examples.demo_grid", _boom)
    assert main(["demo", "--no-plot", "--cells", "10"]) == 1
    assert_one_line_error(capsys.readouterr().err, "internal error", "RuntimeError: boom",
                          "--debug")


@pytest.mark.parametrize("where", ["before", "after"])
def test_debug_shows_traceback(tmp_path, monkeypatch, capsys, where):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr("pebigrid.cases.examples.demo_grid", _boom)
    args = ["--debug", "demo", "--no-plot", "--cells", "10"] if where == "before" else \
        ["demo", "--no-plot", "--cells", "10", "--debug"]
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err
    assert err.strip().splitlines()[-1].startswith("pebigrid: internal error: RuntimeError")


def test_debug_shows_traceback_for_bad_input(capsys):
    assert main(["demo", "nowhere", "--debug"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and "PebigridError" in err


# ------------------------------------------------------------------------- examples
def test_list_examples():
    assert list_examples() == ["branets", "fractures", "geothermal"]
    assert pebigrid.list_examples() == list_examples()


def _raw(name: str) -> dict:
    stem = load_example(name)["dataset"]
    text = resources.files("pebigrid").joinpath("data", f"{stem}.json").read_text("utf-8")
    return json.loads(text)


@pytest.mark.parametrize("name", ["branets", "fractures", "geothermal"])
def test_load_example(name):
    ex = load_example(name)
    raw = _raw(name)
    assert ex["name"] == name
    assert ex["dataset"] == raw["name"]
    assert ex["origin"] == raw["origin"] and "MRST" in ex["origin"]
    assert ex["description"] == raw["description"] and ex["units"] == raw["units"]
    b = ex["boundary"]
    assert b.dtype == np.float64 and b.ndim == 2 and b.shape[1] == 2
    assert as_boundary(b).area > 0  # a valid simple polygon
    for key in ("faults", "wells", "fractures"):
        lines = ex[key]
        assert len(lines) == len(raw.get(key, []))
        for line, stored in zip(lines, raw.get(key, []), strict=True):
            assert line.dtype == np.float64 and line.shape[1] == 2
            np.testing.assert_array_equal(line, np.asarray(stored, dtype=float))
    if "boundary" in raw:
        np.testing.assert_array_equal(b, np.asarray(raw["boundary"]))
        assert ex["domain"] is None
    else:
        w, h = raw["domain"]
        np.testing.assert_array_equal(ex["domain"], [w, h])
        np.testing.assert_array_equal(b, [[0, 0], [w, 0], [w, h], [0, h]])
    # the dataset's own name, any case, names the same example
    assert load_example(raw["name"].upper())["name"] == name


def test_load_example_contents():
    branets = load_example("branets")
    assert branets["boundary"].shape == (41, 2) and len(branets["faults"]) == 21
    geo = load_example("geothermal")
    assert geo["boundary"].shape == (100, 2) and len(geo["faults"]) == 3
    assert [w.shape for w in geo["wells"]] == [(1, 2)] * 8
    fr = load_example("fractures")
    assert len(fr["fractures"]) == 51 and all(f.shape == (2, 2) for f in fr["fractures"])


def test_load_example_returns_fresh_copies():
    a = load_example("branets")
    a["boundary"][0] = 0.0
    a["faults"].clear()
    b = load_example("branets")
    assert b["boundary"][0, 0] != 0.0 and len(b["faults"]) == 21


@pytest.mark.parametrize("name", ["nowhere", "", 3])
def test_unknown_example(name):
    with pytest.raises(PebigridError) as info:
        load_example(name)
    assert isinstance(info.value, ValueError)
    if isinstance(name, str):
        assert all(n in str(info.value) for n in list_examples())


def test_demo_grid_rejects_bad_site_count():
    for bad in (0, -5, 2.5, True):
        with pytest.raises(PebigridError, match="num_sites"):
            demo_grid("branets", bad)


def test_data_licence_files_ship_with_package():
    data = resources.files("pebigrid").joinpath("data")
    notice = data.joinpath("LICENSE-GPL-3.0.txt").read_text("utf-8")
    assert "https://www.gnu.org/licenses/gpl-3.0.html" in notice and "MRST" in notice
    assert "SINTEF-AppliedCompSci/MRST" in data.joinpath("README.md").read_text("utf-8")


# --------------------------------------------------------------------------- README
def _code_blocks(text: str) -> list[tuple[str, str, int]]:
    """(language, body, line number of the opening fence) of every fenced block."""
    blocks = []
    for m in re.finditer(r"^```(\w*)\n(.*?)^```", text, flags=re.M | re.S):
        blocks.append((m.group(1), m.group(2), text[:m.start()].count("\n") + 1))
    return blocks


def readme_setup_commands() -> list[str]:
    lang, body, line = _code_blocks(README.read_text("utf-8"))[0]
    assert lang in ("sh", "bash", "console", "shell")
    assert line <= 20, "the set-up commands must be on the README's first screen"
    return [ln.strip() for ln in body.splitlines()
            if ln.strip() and not ln.strip().startswith("#")]


def test_readme_first_block_is_exactly_install_demo_and_tests():
    commands = readme_setup_commands()
    assert len(commands) == 2, commands
    install, tests = commands
    assert install.startswith("pip install ") and "pebigrid demo" in install
    assert tests == "python -m pytest -q --slow"  # everything; without --slow a quick loop


def test_readme_demo_command_runs_as_written(tmp_path):
    install = readme_setup_commands()[0]
    part = next(p.strip() for p in install.split("&&") if p.strip().startswith("pebigrid "))
    argv = shlex.split(part)[1:]
    r = run_cli(*argv, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = tmp_path / argv[argv.index("-o") + 1]
    png = tmp_path / argv[argv.index("--plot") + 1]
    assert pebigrid.read(out).num_cells > 0
    assert png.read_bytes()[:8] == PNG_MAGIC
    assert f"wrote {out.name}" in r.stdout and f"wrote {png.name}" in r.stdout


def test_ci_runs_exactly_the_readme_commands():
    lines = [ln.strip() for ln in CI_RUN.read_text("utf-8").splitlines()]
    steps = [ln.removesuffix(" || exit") for ln in lines
             if ln and not ln.startswith("#")]
    commands = readme_setup_commands()
    assert steps[-len(commands):] == commands  # last, so pytest's summary ends the log
    assert CI_RUN.stat().st_mode & 0o111, ".ci/run must be executable"


def test_readme_python_quickstart_runs(tmp_path, monkeypatch, capsys):
    pytest.importorskip("matplotlib")
    blocks = [body for lang, body, _ in _code_blocks(README.read_text("utf-8"))
              if lang == "python"]
    assert blocks
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": "readme"}  # one session, as a reader runs the blocks
    for body in blocks:
        exec(compile(body, str(README), "exec"), namespace)
    printed = capsys.readouterr().out.splitlines()
    assert printed[0].startswith("Grid(dim=2, num_cells=")
    assert float(printed[1]) == pytest.approx(8.0, rel=1e-12)
    assert printed[2] == "(41, 2) 21"
    for name in ("grid.vtu", "grid.mat", "grid.png"):
        assert (tmp_path / name).stat().st_size > 0


@pytest.mark.slow
def test_demo_default_builds_the_example_with_its_faults(tmp_path, capsys):
    """Without --cells the demo is the worked example itself: every fault traced by
    labelled faces (the settings of `pebigrid example NAME`)."""
    out = tmp_path / "f.npz"
    assert main(["demo", "fractures", "-o", str(out), "--no-plot"]) == 0
    said = capsys.readouterr().out
    assert "composite_pebi_grid_2d with 51 faults" in said
    G = pebigrid.read(out)
    labels = set(G.face_constraint[G.face_constraint >= 0].tolist())
    # (but the strands merged whole into another fault, which the builder reports; the
    # .npz keeps the grid, not its report)
    from pebigrid.cases.casefile import build_case, example_case, parse_case

    info = build_case(parse_case(example_case("fractures"), source="example"),
                      layers=False).info
    whole = {k for k, e in enumerate(info["joined_face_constraints"])
             if isinstance(e, list) and not e}
    assert len(whole) <= 5
    assert labels == set(range(51)) - whole
    pebigrid.testing.assert_valid_grid(G)


def test_build_refuses_a_writer_option_before_building(tmp_path, capsys):
    """A misspelt ``[output.options]`` key is an error before the build (it came after a
    build of seconds to minutes), with the option meant."""
    case = ROOT / "examples" / "branets_fault_network.toml"
    code = main(["build", str(case), "--set", "output.options.thicknes=3", "-o",
                 str(tmp_path / "MESH")])
    out, err = capsys.readouterr()
    assert code == 2
    assert "grid in" not in out
    assert_one_line_error(err, "output.options", "'thicknes'", "did you mean 'thickness'")
    assert not (tmp_path / "MESH").exists()


@pytest.mark.parametrize("key, meant", [("grid.cel_size", "grid.cell_size"),
                                        ("grid.fc_factr", "grid.fc_factor"),
                                        ("optimize.max_iterr", "optimize.max_iter")])
def test_unknown_case_option_suggests_the_one_meant(tmp_path, capsys, key, meant):
    case = ROOT / "examples" / "branets_fault_network.toml"
    assert main(["build", str(case), "--set", f"{key}=3", "-o", str(tmp_path / "g.vtu")]) == 2
    assert_one_line_error(capsys.readouterr().err, key, f"did you mean {meant}?")


def test_demo_and_build_name_the_builder_alike(tmp_path, capsys):
    assert main(["demo", "branets", "-o", str(tmp_path / "a.vtu"), "--no-plot"]) == 0
    demo = capsys.readouterr().out
    assert main(["build", str(ROOT / "examples" / "branets_fault_network.toml"), "-o",
                 str(tmp_path / "b.vtu"), "--plot", str(tmp_path / "b.png")]) == 0
    build = capsys.readouterr().out
    assert "pebi_grid_2d" in demo and "pebi_grid_2d grid in" in build
    assert "pebiGrid2D" not in demo + build


def test_report_explains_flags_and_embeds(tmp_path, capsys):
    """The report says what each metric means (with units), flags values past the bounds
    a simulator tolerates, carries the build's warnings, and an HTML report is one
    self-contained file (the picture embedded)."""
    case = tmp_path / "case.toml"
    case.write_text('[domain]\nsize = [1.0, 1.0]\n[[faults]]\npoints = [[0.2, 0.5], '
                    '[0.8, 0.5]]\n[[wells]]\npoints = [0.5, 0.52]\n[grid]\ncell_size = 0.05\n')
    assert main(["build", str(case), "-o", str(tmp_path / "g.vtu"), "--report",
                 str(tmp_path / "r.md")]) == 0
    md = (tmp_path / "r.md").read_text()
    assert "## Warnings of the build" in md and "too close to a face constraint" in md
    assert "| max_orthogonality_angle |" in md and "[rad]" in md
    assert "num_sites_outside_cell" in md and "allowed near a clipped boundary" in md
    assert main(["build", str(case), "-o", str(tmp_path / "g.vtu"), "--report",
                 str(tmp_path / "r.html")]) == 0
    page = (tmp_path / "r.html").read_text()
    assert "src=\"data:image/png;base64," in page
    capsys.readouterr()


def test_attention_flags_values_past_their_bounds():
    import dataclasses

    from pebigrid.checks.metrics import attention, quality
    from pebigrid.testing import example_grid_2d

    q = quality(example_grid_2d())
    assert attention(q) == {}
    bad = dataclasses.replace(q, max_elongation=50.0, min_cell_volume_relative=1e-4)
    flags = attention(bad)
    assert set(flags) == {"max_elongation", "min_cell_volume_relative"}
    assert "needle" in flags["max_elongation"]


def test_build_logs_each_stage_off_a_terminal(tmp_path, capsys):
    """Off a terminal (a log, CI) a long build is never silent: a plain line per builder
    stage on stderr, with the time since the build started; -q silences them."""
    case = ROOT / "examples" / "example_1_3_four_lines.toml"
    out = str(tmp_path / "g.vtu")
    assert main(["build", str(case), "-o", out, "--plot", str(tmp_path / "g.png")]) == 0
    err = capsys.readouterr().err.splitlines()
    stages = [ln for ln in err if STAGE_LINE.match(ln)]
    names = [ln.split("] ", 1)[1] for ln in stages]
    assert any(n.startswith("fault and well sites") for n in names), err
    assert any(n.startswith("Voronoi cells, labels and checks") for n in names), err
    assert main(["build", str(case), "-o", out, "--plot", str(tmp_path / "g.png"),
                 "-q"]) == 0
    assert not [ln for ln in capsys.readouterr().err.splitlines() if STAGE_LINE.match(ln)]


def test_messages_name_constraints_as_the_case_file_does(tmp_path, capsys):
    """A builder says ``cell constraint 0``; the user wrote ``[[wells]]``: the command
    line names it ``wells[0]`` (with its name), in warnings and in errors."""
    case = tmp_path / "case.toml"
    case.write_text('[domain]\nsize = [1.0, 1.0]\n[[faults]]\nname = "F1"\npoints = [[0.2, 0.5], '
                    '[0.8, 0.5]]\n[[wells]]\nname = "P1"\npoints = [0.5, 0.52]\n'
                    '[grid]\ncell_size = 0.05\n')
    assert main(["build", str(case), "-o", str(tmp_path / "g.vtu")]) == 0
    err = capsys.readouterr().err
    assert "wells[0] ('P1')" in err and "cell constraint 0" not in err
    bad = tmp_path / "bad.toml"  # intersecting faults: refused by the composite 3D builder
    bad.write_text('[domain]\nsize = [1.0, 1.0, 1.0]\n[grid]\nbuilder = "composite3d"\n'
                   'cell_size = 0.2\n[[faults]]\npoints = [[0.5, -1, -1], [0.5, 2, -1], '
                   '[0.5, 2, 2], [0.5, -1, 2]]\n[[faults]]\nname = "F2"\npoints = [[-1, 0.5, '
                   '-1], [2, 0.5, -1], [2, 0.5, 2], [-1, 0.5, 2]]\n')
    assert main(["build", str(bad), "-o", str(tmp_path / "b.vtu")]) == 2
    err = capsys.readouterr().err
    assert "faults[1] ('F2')" in err and "face_constraints[1]" not in err, err
