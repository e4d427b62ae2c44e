"""The ``pebigrid`` command line: the only module of the package that prints or exits.

Usage::

    pebigrid --version
    pebigrid --help
    pebigrid demo [NAME] [-o OUT] [--plot PNG | --no-plot] [--cells N] [--seed S]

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
import time
import traceback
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
    from .examples import list_examples

    names = ", ".join(list_examples())
    p = sub.add_parser(
        "demo", parents=[common],
        help="build a clipped PEBI grid of a bundled example, write it and a picture",
        description=(
            "Build a clipped PEBI (Voronoi) grid of random sites in the boundary of a "
            "bundled example, write it to a grid file (format chosen by the extension: "
            ".vtu, .mat, .npz) and draw it to a PNG. The example's faults and wells are not "
            f"honoured yet. Examples: {names}."),
    )
    p.add_argument("name", nargs="?", default="branets", metavar="NAME",
                   help=f"bundled example ({names}; default: branets)")
    p.add_argument("-o", "--output", metavar="OUT",
                   help="grid file to write (default: NAME.vtu)")
    pic = p.add_mutually_exclusive_group()
    pic.add_argument("--plot", metavar="PNG", help="picture to write (default: NAME.png)")
    pic.add_argument("--no-plot", action="store_true", help="write no picture")
    p.add_argument("--cells", type=_positive_int, default=3000, metavar="N",
                   help="random sites drawn in the boundary's bounding box; those outside "
                        "the boundary are dropped, so the grid has fewer cells "
                        "(default: 3000)")
    p.add_argument("--seed", type=int, default=0, metavar="S",
                   help="seed of the random sites (default: 0)")
    p.set_defaults(func=_run_demo)


def _run_demo(args: argparse.Namespace) -> int:
    from .examples import demo_grid, load_example

    example = load_example(args.name)  # unknown name: PebigridError, before any work
    name = example["name"]
    out = _check_output(args.output or f"{name}.vtu", "grid file")
    _check_grid_format(out)
    png = None
    if not args.no_plot:
        png = _check_output(args.plot or f"{name}.png", "picture")
        _need_matplotlib("--plot")

    t0 = time.perf_counter()
    grid = demo_grid(name, args.cells, args.seed)
    t_build = time.perf_counter() - t0
    info = grid.info
    dropped = f"{int(info.get('num_sites_outside', 0))} sites outside the boundary dropped"
    if info.get("num_duplicate_sites", 0):
        dropped += f", {int(info['num_duplicate_sites'])} duplicate sites merged"
    _say(args, f"{name}: clipped PEBI grid of {args.cells} random sites (seed {args.seed}) "
               f"in {_seconds(t_build)}")
    _say(args, f"  cells {grid.num_cells}, faces {grid.num_faces}, nodes {grid.num_nodes}"
               f" ({dropped})")

    from .io import write

    t0 = time.perf_counter()
    write(grid, out)
    _say(args, f"  wrote {out} ({_seconds(time.perf_counter() - t0)})")
    if png is not None:
        from .plot import save_grid_png

        t0 = time.perf_counter()
        save_grid_png(grid, png, title=f"{name}: clipped PEBI grid, {grid.num_cells} cells")
        _say(args, f"  wrote {png} ({_seconds(time.perf_counter() - t0)})")
    return EXIT_OK


# --------------------------------------------------------------------------------- main
_COMMANDS: tuple[Callable[[Any, argparse.ArgumentParser], None], ...] = (_add_demo,)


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
