"""The API reference and the changelog stay current."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pebigrid

ROOT = Path(__file__).resolve().parents[1]


def test_api_reference_is_up_to_date():
    spec = importlib.util.spec_from_file_location("build_api", ROOT / "docs" / "build_api.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert (ROOT / "docs" / "api.md").read_text() == mod.build(), \
        "docs/api.md is stale: run `python docs/build_api.py`"


def test_every_public_name_is_documented_and_in_the_changelog():
    api = (ROOT / "docs" / "api.md").read_text()
    changelog = (ROOT / "CHANGELOG.md").read_text()
    for name in pebigrid.__all__:
        if name.startswith("__") or name.endswith("Error") or name in ("Csr", "Geometry"):
            continue
        assert f"pebigrid.{name}" in api, name
        assert name in changelog, f"{name} is not mentioned in CHANGELOG.md"


def test_simulation_page_code_runs(capsys, tmp_path, monkeypatch):
    """The ten-line two-point solve of docs/simulation.md reproduces its linear field; the
    export examples run (in a scratch folder)."""
    monkeypatch.chdir(tmp_path)
    import re

    text = (ROOT / "docs" / "simulation.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks
    for code in blocks:
        exec(compile(code, "docs/simulation.md", "exec"), {})
    err = float(capsys.readouterr().out.split()[-1])
    assert err < 1e-6  # Pa, on a 1.4e6 Pa span
    assert (tmp_path / "MESH").exists() and (tmp_path / "grid_west.ex").exists()


def test_docstring_examples_run():
    """Every example in the package's docstrings gives the output it shows (they went
    stale unnoticed before this test: the suite did not run them)."""
    import doctest
    import importlib
    import pkgutil
    import warnings

    import pebigrid

    failed = []
    for info in pkgutil.walk_packages(pebigrid.__path__, "pebigrid."):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            module = importlib.import_module(info.name)
            result = doctest.testmod(module, report=False)
        if result.failed:
            failed.append((info.name, result.failed))
    assert not failed, failed


def test_every_module_is_an_attribute_after_import_pebigrid():
    """``pebigrid.io.supported_formats()`` as the README writes it, and every other module
    by its dotted name, works after a bare ``import pebigrid`` (a fresh interpreter: this
    test session has imported them all already)."""
    import pkgutil
    import subprocess
    import sys

    names = [m.name for m in pkgutil.walk_packages(pebigrid.__path__, "pebigrid.")
             if not any(part.startswith("_") for part in m.name.split("."))]
    assert "pebigrid.geomodel.raster" in names and "pebigrid.cases.casefile" in names
    code = ("import functools, pebigrid\n"
            "pebigrid.io.supported_formats()\n"
            f"for name in {names!r}:\n"
            "    functools.reduce(getattr, name.split('.')[1:], pebigrid)\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-2000:]
