"""Case files (pebigrid.cases.casefile) and the build, example, info, plot, convert commands."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

import pebigrid
from pebigrid.cases.casefile import (
    CaseFileError,
    build_case,
    case_to_toml,
    example_case,
    load_case,
    parse_case,
)
from pebigrid.cli import main
from pebigrid.errors import PebigridError
from pebigrid.testing import assert_valid_grid

try:
    import tomllib
except ImportError:  # Python 3.10
    tomllib = pytest.importorskip("tomli")

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

CASE = """\
title = "small"

[domain]
size = [2.0, 1.0]

[[faults]]
name = "main fault"
points = [[0.2, 0.2], [1.8, 0.8]]

[[wells]]
points = [1.5, 0.3]

[grid]
builder = "composite"
cell_size = 0.2
circle_factor = 0.6

[output]
file = "out/grid.npz"
"""


def one_line(err: str, *fragments: str) -> str:
    lines = [ln for ln in err.strip().splitlines()  # without the build's stage log
             if not re.match(r"^pebigrid: \[ *[0-9.]+ s\] ", ln)]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def case_dir(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "out").mkdir()
    (tmp_path / "case.toml").write_text(CASE)
    return tmp_path


# --------------------------------------------------------------------------- loading
def test_load_case_toml(case_dir):
    case = load_case("case.toml")
    assert case.builder == "composite" and case.cell_size == 0.2
    assert case.domain_size == (2.0, 1.0) and case.boundary is None
    assert case.fault_names == ["main fault"] and case.well_names == ["wells[0]"]
    np.testing.assert_array_equal(case.wells[0], [[1.5, 0.3]])
    assert case.options == {"circle_factor": 0.6}
    assert case.output_file == case_dir / "out" / "grid.npz"  # relative to the case file
    G = build_case(case)
    assert (G.face_constraint == 0).any() and (G.cell_constraint == 0).any()


def test_json_case_same_as_toml(case_dir):
    data = tomllib.loads(CASE)
    (case_dir / "case.json").write_text(json.dumps(data))
    a = build_case(load_case("case.toml"))
    b = build_case(load_case("case.json"))
    np.testing.assert_array_equal(a.nodes, b.nodes)
    np.testing.assert_array_equal(a.neighbors, b.neighbors)


def test_paths_are_relative_to_the_case_file(tmp_path, monkeypatch):
    sub = tmp_path / "job"
    sub.mkdir()
    (sub / "outline.csv").write_text("x,y\n0,0\n3,0\n3,2\n0,2\n")
    (sub / "case.toml").write_text('[domain]\nboundary_file = "outline.csv"\n'
                                   '[grid]\ncell_size = 0.5\n[output]\nfile = "g.vtu"\n')
    monkeypatch.chdir(tmp_path)
    case = load_case("job/case.toml")
    assert case.boundary.shape == (4, 2) and case.output_file == sub / "g.vtu"


def test_geojson_and_csv_inputs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    outline = {"type": "Feature", "properties": {},
               "geometry": {"type": "Polygon",
                            "coordinates": [[[0, 0], [4, 0], [4, 3], [0, 3], [0, 0]]]}}
    faults = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": "F1"},
         "geometry": {"type": "LineString", "coordinates": [[0.5, 0.5], [3.5, 1.0]]}},
        {"type": "Feature", "properties": {"name": "F2"},
         "geometry": {"type": "MultiLineString",
                      "coordinates": [[[0.5, 2.5], [2.0, 2.0]], [[2.5, 2.6], [3.5, 2.2]]]}}]}
    wells = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": "W1"},
         "geometry": {"type": "Point", "coordinates": [1.0, 1.5, -1200.0]}}]}
    Path("outline.geojson").write_text(json.dumps(outline))
    Path("faults.geojson").write_text(json.dumps(faults))
    Path("wells.geojson").write_text(json.dumps(wells))
    Path("more.csv").write_text("id,x,y\na,2.9,0.4\na,3.2,1.9\nb,1.0,2.0\n")
    Path("case.toml").write_text(
        '[domain]\nboundary_file = "outline.geojson"\n'
        '[[faults]]\nfile = "faults.geojson"\n'
        '[[wells]]\nfile = "wells.geojson"\n'
        '[[wells]]\nfile = "more.csv"\n'
        '[grid]\nbuilder = "composite"\ncell_size = 0.4\n')
    case = load_case("case.toml")
    assert case.boundary.shape == (5, 2)
    assert case.fault_names == ["faults[0]#F1", "faults[0]#F2#0", "faults[0]#F2#1"]
    assert [w.shape for w in case.wells] == [(1, 2), (2, 2), (1, 2)]  # z dropped; by id
    assert case.well_names[1:] == ["wells[1]#a", "wells[1]#b"]
    G = build_case(case)
    assert set(np.unique(G.face_constraint)) == {-1, 0, 1, 2}
    assert set(np.unique(G.cell_constraint)) == {-1, 0, 1, 2}


def test_parse_case_defaults_and_aliases():
    case = parse_case({"domain": {"boundary": [[0, 0], [1, 0], [0, 1]]},
                       "face_constraints": [[[0.1, 0.1], [0.4, 0.4]]],
                       "cell_constraints": [[0.2, 0.6]],
                       "grid": {"cell_size": 0.1}, "optimize": {"max_iter": 3}})
    assert case.builder == "pebi" and case.optimize == {"method": "cvt", "max_iter": 3}
    assert len(case.faults) == 1 and case.wells[0].shape == (1, 2)
    assert case.output_file is None and case.plot is None


@pytest.mark.parametrize("data, key, problem", [
    ({"grid": {"cell_size": 1}}, "domain", "missing section"),
    ({"domain": {}, "grid": {"cell_size": 1}}, "domain", "missing key"),
    ({"domain": {"size": [1, 1]}}, "grid", "missing section"),
    ({"domain": {"size": [1, 1]}, "grid": {}}, "grid.cell_size", "missing key"),
    ({"domain": {"size": "big"}, "grid": {"cell_size": 1}}, "domain.size",
     "expected [width, height]"),
    ({"domain": {"size": [1, 1]}, "grid": {"cell_size": "fine"}}, "grid.cell_size",
     "expected a number, got a string"),
    ({"domain": {"size": [1, 1]}, "grid": {"cell_size": 0.1, "max_iter": 2.5}},
     "grid.max_iter", "expected an integer"),
    ({"domain": {"size": [1, 1]}, "grid": {"cell_size": 0.1, "linearize": 1}},
     "grid.linearize", "expected true or false"),
    ({"domain": {"size": [1, 1]}, "grid": {"cell_size": 0.1, "bogus": 1}}, "grid.bogus",
     "unknown option of pebi_grid_2d"),
    ({"domain": {"size": [1, 1]}, "grid": {"cell_size": 0.1, "builder": "composite",
                                           "seed": 5}},
     "grid.seed", "unknown option of composite_pebi_grid_2d"),
    ({"domain": {"size": [1, 1]}, "grid": {"cell_size": 0.1, "builder": "quad"}},
     "grid.builder", "expected one of"),
    ({"domain": {"size": [1, 1]}, "grid": {"cell_size": 0.1, "optimize": "cvt"}},
     "grid.optimize", "[optimize] section"),
    ({"domain": {"size": [1, 1]}, "grid": {"cell_size": 0.1}, "optimize": {"iters": 3}},
     "optimize.iters", "unknown option"),
    ({"domain": {"size": [1, 1]}, "grid": {"cell_size": 0.1},
      "faults": [{"points": [[0, 0], [1, 1]]}, {"points": [[0, 0], [1, 1]]},
                 {"points": [[0, 0], "x"]}]}, "faults[2].points[1]", "[x, y] point"),
    ({"domain": {"size": [1, 1]}, "grid": {"cell_size": 0.1}, "faults": [{"name": "a"}]},
     "faults[0]", "missing key"),
    ({"domain": {"size": [1, 1]}, "grid": {"cell_size": 0.1}, "wells": {"points": [0, 0]}},
     "wells", "expected a list of tables"),
    ({"domain": {"size": [1, 1]}, "grid": {"cell_size": 0.1}, "outputs": {}}, "outputs",
     "unknown key"),
    ({"domain": {"size": [1, 1]}, "grid": {"cell_size": 0.1}, "output": {"file": 3}},
     "output.file", "expected a file name"),
])
def test_bad_case_names_file_key_problem(data, key, problem):
    with pytest.raises(CaseFileError) as info:
        parse_case(data, source="c.toml")
    assert isinstance(info.value, PebigridError) and isinstance(info.value, ValueError)
    msg = str(info.value)
    assert msg.startswith(f"c.toml: {key}: "), msg
    assert problem in msg, msg


# --------------------------------------------------------------------- cli: build
def test_build_command_writes_grid_plot_report(case_dir, capsys):
    assert main(["build", "case.toml", "-o", "g.vtu", "--plot", "g.png",
                 "--report", "report.md"]) == 0
    out = capsys.readouterr().out
    G = pebigrid.read(case_dir / "g.vtu")
    assert f"cells {G.num_cells}," in out and "wrote g.vtu" in out
    assert not (case_dir / "out" / "grid.npz").exists()  # -o overrides [output] file
    assert (case_dir / "g.png").read_bytes()[:8] == PNG_MAGIC
    report = (case_dir / "report.md").read_text()
    assert "![grid](g.png)" in report
    for row in (f"| cells | {G.num_cells} |", "| faces |", "face-length ratio",
                "min_relative_face_area", "orthogonality", "TPFA linear-pressure error at "
                "sites", "at centroids", "| 0 | main fault |", "| 0 | wells[0] | 1 |",
                "## Timings", "build (total)"):
        assert row in report, row
    assert "| 0 | main fault | " in report and "| 1.000000 |" in report


def test_build_uses_case_outputs_and_html_report(case_dir, capsys):
    assert main(["build", "case.toml", "--report", "r.html", "-q"]) == 0
    assert capsys.readouterr().out == ""
    assert pebigrid.read(case_dir / "out" / "grid.npz").num_cells > 0
    html = (case_dir / "r.html").read_text()
    assert html.startswith("<!DOCTYPE html>") and '<img src="data:image/png;base64,' in html
    assert "<td>main fault</td>" in html
    assert (case_dir / "r.png").read_bytes()[:8] == PNG_MAGIC


def test_build_tough_mesh(case_dir):
    assert main(["build", "case.toml", "-o", "MESH", "-q"]) == 0
    assert main(["build", "case.toml", "-q"]) == 0
    from pebigrid.io.tough import read_tough_mesh

    G = pebigrid.read(case_dir / "out" / "grid.npz")
    mesh = read_tough_mesh(case_dir / "MESH")
    assert len(mesh["names"]) == G.num_cells
    assert len(mesh["areas"]) == int((G.neighbors >= 0).all(axis=1).sum())


def test_build_with_cvt_and_progress_callbacks(case_dir):
    case = load_case("case.toml", {"grid.builder": "pebi", "grid.max_iter": 5,
                                   "optimize.max_iter": 3})
    seen = []
    G = build_case(case, progress=lambda s, i, n: seen.append((s, i, n)))
    assert ("background", 1, 5) in seen and ("cvt", 1, 3) in seen
    assert "cvt" in G.info and G.info["background"]["iterations"] <= 5


def test_progress_bar_draws_on_a_terminal(case_dir, monkeypatch, capsys):
    import pebigrid.cli as cli

    monkeypatch.setattr(cli, "_show_progress", lambda args: True)
    monkeypatch.setattr("importlib.util.find_spec",
                        lambda name, *a: None if name == "rich" else _find(name))
    assert main(["build", "case.toml", "--set", "grid.builder=pebi",
                 "--set", "grid.max_iter=4"]) == 0
    err = capsys.readouterr().err
    assert "background smoothing iterations" in err and "4/4" in err


def test_progress_shows_work_between_iterations(monkeypatch, capsys):
    """Steps without iterations (constraint sites, clipping) show the elapsed time."""
    import time

    import pebigrid.cli as cli

    monkeypatch.setattr("importlib.util.find_spec",
                        lambda name, *a: None if name == "rich" else _find(name))
    p = cli._Progress(True)
    time.sleep(0.9)
    p("background", 1, 2)
    p.close()
    err = capsys.readouterr().err
    assert "working" in err and " s" in err and "background smoothing iterations" in err
    assert err.endswith("\r\033[K")  # the line is cleared at the end


def _find(name):
    import importlib.machinery

    return importlib.machinery.PathFinder.find_spec(name)


@pytest.mark.parametrize("name, builder", [("branets", "composite"),
                                           ("fractures", "composite"),
                                           ("geothermal", "composite")])
@pytest.mark.slow
def test_example_case_builds(tmp_path, monkeypatch, capsys, name, builder):
    monkeypatch.chdir(tmp_path)
    assert main(["example", name]) == 0
    text = capsys.readouterr().out
    data = tomllib.loads(text)
    assert data == json.loads(json.dumps(example_case(name)))  # exact round trip
    ex = pebigrid.load_example(name)
    assert len(data["faults"]) == len(ex["faults"]) + len(ex["fractures"])
    assert len(data.get("wells", [])) == len(ex["wells"])
    Path("case.toml").write_text(text)
    assert main(["build", "case.toml", "-o", "grid.npz", "-q",
                 "--set", f"grid.builder={builder}",
                 "--set", f"grid.cell_size={4 * data['grid']['cell_size']}"]) == 0
    G = pebigrid.read(tmp_path / "grid.npz")
    # every fault traces faces, except those merged whole into another (merge_parallel:
    # the builder reports them; the .npz keeps the grid, not its report)
    from pebigrid.cases.casefile import build_case, load_case

    info = build_case(load_case("case.toml", {
        "grid.builder": builder, "grid.cell_size": 4 * data["grid"]["cell_size"]})).info
    whole = {k for k, e in enumerate(info.get("joined_face_constraints", []))
             if isinstance(e, list) and not e}
    assert len(whole) <= len(data["faults"]) // 4
    assert set(np.unique(G.face_constraint)) == set(range(-1, len(data["faults"]))) - whole
    if ex["wells"]:
        assert set(np.unique(G.cell_constraint)) == set(range(-1, len(ex["wells"])))


def test_example_to_file_and_json(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["example", "geothermal", "-o", "geo.toml"]) == 0
    assert "wrote geo.toml" in capsys.readouterr().out
    case = load_case("geo.toml")
    assert case.builder == "pebi" and len(case.wells) == 8 and case.boundary.shape == (100, 2)
    assert main(["example", "branets", "-o", "b.json", "-q"]) == 0
    assert load_case("b.json").options == {"interpolate_fc": True}
    assert main(["example", "nowhere"]) == 2
    one_line(capsys.readouterr().err, "unknown example 'nowhere'")


def test_branets_default_cell_size_is_the_chapters():
    assert example_case("branets")["grid"] == {"builder": "pebi", "cell_size": 14.4,
                                               "interpolate_fc": True}


def test_case_to_toml_round_trip():
    data = {"title": "t", "domain": {"size": [1.0, 2.5e-7]},
            "grid": {"cell_size": 0.1, "interpolate_fc": True, "seed": 3},
            "faults": [{"name": 'a "b"', "points": [[0.0, 1 / 3], [1.0, 2.0]]}]}
    assert tomllib.loads(case_to_toml(data, header="hello\nworld")) == data


# ------------------------------------------------------------- cli: bad case files
BAD = {
    "missing key": ('[domain]\nsize = [1, 1]\n[grid]\nbuilder = "pebi"\n',
                    "grid.cell_size", "missing key"),
    "wrong type": ('[domain]\nsize = [1, 1]\n[grid]\ncell_size = "small"\n',
                   "grid.cell_size", "expected a number"),
    "unknown option": ('[domain]\nsize = [1, 1]\n[grid]\ncell_size = 0.1\nfc_factr = 0.5\n',
                       "grid.fc_factr", "unknown option"),
    "unreadable file": ('[domain]\nboundary_file = "nowhere.geojson"\n[grid]\n'
                        'cell_size = 0.1\n', "domain.boundary_file",
                        "cannot read"),
    "bad geojson": ('[domain]\nsize = [1, 1]\n[[faults]]\nfile = "p.geojson"\n[grid]\n'
                    'cell_size = 0.1\n', "faults[0].file (p.geojson)",
                    "GeoJSON geometry Point is not allowed here"),
    "bad toml": ('[domain\nsize = [1, 1]\n', "invalid TOML", "line 1"),
    "bad csv": ('[domain]\nboundary_file = "o.csv"\n[grid]\ncell_size = 0.1\n',
                "domain.boundary_file (o.csv)", "columns x and y"),
    "no domain": ('[grid]\ncell_size = 0.1\n', "domain", "missing section"),
}


@pytest.mark.parametrize("what", sorted(BAD))
def test_bad_case_file_exits_2_with_one_line(tmp_path, monkeypatch, capsys, what):
    monkeypatch.chdir(tmp_path)
    text, key, problem = BAD[what]
    Path("bad.toml").write_text(text)
    Path("p.geojson").write_text(json.dumps({"type": "Point", "coordinates": [0.5, 0.5]}))
    Path("o.csv").write_text("a,b\n1,2\n")
    assert main(["build", "bad.toml", "-o", "g.vtu"]) == 2
    captured = capsys.readouterr()
    line = one_line(captured.err, "bad.toml", key, problem)
    assert line.startswith("pebigrid: error: bad.toml: ")
    assert not Path("g.vtu").exists()


def test_missing_case_file_and_bad_set(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["build", "none.toml"]) == 2
    one_line(capsys.readouterr().err, "none.toml", "cannot read the case file")
    Path("c.toml").write_text(CASE)
    assert main(["build", "c.toml", "--set", "grid.cell_size"]) == 2
    one_line(capsys.readouterr().err, "--set", "KEY=VALUE")
    assert main(["build", "c.toml", "--set", "grid.cell_size=-1"]) == 2
    one_line(capsys.readouterr().err, "c.toml: grid.cell_size", "positive")


def test_bad_outputs_refused_before_building(case_dir, monkeypatch, capsys):
    monkeypatch.setattr("pebigrid.cases.casefile.build_case", _must_not_run)
    for args, fragment in ((["-o", "g.xyz"], "cannot choose a file format"),
                           (["-o", "no/dir/g.vtu"], "does not exist"),
                           (["--report", "r.txt"], "expected .md or .html")):
        assert main(["build", "case.toml", *args]) == 2
        one_line(capsys.readouterr().err, fragment)


def _must_not_run(*a, **k):
    raise AssertionError("built although the outputs were bad")


def test_geometry_error_of_the_builder_names_the_file(case_dir, capsys):
    assert main(["build", "case.toml", "--set", "grid.cell_size=5.0"]) == 2
    one_line(capsys.readouterr().err, "case.toml: cell_size 5 is larger than the domain")


# ------------------------------------------------------ cli: info, plot, convert
@pytest.fixture
def grid_file(case_dir):
    assert main(["build", "case.toml", "-o", "g.vtu", "-q"]) == 0
    return case_dir / "g.vtu"


def test_info(grid_file, capsys):
    G = pebigrid.read(grid_file)
    assert main(["info", str(grid_file)]) == 0
    out = capsys.readouterr().out
    assert f"cells {G.num_cells}, faces {G.num_faces}, nodes {G.num_nodes}" in out
    assert "bounding box [0, 2] x [0, 1]" in out
    assert "face constraints 1" in out and "cell constraints 1" in out
    assert pebigrid.quality(G).to_markdown() in out


def test_plot(grid_file, capsys):
    assert main(["plot", str(grid_file), "-o", "p.png"]) == 0
    assert Path("p.png").read_bytes()[:8] == PNG_MAGIC
    assert "wrote p.png" in capsys.readouterr().out
    assert main(["plot", str(grid_file)]) == 2  # -o is required
    one_line(capsys.readouterr().err, "-o")


@pytest.mark.parametrize("suffix", [".npz", ".mat", ".vtu"])
def test_convert_round_trip(grid_file, suffix, capsys):
    out = grid_file.with_name(f"copy{suffix}")
    assert main(["convert", str(grid_file), str(out)]) == 0
    a, b = pebigrid.read(grid_file), pebigrid.read(out)
    np.testing.assert_array_equal(a.nodes, b.nodes)
    np.testing.assert_array_equal(a.neighbors, b.neighbors)
    np.testing.assert_array_equal(a.face_constraint, b.face_constraint)


def test_convert_to_tough_and_errors(grid_file, capsys):
    assert main(["convert", str(grid_file), "grid.mesh", "-q"]) == 0
    assert Path("grid.mesh").read_text().startswith("ELEME")
    assert main(["convert", "grid.mesh", "x.vtu"]) == 2  # TOUGH holds no whole grid
    one_line(capsys.readouterr().err, "read_tough_mesh")
    assert main(["convert", "missing.vtu", "x.npz"]) == 2
    one_line(capsys.readouterr().err, "missing.vtu", "no such file")
    assert main(["info", "missing.vtu"]) == 2
    one_line(capsys.readouterr().err, "missing.vtu")
    assert main(["convert", str(grid_file), "x.xyz"]) == 2
    one_line(capsys.readouterr().err, "cannot choose a file format")


def test_help_of_every_command(capsys):
    for cmd in ("build", "example", "info", "plot", "convert"):
        assert main([cmd, "--help"]) == 0
        assert capsys.readouterr().out.startswith(f"usage: pebigrid {cmd}")


# ----------------------------------------------------------------- [layers] (2.5D)
LAYERED = CASE.replace("[output]\n", """[layers]
thickness = 2.0
count = 4
z_top = 100.0
fold = "peaks"
fold_amplitude = 0.5
erode_top = [1, 0]
erode_bottom = 1

