"""The ``pebigrid`` command line: the only module of the package that prints or exits.

Usage::

    pebigrid --version
    pebigrid --help
    pebigrid demo [NAME] [-o OUT] [--plot PNG | --no-plot] [--cells N] [--seed S]
    pebigrid build CASE [-o OUT] [--plot PNG] [--report REPORT] [--set KEY=VALUE ...]
    pebigrid example NAME [-o FILE]
    pebigrid info GRID
    pebigrid plot GRID -o PNG
    pebigrid convert IN OUT

Every command also takes ``-q`` (print nothing but errors) and ``--debug`` (tracebacks).
``CASE`` is a TOML (or ``.json``) case file, see :mod:`pebigrid.cases.casefile` and
``docs/case-files.md``; grid files are read and written by extension
(:func:`pebigrid.write`: ``.vtu``, ``.mat``, ``.npz``, TOUGH ``MESH``/``.mesh``, ``.uge``,
``.disv``; only the first three can be read back).

Every command is a subcommand with a ``_add_<name>(subparsers)`` function that registers its
arguments and sets ``func`` to a ``_run_<name>(args) -> int`` function; adding a command
(``build``, ``example``, ``info``, ``plot``, ``convert``) means writing that pair and
adding it to ``_COMMANDS``.  Run functions talk to the user through :func:`_say` (silenced
by ``-q``) and report bad input by raising :class:`~pebigrid.errors.PebigridError` (or
:class:`_UsageError`); :func:`main` turns exceptions into exit codes:

====  ==================================================================================
code  meaning
====  ==================================================================================
0     success
1     internal error (a bug): one line on stderr, the traceback with ``--debug``
2     bad input (arguments, files, geometry): one line on stderr, no traceback unless
      ``--debug``
130   interrupted (Ctrl-C)
====  ==================================================================================

Nothing heavy is imported at module level: ``pebigrid --help`` and ``pebigrid --version``
load neither numba, nor matplotlib, nor VTK; each command imports what it needs when it
runs.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import threading
import time
import traceback
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from . import __version__
from .errors import PebigridError

__all__ = ["main"]

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130

PROG = "pebigrid"


class _UsageError(Exception):
    """Bad command-line input; the message is printed as one line."""


class _Exit(Exception):
    """argparse finished early (``--help``, ``--version``) with this status."""

    def __init__(self, status: int) -> None:
        super().__init__(status)
        self.status = status


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser that raises instead of exiting, so :func:`main` returns a code."""

    def error(self, message: str) -> NoReturn:
        raise _UsageError(f"{self.prog}: error: {message} (see '{self.prog} --help')")

    def exit(self, status: int = 0, message: str | None = None) -> NoReturn:
        if message:
            sys.stderr.write(message)
        raise _Exit(status)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _say(args: argparse.Namespace, text: str) -> None:
    """Print a line of the command's report on stdout, unless ``-q``."""
    if not getattr(args, "quiet", False):
        print(text, flush=True)


def _warn(args: argparse.Namespace, caught: Sequence[Any], case: Any = None) -> None:
    """The warnings a build recorded, each once, as ``pebigrid: warning: ...`` lines on
    stderr (``demo`` and ``build`` alike), constraints named as in the case file, unless
    ``-q``."""
    from .cases.casefile import in_case_terms

    seen = set()
    for w in caught:
        text = _one_line(str(w.message))
        text = text if case is None else in_case_terms(text, case)
        if text not in seen and not getattr(args, "quiet", False):
            seen.add(text)
            print(f"{PROG}: warning: {text}", file=sys.stderr, flush=True)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _common_options() -> argparse.ArgumentParser:
    """Options accepted both before and after the subcommand (``-q``, ``--debug``)."""
    common = _Parser(add_help=False)
    common.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                        help="print nothing but errors")
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show the full traceback of any error")
    return common


# ------------------------------------------------------------------------------ helpers
def _check_output(path: str, what: str) -> Path:
    """Refuse, before any work is done, an output path whose folder does not exist."""
    p = Path(path)
    folder = p.parent
    if not folder.is_dir():
        raise PebigridError(f"cannot write {what} {str(p)!r}: folder {str(folder)!r} does "
                            f"not exist")
    if p.is_dir():
        raise PebigridError(f"cannot write {what} {str(p)!r}: it is a folder")
    return p


def _check_grid_format(path: Path) -> None:
    from .io import supported_formats

    known = supported_formats()
    if path.name in known or path.suffix.lower() in known:
        return
    what = f"extension {path.suffix!r}" if path.suffix else "no extension"
    raise PebigridError(f"cannot choose a file format for {str(path)!r} ({what}); expected "
                        f"one of {', '.join(known)}")


def _need_matplotlib(option: str) -> None:
    if importlib.util.find_spec("matplotlib") is None:
        raise PebigridError(f"{option} needs matplotlib: pip install 'pebigrid[plot]' "
                            f"(or pass --no-plot)")


def _seconds(t: float) -> str:
    return f"{t:.2f} s" if t < 10 else f"{t:.1f} s"


# --------------------------------------------------------------------------------- demo
def _add_demo(sub: Any, common: argparse.ArgumentParser) -> None:
    from .cases.examples import list_examples

    names = ", ".join(list_examples())
    p = sub.add_parser(
        "demo", parents=[common],
        help="build the grid of a bundled example (faults and wells traced), write it and "
             "a picture",
        description=(
            "Build the grid of a bundled worked example -- its faults traced by cell faces, "
            "its wells by cells, with the settings of `pebigrid example NAME` -- write it "
            "to a grid file (format chosen by the extension: .vtu, .mat, .npz) and draw it "
            "to a PNG. With --cells N, a clipped PEBI grid of N random sites in the "
            f"example's boundary instead (no faults). Examples: {names}."),
    )
    p.add_argument("name", nargs="?", default="branets", metavar="NAME",
                   help=f"bundled example ({names}; default: branets)")
    p.add_argument("-o", "--output", metavar="OUT",
                   help="grid file to write (default: NAME.vtu)")
    pic = p.add_mutually_exclusive_group()
    pic.add_argument("--plot", metavar="PNG", help="picture to write (default: NAME.png)")
    pic.add_argument("--no-plot", action="store_true", help="write no picture")
    p.add_argument("--cells", type=_positive_int, default=None, metavar="N",
                   help="instead: a clipped PEBI grid of N random sites drawn in the "
                        "boundary's bounding box (those outside are dropped)")
    p.add_argument("--seed", type=int, default=0, metavar="S",
                   help="seed of the random sites of --cells (default: 0)")
    p.set_defaults(func=_run_demo)


