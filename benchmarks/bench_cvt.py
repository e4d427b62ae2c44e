"""Benchmark: CVT energy + gradient evaluations and centroidal PEBI grids (cpg_2d).

Run on demand (not part of the test suite)::

    python benchmarks/bench_cvt.py                    # everything below
    python benchmarks/bench_cvt.py --sizes 10000 100000 --skip-tpfa
    python benchmarks/bench_cvt.py --cpg-million      # also 100 L-BFGS iterations at 1e6

1. Cost of one energy + gradient evaluation at 1e4, 1e5, 1e6 random sites (unit square
   and the non-convex Branets polygon), each size in a fresh subprocess, as a ratio to one
   ``clipped_pebi_2d`` and to one ``scipy.spatial.Delaunay`` of the same sites measured
   in the same process (best of ``--repeat`` after a warm-up; numba caches on disk).
   ``eval`` is the public :func:`pebigrid.cvt_energy_2d` (with input validation),
   ``inner`` what each iteration of ``cpg_2d`` pays, ``density`` the inner evaluation with
   a Gaussian bump density (7-point quadrature on every fan triangle).
2. L-BFGS against Lloyd at 1e3 sites: evaluations L-BFGS needs to reach the energy of
   200 Lloyd iterations (several seeds).
3. Convergence on 4000 random sites in the unit square (300 iterations): gradient-norm
   drop, centroid offsets, time.
4. Centroid-based (MRST-like) TPFA error on a linear pressure field before and after
   optimisation (``pebigrid.quality(G).tpfa_centroid_error``): random sites, the chapter's
   Example 1.3 lines (fault sites fixed, Cartesian background), and the chapter's
   workflow 1.6.1 on the Branets network (faults split, fault sites fixed, 1500 random
   background points inside the polygon with conflicts removed, then CVT), with the
   time of its 10 iterations (the chapter: ~90 s in MATLAB).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from _timing import best_of  # noqa: E402 (benchmarks/, run as scripts)

HERE = Path(__file__).resolve().parent
UNIT = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
LINES = [np.array([[0.2, 0.2], [0.7, 0.05]]), np.array([[0.2, 0.05], [0.7, 0.2]]),
         np.array([[0.1, 0.4], [0.6, 0.6]]), np.array([[0.1, 0.7], [0.45, 0.7], [0.55, 0.3]])]


def _sites(domain: str, n: int, seed: int = 0):
    import shapely

    import pebigrid

    rng = np.random.default_rng(seed)
    if domain == "unit":
        return rng.random((n, 2)), UNIT
    boundary = pebigrid.load_example("branets")["boundary"]
    poly = shapely.Polygon(boundary)
    x0, y0, x1, y1 = poly.bounds
    out = np.zeros((0, 2))
    while len(out) < n:
        cand = np.column_stack([rng.uniform(x0, x1, 2 * n), rng.uniform(y0, y1, 2 * n)])
        out = np.vstack([out, cand[shapely.contains_xy(poly, cand[:, 0], cand[:, 1])]])
    return out[:n], boundary


def run_case(domain: str, n: int, repeat: int) -> dict:
    from scipy.spatial import Delaunay

    import pebigrid
    from pebigrid.optimize.cvt import _Domain, _integrate

    sites, boundary = _sites(domain, n)
    x0, y0, x1, y1 = np.min(boundary[:, 0]), np.min(boundary[:, 1]), \
        np.max(boundary[:, 0]), np.max(boundary[:, 1])
    centre = np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1)])
    width = max(x1 - x0, y1 - y0)

    def bump(x):
        r2 = ((x - centre) ** 2).sum(axis=1) / width ** 2
        return 1.0 + 30.0 * np.exp(-r2 / 0.02)

    small, sb = _sites(domain, 1000, seed=1)
    pebigrid.clipped_pebi_2d(small, sb)  # warm-up: compile / load caches
    pebigrid.cvt_energy_2d(small, sb)
    pebigrid.cvt_energy_2d(small, sb, density=bump)
    dom = _Domain(boundary)
    local = sites - dom.c0
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t_eval, (energy, _, info) = best_of(lambda: pebigrid.cvt_energy_2d(sites, boundary), repeat)
    t_inner, _ = best_of(lambda: _integrate(dom, local), repeat)
    t_dens, _ = best_of(lambda: _integrate(dom, local, bump), max(1, repeat - 1))
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t_pebi, g = best_of(lambda: pebigrid.clipped_pebi_2d(sites, boundary), repeat)
    t_del, _ = best_of(lambda: Delaunay(sites), repeat)
    return dict(domain=domain, n=n, t_eval=t_eval, t_inner=t_inner, t_density=t_dens,
                t_pebi=t_pebi, t_delaunay=t_del, cells=g.num_cells,
                clipped_by_domain=info["num_cells_clipped_by_domain"],
                us_per_site=1e6 * t_inner / n, peak_rss_mb=rss1, rss_before_mb=rss0)


def section_costs(args) -> None:
    print("1. One energy + gradient evaluation, ratio to clipped_pebi_2d and to Delaunay "
          "of the same sites (same process)")
    print(f"{'domain':8} {'sites':>8} {'eval [s]':>9} {'inner [s]':>9} {'density [s]':>11} "
          f"{'pebi [s]':>9} {'Delaunay [s]':>12} {'inner/pebi':>10} {'eval/pebi':>9} "
          f"{'dens/pebi':>9} {'inner/Del':>9} {'us/site':>7} {'RSS [MB]':>8}")
    for domain in args.domains:
        for n in args.sizes:
            out = subprocess.run([sys.executable, __file__, "--case", domain, str(n),
                                  "--repeat", str(args.repeat)], check=True,
                                 capture_output=True, text=True).stdout
            r = json.loads(out.strip().splitlines()[-1])
            print(f"{domain:8} {n:8d} {r['t_eval']:9.4f} {r['t_inner']:9.4f} "
                  f"{r['t_density']:11.4f} {r['t_pebi']:9.4f} {r['t_delaunay']:12.4f} "
                  f"{r['t_inner'] / r['t_pebi']:10.2f} {r['t_eval'] / r['t_pebi']:9.2f} "
                  f"{r['t_density'] / r['t_pebi']:9.2f} {r['t_inner'] / r['t_delaunay']:9.2f} "
                  f"{r['us_per_site']:7.2f} {r['peak_rss_mb']:8.0f}", flush=True)


def section_lbfgs_vs_lloyd(seeds) -> None:
    import pebigrid

    print("\n2. L-BFGS vs Lloyd at 1000 sites: evaluations to reach Lloyd's 200-iteration "
          "energy")
    print(f"{'seed':>4} {'Lloyd E200':>12} {'Lloyd evals':>11} {'L-BFGS evals':>12} "
          f"{'ratio':>6} {'L-BFGS E200':>12}")
    ratios = []
    for seed in seeds:
        sites = np.random.default_rng(seed).random((1000, 2))
        ll = pebigrid.cpg_2d(sites, UNIT, method="lloyd", max_iter=200, tol=0).info["cvt"]
        lb = pebigrid.cpg_2d(sites, UNIT, max_iter=200, tol=0).info["cvt"]
        k = int(np.flatnonzero(np.asarray(lb["energies"]) <= ll["energies"][-1])[0])
        ev = lb["evaluation_counts"][k]
        ratios.append(ll["evaluations"] / ev)
        print(f"{seed:4d} {ll['energies'][-1]:12.6e} {ll['evaluations']:11d} {ev:12d} "
              f"{ll['evaluations'] / ev:6.1f} {lb['energies'][-1]:12.6e}")
    print(f"mean ratio {np.mean(ratios):.1f}")


def section_convergence() -> None:
    import pebigrid

    print("\n3. 4000 random sites in the unit square, 300 iterations")
    print(f"{'method':7} {'time [s]':>8} {'iters':>5} {'evals':>5} {'|g| drop':>9} "
          f"{'mean off':>9} {'max off':>9} {'stop':>10}")
    sites = np.random.default_rng(0).random((4000, 2))
    for method in ("lbfgs", "lloyd"):
        t = time.perf_counter()
        G = pebigrid.cpg_2d(sites, UNIT, method=method, max_iter=300)
        t = time.perf_counter() - t
        c = G.info["cvt"]
        drop = c["gradient_norms"][0] / c["gradient_norms"][-1]
        mono = all(b <= a for a, b in zip(c["energies"], c["energies"][1:]))
        print(f"{method:7} {t:8.2f} {c['iterations']:5d} {c['evaluations']:5d} {drop:9.3g} "
              f"{c['free_mean_offset']:9.2e} {c['free_max_offset']:9.2e} "
              f"{c['stop_reason']:>10}{'' if mono else '  (energy not monotone)'}")


def section_tpfa() -> None:
    import shapely

    import pebigrid
    from pebigrid.testing import assert_valid_grid

    print("\n4. Centroid-based TPFA error (linear pressure, MRST-like) before / after")
    print(f"{'case':36} {'cells':>6} {'before':>9} {'after':>9} {'iters':>5} {'time [s]':>8} "
          f"{'free off':>9} {'fixed off':>9}")

    def row(name, sites0, fixed, bnd, circles, iters, area):
        G0 = pebigrid.clipped_pebi_2d(np.vstack([fixed, sites0]) if len(fixed) else sites0, bnd)
        t = time.perf_counter()
        G = pebigrid.cpg_2d(sites0, bnd, fixed_points=fixed if len(fixed) else None,
                            forbidden_circles=circles, max_iter=iters)
        t = time.perf_counter() - t
        assert_valid_grid(G, domain_measure=area)
        c = G.info["cvt"]
        fo = c["fixed_mean_offset"]
        print(f"{name:36} {G.num_cells:6d} {pebigrid.quality(G0).tpfa_centroid_error:9.2e} "
              f"{pebigrid.quality(G).tpfa_centroid_error:9.2e} {c['iterations']:5d} "
              f"{t:8.2f} {c['free_mean_offset']:9.2e} "
              f"{'' if fo is None else f'{fo:9.2e}':>9}", flush=True)
        return G

    rng = np.random.default_rng(0)
    row("random 1e4, unit square", rng.random((10_000, 2)), np.zeros((0, 2)), UNIT, None,
        300, 1.0)
    # Example 1.3: fault sites fixed, a Cartesian background of h = 0.05 minus conflicts
    F = pebigrid.surface_sites_2d(LINES, 0.05, boundary=UNIT)
    x = (np.arange(20) + 0.5) * 0.05
    bg = np.column_stack([a.ravel() for a in np.meshgrid(x, x)])
    bg = pebigrid.remove_conflict_points(bg, F.vertices, F.radii)
    for it in (10, 300):
        row(f"Example 1.3 lines, Cartesian bg, {it}", bg, F.sites, UNIT,
            (F.vertices, F.radii), it, 1.0)
    # Workflow 1.6.1 on the Branets network
    br = pebigrid.load_example("branets")
    bdr = br["boundary"]
    h = float(np.abs(bdr).max() / 50)
    F = pebigrid.surface_sites_2d(br["faults"], h, interpolate_fc=True, boundary=bdr)
    lo, hi = bdr.min(axis=0), bdr.max(axis=0)
    p = lo + (hi - lo) * rng.random((1500, 2))
    p = p[shapely.contains_xy(shapely.Polygon(bdr), p[:, 0], p[:, 1])]
    p = pebigrid.remove_conflict_points(p, F.vertices, F.radii)
    area = shapely.Polygon(bdr).area
    for it in (10, 300):
        row(f"Branets workflow 1.6.1, {it}", p, F.sites, bdr, (F.vertices, F.radii), it, area)
    print("(MRST incompTPFA on upr's grids: 3.1e-3 - 5.7e-3; upr's Branets CPG2D, 10 "
          "iterations: 4.9e-3; a clipped grid of random sites 2.5e-2)")


def section_million() -> None:
    import pebigrid

    print("\n5. cpg_2d, 1e6 random sites in the unit square, 100 L-BFGS iterations")
    sites = np.random.default_rng(0).random((1_000_000, 2))
    pebigrid.cpg_2d(sites[:1000], UNIT, max_iter=2)
    t = time.perf_counter()
    G = pebigrid.cpg_2d(sites, UNIT, max_iter=100, tol=0)
    t = time.perf_counter() - t
    c = G.info["cvt"]
    print(f"time {t:.1f} s ({t / c['evaluations']:.2f} s per evaluation, final grid "
          f"included), {c['iterations']} iterations, {c['evaluations']} evaluations, "
          f"|g| drop {c['gradient_norms'][0] / c['gradient_norms'][-1]:.3g}, mean offset "
          f"{c['free_mean_offset']:.2e}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    ap.add_argument("--domains", nargs="+", default=["unit", "branets"])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--skip-costs", action="store_true")
    ap.add_argument("--skip-tpfa", action="store_true")
    ap.add_argument("--cpg-million", action="store_true")
    ap.add_argument("--case", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.case:
        print(json.dumps(run_case(args.case[0], int(args.case[1]), args.repeat)))
        return
    warnings.simplefilter("ignore")
    if not args.skip_costs:
        section_costs(args)
    section_lbfgs_vs_lloyd(args.seeds)
    section_convergence()
    if not args.skip_tpfa:
        section_tpfa()
    if args.cpg_million:
        section_million()


if __name__ == "__main__":
    main()