[output]
""").replace("points = [[0.2, 0.2], [1.8, 0.8]]", "points = [[0.5, -0.1], [1.5, 1.1]]")
BASE = {"domain": {"size": [2.0, 1.0]}, "grid": {"builder": "composite", "cell_size": 0.5}}


def test_layers_section_parsed():
    case = parse_case({**BASE, "layers": {"thickness": 10.0, "count": 3}})
    np.testing.assert_array_equal(case.layers.thickness, [10.0, 10.0, 10.0])
    assert case.layers.z_top == 0.0 and case.layers.fold is None
    assert case.layers.erode_top is None and case.layers.erode_bottom is None
    case = parse_case({**BASE, "layers": {"thickness": [1, 2.5], "z_top": -5,
                                          "fold": "peaks", "fold_scale": [4, 2],
                                          "erode_top": [0, 1], "erode_bottom": 2}})
    lay = case.layers
    np.testing.assert_array_equal(lay.thickness, [1.0, 2.5])
    assert (lay.num_layers, lay.z_top, lay.fold, lay.fold_amplitude) == (2, -5.0, "peaks", 1.0)
    assert lay.fold_scale == (4.0, 2.0)
    assert lay.erode_top == (0, 1) and lay.erode_bottom == (2,)
    assert parse_case(BASE).layers is None
    assert parse_case({**BASE, "layers": {"thickness": 1, "count": 1,
                                          "fold": "none"}}).layers.fold is None


@pytest.mark.parametrize("layers, key, problem", [
    ({"count": 3}, "layers.thickness", "missing key"),
    ({"thickness": 10.0}, "layers.count", "missing key"),
    ({"thickness": [1, 2], "count": 3}, "layers.count", "lists 2 thicknesses"),
    ({"thickness": [1, -2]}, "layers.thickness[1]", "positive finite number"),
    ({"thickness": []}, "layers.thickness", "empty list"),
    ({"thickness": "thin", "count": 2}, "layers.thickness", "expected a number, got a string"),
    ({"thickness": 1, "count": 2.5}, "layers.count", "expected an integer"),
    ({"thickness": 1, "count": 0}, "layers.count", "expected an integer >= 1"),
    ({"thickness": 1, "count": 2, "z_top": "deep"}, "layers.z_top", "expected a number"),
    ({"thickness": 1, "count": 2, "layer": 3}, "layers.layer", "unknown key"),
    ({"thickness": 1, "count": 2, "fold": "sine"}, "layers.fold", "expected 'peaks'"),
    ({"thickness": 1, "count": 2, "fold_amplitude": 3}, "layers.fold_amplitude",
     "needs a fold"),
    ({"thickness": 1, "count": 2, "fold": "peaks", "fold_scale": [1, 2, 3]},
     "layers.fold_scale", "[sx, sy]"),
    ({"thickness": 1, "count": 2, "erode_top": [0, -1]}, "layers.erode_top[1]",
     "integer >= 0"),
    ({"thickness": 1, "count": 2, "erode_bottom": 1.5}, "layers.erode_bottom",
     "expected an integer"),
    (3, "layers", "expected a table"),
])
def test_bad_layers_name_file_key_problem(layers, key, problem):
    with pytest.raises(CaseFileError) as info:
        parse_case({**BASE, "layers": layers}, source="c.toml")
    msg = str(info.value)
    assert msg.startswith(f"c.toml: {key}: "), msg
    assert problem in msg, msg


def test_build_case_layers_equal_the_library_steps(case_dir):
    from pebigrid.grid.cells import compartments
    from pebigrid.geomodel import erode_layers, peaks, shift_depth

    (case_dir / "layered.toml").write_text(LAYERED)
    case = load_case("layered.toml")
    G = build_case(case)
    g2 = build_case(case, layers=False)
    assert g2.dim == 2 and G.dim == 3
    p = compartments(g2)
    assert p.max() == 1  # the fault cuts the box in two
    H, _ = erode_layers(pebigrid.make_layered_grid(g2, 2.0, num_layers=4, z_top=100.0), p,
                        [1, 0], [1, 1])
    H = shift_depth(H, lambda x, y: 0.5 * peaks(6 * (x - 1.0) / 2.0, 6 * (y - 0.5) / 1.0))
    np.testing.assert_array_equal(G.nodes, H.nodes)
    np.testing.assert_array_equal(G.cell_layer, H.cell_layer)
    np.testing.assert_array_equal(G.info["compartment"], H.info["compartment"])
    assert set(np.unique(G.cell_layer)) == {0, 1, 2}  # layer 3 eroded everywhere
    # wells label their cells in every kept layer, faults their vertical faces
    assert np.unique(G.cell_layer[G.cell_constraint == 0]).size >= 2
    assert (G.face_constraint == 0).sum() > (g2.face_constraint == 0).sum()


def test_build_layered_case_writes_3d_vtu_report_and_info(case_dir, capsys):
    (case_dir / "layered.toml").write_text(LAYERED)
    assert main(["build", "layered.toml", "-o", "g.vtu", "--report", "r.md"]) == 0
    out = capsys.readouterr().out
    G = pebigrid.read(case_dir / "g.vtu")
    assert G.dim == 3 and G.kind == "layeredGrid"
    assert f"cells {G.num_cells}," in out and "4 layers" in out
    text = (case_dir / "g.vtu").read_bytes().split(b"<AppendedData")[0].decode("ascii")
    for name in ("cell_constraint", "site_index", "cell_layer", "compartment", "cell_2d",
                 "centroid_offset", "max_orthogonality_angle", "num_faces"):
        assert f'Name="{name}"' in text, name  # quality fields on by default in build
    assert (case_dir / "r.png").read_bytes()[:8] == PNG_MAGIC  # a 3D picture
    report = (case_dir / "r.md").read_text()
    for row in ("## Layers", "| layers | 4 |", "| z_top, total thickness [m] | 100, 8 |",
                "| eroded top (per compartment) | 1, 0 |", "| fold | peaks, amplitude 0.5 m |",
                "Conformity per face constraint (areal grid", "| 0 | main fault |",
                "| 3D cells |", "layers, erosion and folding"):
        assert row in report, row
    assert main(["info", "g.vtu"]) == 0
    info = capsys.readouterr().out
    assert "3D grid (layeredGrid)" in info and "layers 3 (" in info
    assert main(["plot", "g.vtu", "-o", "p.png", "-q"]) == 0
    assert (case_dir / "p.png").read_bytes()[:8] == PNG_MAGIC


def test_build_vtu_quality_can_be_turned_off(case_dir):
    (case_dir / "case.toml").write_text(CASE.replace('file = "out/grid.npz"',
                                                     'file = "g.vtu"\noptions = {quality = '
                                                     'false}'))
    assert main(["build", "case.toml", "-q"]) == 0
    text = (case_dir / "g.vtu").read_bytes().split(b"<AppendedData")[0].decode("ascii")
    assert 'Name="cell_constraint"' in text and 'Name="centroid_offset"' not in text


def test_erosion_per_compartment_count_is_checked(case_dir, capsys):
    (case_dir / "layered.toml").write_text(LAYERED.replace("erode_top = [1, 0]",
                                                           "erode_top = [1, 0, 2]"))
    assert main(["build", "layered.toml", "-o", "g.vtu"]) == 2
    one_line(capsys.readouterr().err, "layered.toml: layers.erode_top:",
             "per compartment of the areal grid (2,", "got 3")
    (case_dir / "layered.toml").write_text(LAYERED.replace("erode_bottom = 1",
                                                           "erode_bottom = 3"))
    assert main(["build", "layered.toml", "-o", "g.vtu"]) == 2
    one_line(capsys.readouterr().err, "layered.toml: layers.erode_top/erode_bottom:",
             "compartment 0 would lose all its 4 layers")
    assert not (case_dir / "g.vtu").exists()


# ------------------------------------------------------------------------- 3D cases
CASE_3D = """\
[domain]
size = [1.0, 1.0, 1.0]

