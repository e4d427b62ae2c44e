"""Benchmark: the README's first command on a fresh install -- how long the demo takes when
numba's cache holds no compiled kernel, and what the user reads meanwhile (issue 16).

Run on demand (not part of the test suite)::

    python benchmarks/bench_first_run.py              # empty cache, then warm, 2D demo
    python benchmarks/bench_first_run.py --3d         # and a 3D case file
    python benchmarks/bench_first_run.py --fresh-venv # also: a new venv, pip install ".[test]"

Each run is ``pebigrid demo branets -o branets.vtu --plot branets.png`` (the README's
first command after ``pip install``) in a subprocess with ``NUMBA_CACHE_DIR`` pointing to
an empty folder: exactly the state of a fresh install, whose ``__pycache__`` holds no
kernels.  Printed: the cold run's wall time, the warm run's (the same command again), their
ratio, whether the first-run note appeared on stderr, and the stages it named.  The
baseline of the same run is scipy's Delaunay of 2e5 random points, in us per point: the
machine's speed, to set the figures against those of other machines (NOTES.md: 8 us per
point on the reference machine).

``--fresh-venv`` first builds a virtual environment in a temporary folder and installs the
checkout into it (``pip install ".[test]"``, non-editable, what the README's first
command installs); the demo then runs from that venv.  That needs network access to PyPI and a few minutes.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def delaunay_us_per_point(n: int = 200_000) -> float:
    import numpy as np
    from scipy.spatial import Delaunay

    pts = np.random.default_rng(0).random((n, 2))
    best = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        Delaunay(pts)
        best = min(best, time.perf_counter() - t)
    return best / n * 1e6


def run(cmd: list[str], cache: Path, cwd: Path) -> tuple[float, str, str]:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), MPLBACKEND="Agg")
    t = time.perf_counter()
    p = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}):\n{p.stderr[-3000:]}")
    return dt, p.stdout, p.stderr


def fresh_venv(where: Path) -> Path:
    subprocess.run([sys.executable, "-m", "venv", str(where)], check=True)
    py = where / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--upgrade", "pip"], check=True)
    t = time.perf_counter()
    # what the README's first command installs (the demo's --plot needs matplotlib)
    subprocess.run([str(py), "-m", "pip", "install", "-q", f"{ROOT}[test]"], check=True)
    print(f"pip install '.[test]' into a new venv: {time.perf_counter() - t:.1f} s")
    return where / "bin" / "pebigrid"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--3d", dest="three_d", action="store_true",
                    help="also time examples/multilateral_well_3d.toml cold and warm")
    ap.add_argument("--fresh-venv", action="store_true",
                    help="install the checkout into a new venv first and run from there")
    args = ap.parse_args()

    base = delaunay_us_per_point()
    print(f"baseline: scipy Delaunay of 2e5 points, {base:.1f} us/point "
          f"(reference machine of NOTES.md: 8 us/point; factor {base / 8:.2f})")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        exe = fresh_venv(tmp / "venv") if args.fresh_venv else \
            Path(sys.executable).with_name("pebigrid")
        cases = [("demo branets (2D)", [str(exe), "demo", "branets", "-o", "branets.vtu",
                                        "--plot", "branets.png"])]
        if args.three_d:
            cases.append(("multilateral well (3D)",
                          [str(exe), "build", str(ROOT / "examples" /
                                                  "multilateral_well_3d.toml"),
                           "-o", "ml.vtu", "--plot", "ml.png"]))
        cache = tmp / "numba-cache"
        cache.mkdir()
        print(f"{'case':<24} {'cold [s]':>9} {'warm [s]':>9} {'cold/warm':>9} "
              f"{'cold, reference machine [s]':>28}  note on stderr")
        for label, cmd in cases:
            cold, _, err = run(cmd, cache, tmp)
            warm, _, err_warm = run(cmd, cache, tmp)
            note = "first run: compiling" in err
            stages = [line.strip() for line in err.splitlines() if "compiling [" in line]
            print(f"{label:<24} {cold:9.1f} {warm:9.1f} {cold / warm:9.1f} "
                  f"{cold * 8 / base:28.1f}  {'yes' if note else 'NO'}"
                  f"{'' if 'first run' not in err_warm else ' (and again when warm!)'}")
            for s in stages:
                print(f"{'':<26}{s}")


if __name__ == "__main__":
    main()