def _run_demo(args: argparse.Namespace) -> int:
    from .cases.examples import demo_grid, load_example

    example = load_example(args.name)  # unknown name: PebigridError, before any work
    name = example["name"]
    out = _check_output(args.output or f"{name}.vtu", "grid file")
    _check_grid_format(out)
    png = None
    if not args.no_plot:
        png = _check_output(args.plot or f"{name}.png", "picture")
        _need_matplotlib("--plot")

    _first_run(args, 2)
    t0 = time.perf_counter()
    if args.cells is None:
        from .cases.casefile import example_case, parse_case

        case = parse_case(example_case(name), source=f"example {name}")
        grid, caught, _ = _build_shown(args, case)
        t_build = time.perf_counter() - t0
        what = f"{BUILDER_NAMES.get(case.builder, case.builder)}, {len(case.faults)} faults"
        _say(args, f"{name}: {BUILDER_NAMES.get(case.builder, case.builder)} with "
                   f"{len(case.faults)} faults and {len(case.wells)} wells traced, cell size "
                   f"{case.cell_size:g}, in {_seconds(t_build)}")
        _say(args, f"  cells {grid.num_cells}, faces {grid.num_faces}, nodes "
                   f"{grid.num_nodes}; fault faces {int((grid.face_constraint >= 0).sum())}, "
                   f"well cells {int((grid.cell_constraint >= 0).sum())}")
        _warn(args, caught, case)
    else:
        grid = demo_grid(name, args.cells, args.seed)
        t_build = time.perf_counter() - t0
        what = "clipped PEBI grid"
        info = grid.info
        dropped = f"{int(info.get('num_sites_outside', 0))} sites outside the boundary dropped"
        if info.get("num_duplicate_sites", 0):
            dropped += f", {int(info['num_duplicate_sites'])} duplicate sites merged"
        _say(args, f"{name}: clipped PEBI grid of {args.cells} random sites (seed "
                   f"{args.seed}) in {_seconds(t_build)}")
        _say(args, f"  cells {grid.num_cells}, faces {grid.num_faces}, nodes "
                   f"{grid.num_nodes} ({dropped})")

    from .io import write

    t0 = time.perf_counter()
    write(grid, out)
    _say(args, f"  wrote {out} ({_seconds(time.perf_counter() - t0)})")
    if png is not None:
        from .plot.plot_2d import save_grid_png

        t0 = time.perf_counter()
        save_grid_png(grid, png, title=f"{name}: {what}, {grid.num_cells} cells")
        _say(args, f"  wrote {png} ({_seconds(time.perf_counter() - t0)})")
    return EXIT_OK


BUILDER_NAMES = {"pebi": "pebi_grid_2d", "composite": "composite_pebi_grid_2d"}


def _snake(kind: str) -> str:
    """A grid kind as pebigrid's function names spell it (``pebiGrid2D`` ->
    ``pebi_grid_2d``), so that ``demo`` and ``build`` name builders alike."""
    import re

    return re.sub(r"(?<=[a-z])(?=[A-Z0-9])|(?<=[0-9])(?=[A-Z][a-z])", "_", kind).lower()