[grid]
builder = "composite3d"
cell_size = 0.2
cc_factor = 0.5

[[wells]]
name = "producer"
points = [[0.5, 0.5, 1.0], [0.5, 0.5, 0.2]]

[[faults]]
name = "plane"
points = [[0.3, 0.0, 0.0], [0.3, 1.0, 0.0], [0.3, 1.0, 1.0], [0.3, 0.0, 1.0]]
"""
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_3d_case_builds_and_labels(tmp_path):
    (tmp_path / "c3.toml").write_text(CASE_3D)
    case = load_case(tmp_path / "c3.toml")
    assert case.dim == 3 and case.domain_size == (1.0, 1.0, 1.0)
    assert case.wells[0].shape == (2, 3) and case.faults[0].shape == (4, 3)
    G = build_case(case)
    assert G.dim == 3
    assert set(G.cell_constraint[G.cell_constraint >= 0].tolist()) == {0}
    assert set(G.face_constraint[G.face_constraint >= 0].tolist()) == {0}
    # the fault plane x = 0.3 is covered by labelled faces
    fc = G.geometry.face_centroids[G.face_constraint == 0]
    assert np.allclose(fc[:, 0], 0.3, atol=1e-6)
    assert G.geometry.face_areas[G.face_constraint == 0].sum() == pytest.approx(1.0, rel=1e-6)


def test_3d_case_origin_and_triangulated_surface():
    from scipy.spatial import Delaunay

    # the plane x = 10.4 over y, z in [0.1, 0.9], staggered rows of vertices (spacing 0.25)
    ys = np.linspace(0.1, 0.9, 4)
    uv = np.array([(y, z) for j, z in enumerate(np.linspace(0.1, 0.9, 5))
                   for y in (ys if j % 2 == 0 else np.r_[0.1, 0.5 * (ys[:-1] + ys[1:]), 0.9])])
    tri = {"points": [[10.4, 20 + y, 30 + z] for y, z in uv],
           "triangles": Delaunay(uv).simplices.tolist()}
    case = parse_case({"domain": {"size": [1, 1, 1], "origin": [10, 20, 30]},
                       "grid": {"builder": "composite3d", "cell_size": [0.25, 0.25, 0.2]},
                       "faults": [tri]})
    assert case.origin == (10.0, 20.0, 30.0) and case.cell_size == (0.25, 0.25, 0.2)
    pts, triangles = case.faults[0]
    assert pts.shape == (len(uv), 3) and triangles.dtype.kind == "i"
    G = build_case(case)
    assert G.nodes.min(axis=0) == pytest.approx([10, 20, 30])
    assert (G.face_constraint == 0).any()


BAD_3D = {
    "unknown option": ("[grid]\nbogus = 1\n", "grid.bogus",
                       "unknown option of composite_pebi_grid_3d"),
    "origin in grid": ("[grid]\norigin = [0, 0, 0]\n", "grid.origin", "[domain] origin"),
    "2d well": ("[[wells]]\npoints = [[0.5, 0.5]]\n", "wells[0].points[0]",
                "[x, y, z] point"),
    "2d size": ("[domain]\nsize = [1, 1]\n", "domain.size", "[width, height, depth]"),
    "boundary": ("[domain]\nboundary = [[0, 0], [1, 0], [1, 1]]\n", "domain.boundary",
                 "size = [W, H, D]"),
    "layers": ("[layers]\nthickness = 1.0\ncount = 2\n", "layers", "2D builders only"),
    "optimize": ("[optimize]\nmethod = \"cvt\"\n", "optimize", "2D builders only"),
    "file": ("[[faults]]\nfile = \"f.geojson\"\n", "faults[0].file", "2D cases only"),
    "triangle index": ("[[faults]]\npoints = [[0.1, 0.1, 0.1], [0.9, 0.1, 0.1], "
                       "[0.9, 0.9, 0.9]]\ntriangles = [[0, 1, 3]]\n",
                       "faults[0].triangles[0]", "0 .. 2"),
    "well triangles": ("[[wells]]\npoints = [[0.5, 0.5, 0.5]]\ntriangles = [[0, 1, 2]]\n",
                       "wells[0].triangles", "unknown key"),
    "callable": ("[grid]\ncc_rho = 1.0\n", "grid.cc_rho",
                 "Python function"),
}


@pytest.mark.parametrize("what", sorted(BAD_3D))
def test_bad_3d_case_names_file_and_key(tmp_path, monkeypatch, capsys, what):
    monkeypatch.chdir(tmp_path)
    extra, key, problem = BAD_3D[what]
    base = {"domain": '[domain]\nsize = [1.0, 1.0, 1.0]\n',
            "grid": '[grid]\nbuilder = "composite3d"\ncell_size = 0.25\n'}
    for section in ("domain", "grid"):
        if extra.startswith(f"[{section}]"):
            base[section] = base[section] + extra[len(f"[{section}]\n"):] \
                if section == "grid" else extra
            extra = ""
    Path("bad3.toml").write_text(base["domain"] + base["grid"] + extra)
    with pytest.raises(CaseFileError, match="^" + re.escape(f"bad3.toml: {key}")):
        load_case("bad3.toml")
    assert main(["build", "bad3.toml", "-o", "g.vtu"]) == 2
    one_line(capsys.readouterr().err, "bad3.toml", key, problem)
    assert not Path("g.vtu").exists()


@pytest.mark.parametrize("name, cell_size, faults, wells", [
    ("two_curved_faults_3d.toml", 0.125, 2, 0),
    ("multilateral_well_3d.toml", 0.1, 0, 6)])
def test_3d_example_case_files_build(name, cell_size, faults, wells):
    case = load_case(EXAMPLES / name, overrides={"grid.cell_size": cell_size})
    assert case.builder == "composite3d"
    assert (len(case.faults), len(case.wells)) == (faults, wells)
    G = build_case(case)
    assert_valid_grid(G, domain_measure=1.0)
    assert set(G.face_constraint[G.face_constraint >= 0].tolist()) == set(range(faults))
    assert set(G.cell_constraint[G.cell_constraint >= 0].tolist()) == set(range(wells))


def test_build_command_3d_case(tmp_path):
    (tmp_path / "c3.toml").write_text(CASE_3D)
    assert main(["build", str(tmp_path / "c3.toml"), "-o", str(tmp_path / "g.vtu"),
                 "--plot", str(tmp_path / "g.png"), "--report", str(tmp_path / "r.md"),
                 "-q"]) == 0
    assert pebigrid.read(tmp_path / "g.vtu").dim == 3
    assert (tmp_path / "g.png").stat().st_size > 0
    assert "| cells |" in (tmp_path / "r.md").read_text()


CASE_FRACTURES = """\
[domain]
size = [6.0, 6.0, 6.0]

