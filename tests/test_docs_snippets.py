"""Every code snippet of the docs runs: Python blocks, ``pebigrid`` and ``python
examples/...`` command lines, and the complete case files of the case-file reference.

(README's Python blocks run in test_cli.py, docs/simulation.md's in test_docs.py; this
module runs the rest and checks that no page is left out.)"""

from __future__ import annotations

import contextlib
import io
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from pebigrid.cli import main

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
ELSEWHERE = {"README.md", "simulation.md"}  # their Python blocks run in other tests


def blocks(page: Path, *langs: str) -> list[str]:
    text = page.read_text("utf-8")
    return [m.group(2) for m in re.finditer(r"^```(\w*)\n(.*?)^```", text, re.M | re.S)
            if m.group(1) in langs]


def command_lines(page: Path) -> list[str]:
    """The runnable ``pebigrid ...`` / ``python examples/...`` lines of shell blocks
    (synopses with ``[OPTIONS]`` or CAPITAL placeholders, installs and pytest excluded)."""
    out = []
    for body in blocks(page, "sh", "text", "bash", "console"):
        for line in body.splitlines():
            line = line.split("  #")[0].strip()
            for part in (p.strip() for p in line.split("&&")):
                if not (part.startswith("pebigrid ") or part.startswith("python examples/")):
                    continue
                if re.search(r"\[[A-Z-]|\b[A-Z]{3,}\b(?!\.)", part.replace("MESH", "")):
                    continue  # a synopsis: pebigrid build CASE [-o OUT]
                out.append(part)
    return out


PYTHON_PAGES = [p for p in PAGES if blocks(p, "python") and p.name not in ELSEWHERE]
COMMAND_PAGES = [p for p in PAGES if command_lines(p)]


def test_every_page_with_snippets_is_covered():
    with_python = {p.name for p in PAGES if blocks(p, "python")}
    assert with_python <= ELSEWHERE | {p.name for p in PYTHON_PAGES}
    assert "quickstart.md" in {p.name for p in PYTHON_PAGES}
    assert {"quickstart.md", "case-files.md"} <= {p.name for p in COMMAND_PAGES}


@pytest.mark.slow
@pytest.mark.parametrize("page", PYTHON_PAGES, ids=lambda p: p.name)
def test_python_snippets_run(page, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": page.stem}  # one session per page, as a reader runs them
    for body in blocks(page, "python"):
        exec(compile(body, str(page), "exec"), namespace)
    capsys.readouterr()


@pytest.mark.slow
@pytest.mark.parametrize("page", COMMAND_PAGES, ids=lambda p: p.name)
def test_command_lines_run(page, tmp_path, monkeypatch, capsys):
    """Each command line, in order, in a scratch folder that has the repository's
    ``examples/`` (``cmd > file`` writes the command's output to the file)."""
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    monkeypatch.chdir(tmp_path)
    for line in command_lines(page):
        target = None
        if ">" in line:
            line, target = (s.strip() for s in line.split(">", 1))
        argv = shlex.split(line)
        if argv[0] == "python":
            run = subprocess.run([sys.executable, *argv[1:]], capture_output=True,
                                 text=True, timeout=600)
            assert run.returncode == 0, f"{line}: {run.stderr[-2000:]}"
            continue
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            code = main(argv[1:])
        assert code == 0, f"{page.name}: {line}: exit {code}: {capsys.readouterr().err}"
        if target:
            (tmp_path / target).write_text(out.getvalue())


def _complete_cases() -> list[tuple[str, str]]:
    page = ROOT / "docs" / "case-files.md"
    return [(f"case{k}", body) for k, body in enumerate(blocks(page, "toml"))
            if "[domain]" in body and "[grid]" in body]


def test_case_file_reference_has_complete_cases():
    assert len(_complete_cases()) >= 3


@pytest.mark.slow
@pytest.mark.parametrize("name, body", _complete_cases(), ids=[n for n, _ in _complete_cases()])
def test_case_file_snippets_build(name, body, tmp_path):
    import pebigrid

    tomllib.loads(body)  # valid TOML as written
    path = tmp_path / f"{name}.toml"
    path.write_text(body)
    case = pebigrid.load_case(path)
    G = pebigrid.build_case(case)
    assert G.num_cells > 0
