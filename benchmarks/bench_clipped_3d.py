"""Benchmark: clipped_pebi_3d against scipy's Voronoi and Delaunay (and mirrored_pebi_3d)
of the same sites.

Run on demand (not part of the test suite)::

    python benchmarks/bench_clipped_3d.py                 # 1e4 and 1e5 sites
    python benchmarks/bench_clipped_3d.py --sizes 10000 --repeat 1
    python benchmarks/bench_clipped_3d.py --sizes 1000000 # one run each, peak memory

Domains: the unit cube and an L-shaped prism (the unit cube minus the quarter
``x > 0.5, y > 0.5``), random sites.  Times are the best of ``--repeat`` runs after one
warm-up (numba compilation is cached on disk), all measured in the same process, so the
printed ratios compare like with like: ``clip/vor`` is the whole grid (cells, faces,
topology, labels) against ``scipy.spatial.Voronoi`` of the same sites (Qhull, no
clipping, no grid); ``clip/del`` against the bare tetrahedralisation; ``clip/mir``
against the Qhull-based builder of the same grid (cube only: mirrored_pebi_3d needs a
convex domain; skipped from 1e6 sites, or with ``--no-mirrored``).

From ``--big`` sites (default 500000) up, each builder runs once (no repeat; the warm-up
is a small input) and the clipped builder runs first, so ``peak MB`` (the process's
``ru_maxrss`` right after it) is its peak memory.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time

import numpy as np

CUBE = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
L_PRISM = ([[0, 0], [1, 0], [1, 0.5], [0.5, 0.5], [0.5, 1], [0, 1]], 0.0, 1.0)


def _sites(domain: str, n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    if domain == "cube":
        return rng.random((n, 3)), CUBE
    out = np.zeros((0, 3))
    while len(out) < n:
        p = rng.random((2 * n, 3))
        out = np.vstack([out, p[(p[:, 0] < 0.5) | (p[:, 1] < 0.5)]])
    return out[:n], L_PRISM


def _best(fn, repeat: int, warm: bool = True) -> float:
    if warm:
        fn()  # warm-up (compilation, caches)
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def _peak_mb() -> float:
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / 2 ** 20 if sys.platform == "darwin" else rss / 2 ** 10


def main(argv=None) -> None:
    from scipy.spatial import Delaunay, Voronoi

    import pebigrid

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--domains", nargs="+", default=["cube", "L-prism"],
                    choices=["cube", "L-prism"])
    ap.add_argument("--big", type=int, default=500_000)
    ap.add_argument("--no-mirrored", action="store_true")
    args = ap.parse_args(argv)
    print(f"{'domain':8} {'n':>8} {'clipped s':>10} {'us/cell':>8} {'voronoi s':>10} "
          f"{'delaunay s':>11} {'mirrored s':>11} {'clip/vor':>9} {'clip/del':>9} "
          f"{'clip/mir':>9} {'peak MB':>8}", flush=True)
    for n in args.sizes:
        big = n >= args.big
        rep = 1 if big else args.repeat
        for domain in args.domains:
            s, b = _sites(domain, n)
            if big:
                w, _ = _sites(domain, 5000)
                pebigrid.clipped_pebi_3d(w, b)
            tc = _best(lambda: pebigrid.clipped_pebi_3d(s, b), rep, warm=not big)
            peak = _peak_mb()
            tv = _best(lambda: Voronoi(s), rep, warm=not big)
            td = _best(lambda: Delaunay(s), rep, warm=not big)
            tm = _best(lambda: pebigrid.mirrored_pebi_3d(s, b), rep, warm=not big) \
                if domain == "cube" and not args.no_mirrored and n < 1_000_000 \
                else float("nan")
            print(f"{domain:8} {n:8d} {tc:10.3f} {1e6 * tc / n:8.1f} {tv:10.3f} {td:11.3f} "
                  f"{tm:11.3f} {tc / tv:9.2f} {tc / td:9.2f} {tc / tm:9.2f} {peak:8.0f}",
                  flush=True)


if __name__ == "__main__":
    main()