[grid]
builder = "fracture3d"
cell_size = 0.3

[[faults]]
name = "horizontal"
points = [[2, 2, 3.3], [5, 2, 3.3], [5, 4, 3.3], [2, 4, 3.3]]

[[faults]]
name = "vertical"
points = [[3, 1, 1], [3, 5, 1], [3, 5, 5], [3, 1, 5]]
"""


def test_fracture3d_case_builds_the_hierarchy(tmp_path):
    """builder = "fracture3d": intersecting fractures by the 0D-3D hierarchy (1.4.3)."""
    (tmp_path / "f.toml").write_text(CASE_FRACTURES)
    case = load_case(tmp_path / "f.toml")
    assert case.dim == 3
    G = build_case(case)
    assert G.kind == "volumeGrid3D"
    assert G.geometry.cell_volumes.sum() == pytest.approx(216.0, rel=1e-12)
    assert len(G.info["intersections"].lines) >= 1
    for k, x in ((0, 2), (1, 0)):        # the plane z = 3.3, then x = 3
        fc = G.geometry.face_centroids[G.face_constraint == k]
        assert np.allclose(fc[:, x], [3.3, 3.0][k], atol=1e-9)
    # wells are refused with a message naming the builder to use
    bad = CASE_FRACTURES + '\n[[wells]]\npoints = [[1, 1, 1], [2, 2, 2]]\n'
    (tmp_path / "w.toml").write_text(bad)
    with pytest.raises(PebigridError, match="composite_pebi_grid_3d"):
        build_case(load_case(tmp_path / "w.toml"))


def test_hierarchy_example_case_file():
    """examples/hierarchy_3d.toml: the chapter's three fractures of 1.4.3 (six lines)."""
    G = build_case(load_case(EXAMPLES / "hierarchy_3d.toml"))
    assert G.kind == "volumeGrid3D"
    assert len(G.info["intersections"].lines) == 6
    assert set(G.face_constraint[G.face_constraint >= 0].tolist()) == {0, 1, 2}
    assert G.geometry.cell_volumes.sum() == pytest.approx(216.0, rel=1e-12)