# ------------------------------------------------------------------------ ensemble
def _add_ensemble(sub: Any, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser(
        "ensemble", parents=[common],
        help="grid many realisations of a case's [[fracture_sets]] (Dask)",
        description=(
            "Draw N realisations of the case's [[fracture_sets]] (realisation k: seed "
            "SeedSequence([S, k])), grid each in a process of its own, on a Dask "
            "LocalCluster of --workers processes or the scheduler at --scheduler, and "
            "write OUT/realisation_<k>.npz and OUT/results.csv (one row per realisation: "
            "seed, status, error, cells, time, cell shape). A rerun skips finished "
            "realisations; a failing one is recorded, never fatal."))
    p.add_argument("case", metavar="CASE", help="case file with [[fracture_sets]]")
    p.add_argument("--realisations", "-n", type=_positive_int, required=True, metavar="N")
    p.add_argument("--seed", type=int, default=0, metavar="S",
                   help="seed of the ensemble (default 0)")
    p.add_argument("-o", "--output", default="ensemble", metavar="DIR",
                   help="folder of the grids and results.csv (default: ensemble)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="a running Dask scheduler (tcp://host:8786); workers must see DIR")
    p.add_argument("--workers", type=_positive_int, default=None, metavar="K",
                   help="worker processes of the local cluster (default: CPU count; 1: "
                        "no Dask, one after the other)")
    p.add_argument("--timeout", type=float, default=None, metavar="SECONDS",
                   help="per realisation: stop it and record a timeout after this long")
    p.add_argument("--memory", type=_positive_int, default=None, metavar="MB",
                   help="per realisation: cap its memory (an error, not a dead machine)")
    p.add_argument("--retry-failed", action="store_true",
                   help="run again the realisations recorded as error or timeout")
    p.add_argument("--set", dest="overrides", action="append", type=_key_value, default=[],
                   metavar="KEY=VALUE", help="override a case-file value (as for build)")
    p.set_defaults(func=_run_ensemble)


def _run_ensemble(args: argparse.Namespace) -> int:
    from .cases.casefile import parse_value
    from .cases.ensemble import ensemble

    overrides = {k: parse_value(v) for k, v in args.overrides}
    t0 = time.perf_counter()
    live = _show_progress(args)
    counts: dict[str, int] = {}

    def progress(done: int, total: int, row: dict) -> None:
        counts[row["status"]] = counts.get(row["status"], 0) + 1
        text = (f"realisations {done}/{total} ({', '.join(f'{v} {k}' for k, v in counts.items())})"
                f" {time.perf_counter() - t0:6.1f} s")
        if live:
            sys.stderr.write(f"\r{text}\033[K")
            sys.stderr.flush()
        elif not getattr(args, "quiet", False):
            print(f"{PROG}: {text}", file=sys.stderr, flush=True)

    def dashboard(address: str) -> None:
        if not getattr(args, "quiet", False):
            print(f"{PROG}: Dask dashboard at {address}", file=sys.stderr, flush=True)

    import signal

    def stop(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt  # a batch system's time limit: stop as Ctrl-C does

    before = signal.signal(signal.SIGTERM, stop)
    try:
        rows = ensemble(args.case, args.realisations, seed=args.seed, out_dir=args.output,
                        overrides=overrides, scheduler=args.scheduler, workers=args.workers,
                        timeout=args.timeout, memory_mb=args.memory, progress=progress,
                        dashboard=dashboard, retry_failed=args.retry_failed)
    except KeyboardInterrupt:
        if live:
            sys.stderr.write("\n")
        print(f"{PROG}: {sum(counts.values())} realisation(s) done in this run are in "
              f"{Path(args.output) / 'results.csv'}; the same command again resumes",
              file=sys.stderr, flush=True)
        raise
    finally:
        signal.signal(signal.SIGTERM, before)
    if live:
        sys.stderr.write("\n")
    ok = sum(r["status"] == "ok" for r in rows)
    _say(args, f"{ok} of {len(rows)} realisations gridded in "
               f"{_seconds(time.perf_counter() - t0)}; table {Path(args.output) / 'results.csv'}")
    return EXIT_OK


# ------------------------------------------------------------------------- warm-up
def _add_warm_up(sub: Any, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser(
        "warm-up", parents=[common],
        help="compile the numerical kernels now (the first build does it otherwise)",
        description=(
            "Compile pebigrid's numba kernels into numba's on-disk cache by building a few "
            "small grids, stage by stage; later runs load them in a fraction of a second. "
            "The first build after an install does this by itself (with a note); run it "
            "ahead, e.g. in a container image, to keep that time out of the first build."))
    p.add_argument("--scope", choices=("2d", "3d", "all"), default="all",
                   help="which kernels: 2D builders, 3D builders, or all (default)")
    p.set_defaults(func=_run_warm_up)


def _run_warm_up(args: argparse.Namespace) -> int:
    scopes = ("2d", "3d") if args.scope == "all" else (args.scope,)
    t0 = time.perf_counter()
    _compile_kernels(args, scopes)
    _say(args, f"kernels compiled and cached in {_seconds(time.perf_counter() - t0)}")
    return EXIT_OK


def _compile_kernels(args: argparse.Namespace, scopes: Sequence[str]) -> None:
    """Run :func:`pebigrid.warmup.warm_up` for ``scopes``, naming each stage on stderr (a
    line per stage; on a terminal the line shows the elapsed time as it goes)."""
    from .warmup import warm_up

    quiet = getattr(args, "quiet", False)
    live = not quiet and sys.stderr.isatty()
    state = {"label": "", "t0": time.perf_counter()}
    stop = threading.Event()

    def tick() -> None:
        while not stop.wait(0.5):
            sys.stderr.write(f"\r{state['label']} {time.perf_counter() - state['t0']:5.1f} s"
                             "\033[K")
            sys.stderr.flush()

    def progress(name: str, k: int, n: int) -> None:
        if not quiet:
            if live:
                sys.stderr.write("\n" if k > 1 else "")
            state["label"] = f"  compiling [{k}/{n}] {name}"
            state["t0"] = time.perf_counter()
            if not live:
                print(state["label"], file=sys.stderr, flush=True)

    ticker = threading.Thread(target=tick, daemon=True) if live else None
    if ticker is not None:
        ticker.start()
    try:
        warm_up(scopes, progress)
    finally:
        stop.set()
        if ticker is not None:
            ticker.join()
            sys.stderr.write("\n")
            sys.stderr.flush()


def _first_run(args: argparse.Namespace, dim: int) -> None:
    """Before a build: when numba's cache lacks the kernels the build needs (the first run
    after an install), say so and compile them stage by stage (``pebigrid warm-up``)."""
    from .warmup import kernels_cached

    scopes = ("2d",) if dim == 2 else ("2d", "3d")
    cold = [s for s in scopes if kernels_cached(s) is False]
    if not cold:
        return
    if not getattr(args, "quiet", False):
        print(f"{PROG}: first run: compiling the {' and '.join(c.upper() for c in cold)} "
              "numerical kernels (numba) once, 20-60 s per scope; later runs load them "
              "from the cache ('pebigrid warm-up' does this ahead)",
              file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    _compile_kernels(args, cold)
    if not getattr(args, "quiet", False):
        print(f"{PROG}: kernels compiled and cached in {_seconds(time.perf_counter() - t0)}",
              file=sys.stderr, flush=True)


# ------------------------------------------------------------------------- progress
class _Progress:
    """``progress(stage, iteration, total)`` for :func:`~pebigrid.cases.casefile.build_case`.

    Records when each stage (``"background"``, ``"cvt"``) last reported, for the timings,
    and draws a bar on stderr when ``show`` (rich's if it is installed, else one line of
    our own).
    """

    _LABELS = {"background": "background smoothing", "cvt": "CVT"}

    def __init__(self, show: bool, log: bool = False) -> None:
        self.show = show
        self.log = log  # a plain line per stage (not on a terminal)
        self._stage = "working"
        self.last: dict[str, float] = {}
        self.iterations: dict[str, int] = {}
        self._rich: Any = None
        self._tasks: dict[str, Any] = {}
        self._line = False
        self._t0 = time.perf_counter()
        self._touched = self._t0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._ticker: threading.Thread | None = None
        if show:
            # steps without iterations (constraint sites, clipping a large grid) still show
            # that work goes on: elapsed time once nothing else was drawn for half a second
            self._ticker = threading.Thread(target=self._tick, daemon=True)
            self._ticker.start()
        if show and importlib.util.find_spec("rich") is not None:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
            )

            self._rich = Progress(TextColumn("{task.description}"), BarColumn(),
                                  MofNCompleteColumn(), TimeElapsedColumn(),
                                  console=Console(stderr=True), transient=True)
            self._rich.start()
            self._tasks["working"] = self._rich.add_task("working", total=None)

    def _tick(self) -> None:
        while not self._stop.wait(0.25):
            now = time.perf_counter()
            with self._lock:
                if self._rich is None and now - self._touched > 0.5:
                    sys.stderr.write(f"\r{self._stage:<40} {now - self._t0:6.1f} s\033[K")
                    sys.stderr.flush()
                    self._line = True

    def stage(self, name: str, count: int | None, unit: str = "") -> None:
        """A builder's step starts (:func:`pebigrid._stages.stage`): the label of the
        display on a terminal; elsewhere (a log, CI) a plain line on stderr."""
        label = name if count is None else f"{name} ({count:,}{' ' + unit if unit else ''})"
        with self._lock:
            self._stage = label
            self._touched = time.perf_counter()
            if self._rich is not None:
                self._rich.update(self._tasks["working"], description=label)
            elif self.log:
                print(f"{PROG}: [{time.perf_counter() - self._t0:6.1f} s] {label}",
                      file=sys.stderr, flush=True)

    def __call__(self, stage: str, iteration: int, total: int | None) -> None:
        self.last[stage] = time.perf_counter()
        self.iterations[stage] = iteration
        self._touched = self.last[stage]
        if not self.show:
            return
        with self._lock:
            self._draw(stage, iteration, total)

    def _draw(self, stage: str, iteration: int, total: int | None) -> None:
        label = self._LABELS.get(stage, stage)
        if self._rich is not None:
            if stage not in self._tasks:
                self._tasks[stage] = self._rich.add_task(f"{label} iterations", total=total)
            self._rich.update(self._tasks[stage], completed=iteration)
            return
        width = 30
        if total:
            done = min(width, int(width * iteration / total))
            bar = f"[{'#' * done}{'.' * (width - done)}] {iteration}/{total}"
        else:
            bar = f"{iteration}"
        sys.stderr.write(f"\r{label + ' iterations':<20} {bar}\033[K")
        sys.stderr.flush()
        self._line = True

    def close(self) -> None:
        self._stop.set()
        if self._ticker is not None:
            self._ticker.join()
            self._ticker = None
        if self._rich is not None:
            self._rich.stop()
            self._rich = None
        if self._line:
            sys.stderr.write("\r\033[K")
            sys.stderr.flush()
            self._line = False


def _show_progress(args: argparse.Namespace) -> bool:
    return not getattr(args, "quiet", False) and sys.stderr.isatty()


def _build_shown(args: argparse.Namespace, case: Any) -> tuple[Any, list, _Progress]:
    """:func:`~pebigrid.cases.casefile.build_case` (``layers=False``) with the progress
    display and the stage log, recording the warnings: ``(grid, warnings, progress)``."""
    from ._stages import listening
    from .cases.casefile import build_case

    progress = _Progress(_show_progress(args), log=_log_stages(args))
    try:
        with warnings.catch_warnings(record=True) as caught, listening(progress.stage):
            warnings.simplefilter("always")
            grid = build_case(case, progress=progress, layers=False)
    finally:
        progress.close()
    return grid, caught, progress


def _log_stages(args: argparse.Namespace) -> bool:
    """A plain line per build stage on stderr: when not on a terminal (a log file, CI), so
    that a long build is never silent there."""
    return not getattr(args, "quiet", False) and not sys.stderr.isatty()


# ---------------------------------------------------------------------------- build
_REPORT_SUFFIXES = (".md", ".markdown", ".html", ".htm")


def _key_value(text: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE (e.g. grid.cell_size=50), "
                                         f"got {text!r}")
    return key.strip(), value.strip()


def _add_build(sub: Any, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser(
        "build", parents=[common], help="build the grid of a case file",
        description=(
            "Build the grid a case file describes (TOML, or JSON for .json; see "
            "docs/case-files.md) and write it, a picture and a quality report. Options "
            "given here override the case's [output]; relative paths given here are "
            "relative to the current folder, those in the case file to its folder."))
    p.add_argument("case", metavar="CASE", help="case file (.toml or .json)")
    p.add_argument("-o", "--output", metavar="OUT",
                   help="grid file to write; the extension chooses the format (.vtu, .mat, "
                        ".npz, MESH or .mesh for TOUGH, .uge, .disv); a .vtu gets per-cell "
                        "quality fields unless [output.options] quality = false")
    p.add_argument("--plot", metavar="PNG", help="picture of the grid to write")
    p.add_argument("--report", metavar="REPORT",
                   help="quality report to write, Markdown (.md) or HTML (.html), with a "
                        "picture next to it")
    p.add_argument("--set", dest="overrides", action="append", type=_key_value, default=[],
                   metavar="KEY=VALUE",
                   help="override a key of the case file, e.g. --set grid.cell_size=50 "
                        "(the value is read as TOML; repeatable)")
    p.set_defaults(func=_run_build)


def _output_paths(args: argparse.Namespace, case: Any) -> tuple[Path | None, ...]:
    out = Path(args.output) if args.output else case.output_file
    png = Path(args.plot) if args.plot else case.plot
    report = Path(args.report) if args.report else case.report
    if out is not None:
        _check_output(str(out), "grid file")
        _check_grid_format(out)
    if png is not None:
        _check_output(str(png), "picture")
    if report is not None:
        _check_output(str(report), "report")
        if report.suffix.lower() not in _REPORT_SUFFIXES:
            raise PebigridError(f"cannot choose a report format for {str(report)!r}; "
                                f"expected .md or .html")
    if png is not None or report is not None:
        _need_matplotlib("--plot" if png is not None else "--report")
    return out, png, report


def _run_build(args: argparse.Namespace) -> int:
    import warnings

    from .cases.casefile import layer_case, load_case, parse_value, realise

    t0 = time.perf_counter()
    overrides = {k: parse_value(v) for k, v in args.overrides}
    case = realise(load_case(args.case, overrides), 0)  # [[fracture_sets]]: realisation 0
    out, png, report = _output_paths(args, case)
    if out is not None:  # a writer option it does not take: said now, not after the build
        from .io import check_write_options

        try:
            check_write_options(out, case.write_options)
        except TypeError as e:
            raise PebigridError(f"{case.source}: output.options: {e}") from None
    timings: list[tuple[str, float]] = [("read case file", time.perf_counter() - t0)]
    t0 = time.perf_counter()
    _first_run(args, case.dim)
    if time.perf_counter() - t0 > 0.5:
        timings.append(("compile kernels (first run)", time.perf_counter() - t0))

    t0 = time.perf_counter()
    grid_2d, caught, progress = _build_shown(args, case)
    t_end = time.perf_counter()
    start = t0
    for stage, label in (("background", "sites and background smoothing"),
                         ("cvt", "CVT optimisation")):
        if stage in progress.last:
            n = progress.iterations[stage]
            timings.append((f"{label} ({n} iterations)", progress.last[stage] - start))
            start = progress.last[stage]
    timings.append(("clipped PEBI grid and labels" if start > t0 else "build",
                    t_end - start))
    grid = grid_2d
    if case.layers is not None:
        t1 = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught_layers:
            warnings.simplefilter("always")
            grid = layer_case(case, grid_2d)
        caught += caught_layers
        t_layers = time.perf_counter() - t1
        what = ["layers"] + (["erosion"] if case.layers.erode_top is not None or
                             case.layers.erode_bottom is not None else []) + \
            (["folding"] if case.layers.fold else [])
        timings.append((" and ".join([", ".join(what[:-1]), what[-1]] if len(what) > 1
                                     else what), t_layers))
        t_end += t_layers
    timings.append(("build (total)", t_end - t0))
    _warn(args, caught, case)

    name = case.title or Path(case.source).name
    _say(args, f"{name}: {_snake(grid.kind)} grid in {_seconds(t_end - t0)}")
    if grid.dim == 3 and case.layers is not None:
        _say(args, f"  areal grid: cells {grid_2d.num_cells}; {case.layers.num_layers} layers")
    _say(args, f"  cells {grid.num_cells}, faces {grid.num_faces}, nodes {grid.num_nodes}"
               f" ({len(case.faults)} face constraints, {len(case.wells)} cell constraints)")
    if out is not None:
        from .io import write

        options = dict(case.write_options)
        if out.suffix.lower() == ".vtu":  # per-cell quality fields unless quality = false
            options.setdefault("quality", True)
        if out.suffix.lower() == ".disv" and grid.dim == 3 and grid_2d is not None \
                and grid.num_cells != grid_2d.num_cells * case.layers.num_layers:
            options.setdefault("areal", grid_2d)  # eroded: removed cells inactive
        t0 = time.perf_counter()
        try:
            write(grid, out, **options)
        except TypeError as e:
            if not case.write_options:
                raise
            raise PebigridError(f"{case.source}: output.options: {e}") from None
        timings.append((f"write {out.name}", time.perf_counter() - t0))
        _say(args, f"  wrote {out} ({_seconds(timings[-1][1])})")
    if case.wells_file is not None:
        from .flow import well_completions, write_completions_csv

        t0 = time.perf_counter()
        write_completions_csv(well_completions(grid), case.wells_file, grid)
        timings.append((f"wells {case.wells_file.name}", time.perf_counter() - t0))
        _say(args, f"  wrote {case.wells_file} ({_seconds(timings[-1][1])})")
    if png is not None:
        t0 = time.perf_counter()
        _save_png(grid, png, name)
        timings.append((f"picture {png.name}", time.perf_counter() - t0))
        _say(args, f"  wrote {png} ({_seconds(timings[-1][1])})")
    if report is not None:
        picture = png if png is not None and png.parent.resolve() == \
            report.parent.resolve() else report.with_suffix(".png")
        if picture != png:
            t0 = time.perf_counter()
            _save_png(grid, picture, name)
            timings.append((f"picture {picture.name}", time.perf_counter() - t0))
        from .cases.casefile import in_case_terms

        warned = list(dict.fromkeys(in_case_terms(_one_line(str(w.message)), case)
                                    for w in caught))
        _write_report(report, case, grid, picture, timings, grid_2d, warned)
        _say(args, f"  wrote {report}")
    if out is None and png is None and report is None:
        _say(args, "  (nothing written: give -o OUT, --plot or --report, or an [output] "
                   "section)")
    return EXIT_OK


def _save_png(grid: Any, path: Path, name: str) -> None:
    title = f"{name}: {grid.kind}, {grid.num_cells} cells"
    if grid.dim == 3:  # pyvista if installed, else matplotlib
        from .plot.plot_3d import save_grid_3d_png

        save_grid_3d_png(grid, path, title=title)
        return
    from .plot.plot_2d import save_grid_png

    save_grid_png(grid, path, title=title)


# --------------------------------------------------------------------------- report
def _fmt(v: Any) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, (bool, str)):
        return str(v)
    if isinstance(v, (int,)) or (hasattr(v, "dtype") and getattr(v, "dtype").kind in "iu"):
        return str(int(v))
    return f"{float(v):.4g}"


def _layers_table(case: Any, grid: Any, grid_2d: Any) -> list[list[str]]:
    import numpy as np

    spec = case.layers
    t = spec.thickness
    z = grid.nodes[:, 2]
    layer = grid.cell_layer
    per_layer = np.bincount(layer[layer >= 0], minlength=spec.num_layers)
    rows = [["areal cells", _fmt(grid_2d.num_cells)],
            ["layers", _fmt(spec.num_layers)],
            ["layer thickness [m]", _fmt(float(t[0])) if np.all(t == t[0]) else
             f"{_fmt(float(t.min()))} .. {_fmt(float(t.max()))}"],
            ["z_top, total thickness [m]", f"{_fmt(spec.z_top)}, {_fmt(float(t.sum()))}"],
            ["depth range of the nodes [m]", f"{_fmt(float(z.min()))} .. "
                                             f"{_fmt(float(z.max()))}"],
            ["cells per layer", f"{_fmt(int(per_layer.min()))} .. "
                                f"{_fmt(int(per_layer.max()))}"]]
    if "compartment" in grid.info:
        rows.append(["compartments", _fmt(int(np.max(grid.info["compartment"])) + 1)])
        for k in ("eroded_top", "eroded_bottom"):
            v = grid.info.get(k)
            if v is not None:
                rows.append([f"{k.replace('_', ' ')} (per compartment)",
                             ", ".join(str(int(x)) for x in v)])
    rows.append(["fold", "none" if spec.fold is None else
                 f"{spec.fold}, amplitude {_fmt(spec.fold_amplitude)} m"])
    return rows


def _fmt_point(xy) -> str:
    return "(" + ", ".join(f"{v:.6g}" for v in xy) + ")" if len(xy) else "n/a"


def _report_tables(case: Any, grid: Any, timings: list[tuple[str, float]],
                   grid_2d: Any = None) -> list[tuple[str, list[str], list[list[str]]]]:
    """(title, header, rows) of every table of the report.

    For a layered grid (``grid.dim == 3``), conformity and well offsets are measured on
    the areal grid ``grid_2d`` (every layer repeats its faces and labels), and a table of
    the layers is added.
    """
    import math

    import numpy as np

    from .checks.metrics import quality

    t0 = time.perf_counter()
    q = quality(grid)
    summary = [
        ["cells", _fmt(q.num_cells)], ["faces", _fmt(q.num_faces)],
        ["nodes", _fmt(q.num_nodes)],
        ["face-length ratio (longest / shortest)", _fmt(q.face_area_ratio)],
        ["min_relative_face_area (shortest face / sqrt(cell area))",
         _fmt(q.min_relative_face_area)],
        ["max orthogonality angle [deg]",
         _fmt(None if q.max_orthogonality_angle is None
              else math.degrees(q.max_orthogonality_angle))],
        ["max bisector offset", _fmt(q.max_bisector_offset)],
        ["TPFA linear-pressure error at sites", _fmt(q.tpfa_site_error)],
        ["TPFA linear-pressure error at centroids", _fmt(q.tpfa_centroid_error)],
        ["max cell elongation (diameter^d / volume; regular hexagon or cube = 1), at",
         f"{_fmt(q.max_elongation)} at {_fmt_point(q.worst_elongation_at)}"],
        ["cells with elongation > 5", _fmt(q.num_elongated_cells)],
        ["max neighbour volume ratio, at",
         f"{_fmt(q.max_neighbour_volume_ratio)} at {_fmt_point(q.worst_neighbour_ratio_at)}"],
        ["smallest cell / cell_size^d", _fmt(q.min_cell_volume_relative)],
        ["non-convex cells", _fmt(q.num_nonconvex_cells)],
    ]
    from .checks.metrics import METRIC_MEANINGS, attention

    flags = attention(q)
    if flags:  # the values a reservoir engineer should look at, first
        rows = [[k, _fmt(getattr(q, k)), v] for k, v in flags.items()]
        tables = [("Attention", ["metric", "value", "why"], rows)]
    else:
        tables = []
    tables.append(("Grid", ["metric", "value"], summary))
    # a layered grid is judged on its areal grid; a 3D grid of 3D constraints is not
    # (yet): its fault faces are checked on their planes by the builder itself
    areal = grid if grid.dim == 2 else (grid_2d if grid_2d is not None and
                                        grid_2d.dim == 2 else None)
    note = "" if grid.dim == 2 else " (areal grid; every layer repeats its {})"
    if grid.dim == 3 and grid_2d is not None and case.layers is not None:
        tables.append(("Layers", ["metric", "value"], _layers_table(case, grid, grid_2d)))
    if case.faults and areal is not None:
        from .checks.conformity import face_conformity_2d

        c = face_conformity_2d(areal, case.faults, boundary=case.boundary_polygon)
        rows = [[str(i), case.fault_names[i], _fmt(int(c.num_faces[i])),
                 _fmt(float(c.length[i])), f"{float(c.fraction[i]):.6f}",
                 _fmt(float(c.max_offset[i]))] for i in range(len(case.faults))]
        tables.append((f"Conformity per face constraint{note.format('faces')}",
                       ["#", "name", "faces", "length inside", "covered fraction",
                        "max offset / diameter"], rows))
    if case.wells and areal is not None:
        from .checks.conformity import well_cell_offsets

        w = well_cell_offsets(areal, case.wells)
        cols = ["#", "name", "cells", "median offset", "max offset",
                "max offset / cell size"]
        rows = [[str(i), case.well_names[i], _fmt(int(w.num_cells[i])),
                 _fmt(float(w.median_offset[i])), _fmt(float(w.max_offset[i])),
                 _fmt(float(w.max_ratio[i]))] for i in range(len(case.wells))]
        if grid.dim == 3:
            cc = grid.cell_constraint
            n3 = np.bincount(cc[cc >= 0], minlength=len(case.wells))
            cols.insert(3, "3D cells")
            for i, r in enumerate(rows):
                r.insert(3, _fmt(int(n3[i])))
        tables.append((f"Well-cell centroid offsets{note.format('cells')}", cols, rows))
    timings = [*timings, ("quality, conformity, well offsets", time.perf_counter() - t0)]
    tables.append(("Timings", ["step", "time [s]"], [[k, f"{v:.3f}"] for k, v in timings]))
    tables.append(("Full quality report (pebigrid.quality)", ["metric", "value", "meaning"],
                   [[k, v + (" (!)" if k in flags else ""), METRIC_MEANINGS.get(k, "")]
                    for k, v in q._rows()]))
    return tables


#: report columns of text (left-aligned in Markdown); the others hold numbers
_TEXT_COLUMNS = ("metric", "step", "name", "why", "meaning", "warning")


def _write_report(path: Path, case: Any, grid: Any, picture: Path,
                  timings: list[tuple[str, float]], grid_2d: Any = None,
                  warned: Sequence[str] = ()) -> None:
    import html

    tables = _report_tables(case, grid, timings, grid_2d)
    if warned:  # what the build said, as the terminal showed it
        tables.insert(0, ("Warnings of the build", ["#", "warning"],
                          [[str(i + 1), w] for i, w in enumerate(warned)]))
    title = f"pebigrid report: {case.title or Path(case.source).name}"
    rel = os.path.relpath(picture, path.parent)
    src = f"case file `{case.source}`, builder `{case.builder}`, cell size {case.cell_size}"
    if path.suffix.lower() in (".html", ".htm"):
        e = html.escape
        parts = ["<!DOCTYPE html>", "<html><head><meta charset=\"utf-8\">",
                 f"<title>{e(title)}</title>",
                 "<style>body{font-family:sans-serif;max-width:60em;margin:auto}"
                 "table{border-collapse:collapse}td,th{border:1px solid #aaa;"
                 "padding:2px 8px}td{text-align:right}</style></head><body>",
                 f"<h1>{e(title)}</h1>", f"<p>{e(src.replace('`', ''))}</p>",
                 f"<p><img src=\"{_data_uri(picture) or e(rel)}\" alt=\"grid\" "
                 f"style=\"max-width:100%\"></p>"]
        for head, cols, rows in tables:
            parts.append(f"<h2>{e(head)}</h2><table><tr>" +
                         "".join(f"<th>{e(c)}</th>" for c in cols) + "</tr>")
            parts += ["<tr>" + "".join(f"<td>{e(v)}</td>" for v in r) + "</tr>"
                      for r in rows]
            parts.append("</table>")
        parts.append("</body></html>")
        text = "\n".join(parts) + "\n"
    else:
        lines = [f"# {title}", "", src, "", f"![grid]({rel})", ""]
        for head, cols, rows in tables:
            lines += [f"## {head}", "", "| " + " | ".join(cols) + " |",
                      "|" + "|".join("---" if c in _TEXT_COLUMNS else "---:"
                                     for c in cols) + "|"]
            lines += ["| " + " | ".join(v.replace("|", "\\|") for v in r) + " |"
                      for r in rows]
            lines.append("")
        text = "\n".join(lines)
    path.write_text(text, encoding="utf-8")


def _data_uri(picture: Path) -> str:
    """The PNG as a ``data:`` URI, so that an HTML report is one self-contained file."""
    import base64

    try:
        return "data:image/png;base64," + base64.b64encode(picture.read_bytes()).decode()
    except OSError:
        return ""


# -------------------------------------------------------------------------- example
def _add_example(sub: Any, common: argparse.ArgumentParser) -> None:
    from .cases.examples import list_examples

    names = ", ".join(list_examples())
    p = sub.add_parser(
        "example", parents=[common], help="write a ready case file of a bundled example",
        description=(
            "Write a self-contained case file (TOML; JSON if FILE ends in .json) of a "
            "bundled example, with its data inline, to stdout or FILE; then run "
            f"'pebigrid build FILE'. Examples: {names}."))
    p.add_argument("name", metavar="NAME", help=f"bundled example ({names})")
    p.add_argument("-o", "--output", metavar="FILE", help="case file to write (default: stdout)")
    p.set_defaults(func=_run_example)


def _run_example(args: argparse.Namespace) -> int:
    import json

    from .cases.casefile import case_to_toml, example_case
    from .cases.examples import load_example

    ex = load_example(args.name)
    case = example_case(ex["name"])
    out = _check_output(args.output, "case file") if args.output else None
    if out is not None and out.suffix.lower() == ".json":
        text = json.dumps(case, indent=1) + "\n"
    else:
        header = (f"pebigrid case file: bundled example {ex['name']!r} ({ex['dataset']})\n"
                  f"Data: {ex['origin']}\n"
                  f"Run: pebigrid build {out.name if out else 'CASE.toml'}"
                  f"  (keys: docs/case-files.md)")
        text = case_to_toml(case, header=header)
    if out is None:
        sys.stdout.write(text)
        sys.stdout.flush()
    else:
        out.write_text(text, encoding="utf-8")
        _say(args, f"wrote {out}")
    return EXIT_OK


# ----------------------------------------------------------------- info, plot, convert
def _read_grid(path: str) -> Any:
    from .io import read

    p = Path(path)
    if not p.exists():
        raise PebigridError(f"cannot read grid file {path!r}: no such file")
    return read(p)


def _add_info(sub: Any, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser("info", parents=[common],
                       help="counts, bounding box and quality table of a grid file",
                       description="Print the counts, bounding box, constraint labels and "
                                   "the quality table (pebigrid.quality) of a grid file "
                                   "(.vtu, .mat, .npz).")
    p.add_argument("grid", metavar="GRID", help="grid file")
    p.set_defaults(func=_run_info)


def _run_info(args: argparse.Namespace) -> int:
    import numpy as np

    from .checks.metrics import quality

    grid = _read_grid(args.grid)
    _say(args, f"{args.grid}: {grid.dim}D grid ({grid.kind})")
    _say(args, f"  cells {grid.num_cells}, faces {grid.num_faces}, nodes {grid.num_nodes}")
    if grid.num_nodes:
        lo, hi = grid.nodes.min(axis=0), grid.nodes.max(axis=0)
        box = " x ".join(f"[{a:.6g}, {b:.6g}]" for a, b in zip(lo, hi))
        _say(args, f"  bounding box {box}")
    fc = grid.face_constraint
    cc = grid.cell_constraint
    _say(args, f"  face constraints {len(np.unique(fc[fc >= 0]))} "
               f"({int((fc >= 0).sum())} faces), cell constraints "
               f"{len(np.unique(cc[cc >= 0]))} ({int((cc >= 0).sum())} cells)")
    layer = grid.cell_layer
    if np.any(layer >= 0):
        per = np.bincount(layer[layer >= 0])
        unlayered = int((layer < 0).sum())
        extra = f", {unlayered} cells in no layer" if unlayered else ""
        _say(args, f"  layers {per.size} ({int(per.min())} .. {int(per.max())} cells per "
                   f"layer{extra})")
    _say(args, "")
    _say(args, quality(grid).to_markdown())
    return EXIT_OK


def _add_plot(sub: Any, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser("plot", parents=[common], help="draw a grid file to a PNG",
                       description="Draw a grid file (.vtu, .mat, .npz) to a PNG: in 2D "
                                   "faults in red and well cells filled; in 3D the outer "
                                   "surface, fault faces and well cells "
                                   "(pebigrid.plot_grid_3d).")
    p.add_argument("grid", metavar="GRID", help="grid file")
    p.add_argument("-o", "--output", metavar="PNG", required=True, help="picture to write")
    p.set_defaults(func=_run_plot)


def _run_plot(args: argparse.Namespace) -> int:
    png = _check_output(args.output, "picture")
    _need_matplotlib("plot")
    grid = _read_grid(args.grid)
    _save_png(grid, png, Path(args.grid).name)
    _say(args, f"wrote {png}")
    return EXIT_OK


def _add_convert(sub: Any, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser("convert", parents=[common], help="convert a grid file to another format",
                       description="Read a grid file (.vtu, .mat, .npz) and write it in the "
                                   "format OUT's extension names (.vtu, .mat, .npz, MESH or "
                                   ".mesh for TOUGH, .uge, .disv).")
    p.add_argument("input", metavar="IN", help="grid file to read")
    p.add_argument("output", metavar="OUT", help="grid file to write")
    p.set_defaults(func=_run_convert)


def _run_convert(args: argparse.Namespace) -> int:
    from .io import write

    out = _check_output(args.output, "grid file")
    _check_grid_format(out)
    grid = _read_grid(args.input)
    write(grid, out)
    _say(args, f"wrote {out} ({grid.num_cells} cells)")
    return EXIT_OK


# --------------------------------------------------------------------------------- main
_COMMANDS: tuple[Callable[[Any, argparse.ArgumentParser], None], ...] = (
    _add_demo, _add_build, _add_example, _add_info, _add_plot, _add_convert, _add_warm_up,
    _add_ensemble)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``pebigrid`` command (subcommands included)."""
    common = _common_options()
    parser = _Parser(
        prog=PROG, parents=[common],
        description="Build PEBI (Voronoi) grids for reservoir simulation.",
        epilog=("exit codes: 0 success, 1 internal error, 2 bad input. "
                "Run 'pebigrid COMMAND --help' for the options of a command."),
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for add in _COMMANDS:
        add(sub, common)
    return parser


def _report(message: str, exc: BaseException, debug: bool) -> None:
    """One line on stderr; before it, with ``--debug``, the traceback of ``exc``."""
    if debug:
        traceback.print_exception(type(exc), exc, exc.__traceback__, file=sys.stderr)
    print(_one_line(message), file=sys.stderr, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``pebigrid`` command line.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments after the program name (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit code: 0 success, 1 internal error, 2 bad input, 130 interrupted.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(None if argv is None else list(argv))
    except _Exit as e:
        return e.status
    except _UsageError as e:
        print(_one_line(str(e)), file=sys.stderr, flush=True)
        return EXIT_USAGE
    if getattr(args, "func", None) is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    debug = bool(getattr(args, "debug", False))
    try:
        return int(args.func(args))
    except (_UsageError, PebigridError) as e:
        _report(f"{PROG}: error: {e}", e, debug)
        return EXIT_USAGE
    except BrokenPipeError:  # `pebigrid info GRID | head`: the reader left; not an error
        try:
            sys.stdout = open(os.devnull, "w")  # no second error when Python flushes
        except OSError:  # pragma: no cover
            pass
        return EXIT_OK
    except OSError as e:  # files the user named: missing, unwritable, a folder, ...
        where = f" {os.fsdecode(e.filename)!r}" if e.filename is not None else ""
        _report(f"{PROG}: error: cannot access{where}: {e.strerror or e}", e, debug)
        return EXIT_USAGE
    except KeyboardInterrupt as e:
        _report(f"{PROG}: interrupted", e, debug)
        return EXIT_INTERRUPTED
    except Exception as e:  # a bug: say so in one line, keep the traceback for --debug
        hint = "" if debug else " (rerun with --debug for the traceback)"
        _report(f"{PROG}: internal error{hint}: {type(e).__name__}: {e}", e, debug)
        return EXIT_INTERNAL

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