def test_2d_box_at_an_origin(tmp_path):
    from pebigrid.cases.casefile import build_case, parse_case

    data = {"domain": {"size": [1000.0, 500.0], "origin": [5.0e5, 6.2e6]},
            "grid": {"cell_size": 125.0, "builder": "composite"}}
    case = parse_case(data, folder=tmp_path)
    assert case.origin == (5.0e5, 6.2e6)
    assert np.allclose(case.boundary_polygon.min(axis=0), [5.0e5, 6.2e6])
    G = build_case(case)
    assert np.allclose(G.nodes.min(axis=0), [5.0e5, 6.2e6])
    assert G.geometry.cell_volumes.sum() == pytest.approx(5e5)
    bad = {"domain": {"boundary": [[0, 0], [1, 0], [0, 1]], "origin": [1.0, 2.0]},
           "grid": {"cell_size": 0.25}}
    with pytest.raises(PebigridError, match="domain.origin"):
        parse_case(bad, folder=tmp_path)


def test_size_function_tables_refine_near_points_and_lines(tmp_path):
    """``[[grid.size_function]]``: cells of ``size`` at a well or along a line, growing to
    cell_size over ``distance`` -- a size function without Python."""
    text = ('[domain]\nsize = [1000.0, 1000.0]\n[grid]\ncell_size = 50.0\n'
            '[[grid.size_function]]\npoints = [[300.0, 300.0]]\nsize = 10.0\n'
            'distance = 200.0\n'
            '[[grid.size_function]]\npoints = [[600.0, 100.0], [600.0, 900.0]]\n'
            'size = 20.0\ndistance = 100.0\n')
    (tmp_path / "c.toml").write_text(text)
    case = pebigrid.load_case(tmp_path / "c.toml")
    f = case.options["size_function"]
    np.testing.assert_allclose(f(np.array([[300.0, 300.0], [300.0, 400.0], [600.0, 500.0],
                                           [50.0, 950.0]])), [0.2, 0.6, 0.4, 1.0])
    G = pebigrid.build_case(case)
    vol = G.geometry.cell_volumes
    c = G.geometry.cell_centroids
    near = np.linalg.norm(c - [300.0, 300.0], axis=1) < 30
    far = np.linalg.norm(c - [100.0, 900.0], axis=1) < 100
    assert vol[near].mean() < 0.2 * vol[far].mean()
    (tmp_path / "bad.toml").write_text(text.replace("size = 10.0", "size = 80.0"))
    with pytest.raises(pebigrid.CaseFileError, match=r"size_function\[0\].size.*at most"):
        pebigrid.load_case(tmp_path / "bad.toml")
    (tmp_path / "bad2.toml").write_text(text.replace("distance = 200.0\n", ""))
    with pytest.raises(pebigrid.CaseFileError, match=r"size_function\[0\].distance"):
        pebigrid.load_case(tmp_path / "bad2.toml")


@pytest.mark.parametrize("builder", ["pebi", "composite", "composite3d", "fracture3d"])
def test_every_option_listed_as_known_is_accepted(builder):
    """The "known options" an unknown-option error lists are exactly what a case file
    takes (Python-function-only options are not listed)."""
    import inspect

    from pebigrid.cases.casefile import _builder_function, parse_case

    dim3 = builder in ("composite3d", "fracture3d")
    domain = {"size": [1.0, 1.0, 1.0] if dim3 else [1.0, 1.0]}
    with pytest.raises(pebigrid.CaseFileError, match="known options: ") as err:
        parse_case({"domain": domain, "grid": {"builder": builder, "cell_size": 0.2,
                                                "no_such_option": 1}})
    known = str(err.value).split("known options: ")[1].split(", ")
    params = inspect.signature(_builder_function(builder)).parameters
    samples = {"prot_d": 0.05, "fc_eps": 0.1, "cc_eps": 0.1, "max_cells": 10**6,
               "mlq_level_steps": [0.2], "mlq_max_level": 1, "seed": 1, "min_gamma": 0.01,
               "gamma_factors": [1.0, 1.0, 1.0], "max_iter": 3,
               "size_function": [{"points": [[0.5, 0.5]], "size": 0.1, "distance": 0.3}]}
    for name in known:
        default = params[name].default
        value = samples.get(name, default)
        assert value is not None, f"no sample value for {name}"
        grid = {"builder": builder, "cell_size": 0.2, name: value}
        if name == "mlq_level_steps":
            grid["mlq_max_level"] = 1
        case = parse_case({"domain": domain, "grid": grid})
        assert name in case.options
