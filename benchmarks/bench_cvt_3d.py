"""Benchmark: the 3D CVT energy + gradient, mirrored_pebi_3d, and scipy, on the same sites.

Run on demand (not part of the test suite)::

    python benchmarks/bench_cvt_3d.py                    # 1e4 and 1e5 random sites
    python benchmarks/bench_cvt_3d.py --sizes 10000 --full-mirrors

Each size runs in a fresh subprocess so its peak memory (max RSS) is its own.  Times are the
best of ``--repeat`` runs after a warm-up (numba compilation is cached on disk); every
ratio compares times measured in the same process:

* ``eval/pebi``: one CVT energy + gradient evaluation (what each L-BFGS or Lloyd iteration
  costs) over one ``mirrored_pebi_3d`` of the same sites;
* ``eval/Del``: the same over ``scipy.spatial.Delaunay`` of the sites alone;
* ``pebi/Vor``: ``mirrored_pebi_3d`` (the whole grid) over ``scipy.spatial.Voronoi`` of
  the same points it triangulates (the sites and the mirrors it chose);
* with ``--full-mirrors`` also ``scipy.spatial.Voronoi`` of the sites and their mirrors
  across every plane, as MRST's ``mirroredPebi3D`` computes it.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
from pathlib import Path

import numpy as np

from _timing import best_of  # noqa: E402 (benchmarks/, run as scripts)

HERE = Path(__file__).resolve().parent
CUBE = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)


def run_case(n: int, repeat: int, full: bool) -> dict:
    from scipy.spatial import Delaunay, Voronoi

    import pebigrid
    from pebigrid.optimize.cvt_3d import _Problem
    from pebigrid.voronoi.mirrored_3d import mirrored_diagram

    rng = np.random.default_rng(0)
    sites = rng.random((n, 3))
    prob = _Problem(CUBE, None)
    local = sites - prob.dom.centre
    # warm-up: compile / load the numba cache
    small = rng.random((500, 3))
    pebigrid.mirrored_pebi_3d(small, CUBE)
    prob.integrate(small - prob.dom.centre)

    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t_pebi, g = best_of(lambda: pebigrid.mirrored_pebi_3d(sites, CUBE), repeat)
    t_eval, r = best_of(lambda: prob.integrate(local), repeat)
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t_del, _ = best_of(lambda: Delaunay(sites), repeat)
    diag = mirrored_diagram(local, prob.dom, prob.r_snap, prob.tol_out)
    dist = prob.dom.local_offsets[diag.mirror_plane] - np.einsum(
        "ij,ij->i", local[diag.mirror_site], prob.dom.normals[diag.mirror_plane])
    mirrors = local[diag.mirror_site] + 2.0 * dist[:, None] * prob.dom.normals[diag.mirror_plane]
    pts = np.vstack([local, mirrors])
    t_vor, _ = best_of(lambda: Voronoi(pts), repeat)
    t_del_m, _ = best_of(lambda: Delaunay(pts), repeat)
    out = dict(n=n, cells=g.num_cells, faces=g.num_faces, mirrors=len(mirrors), t_pebi=t_pebi,
               t_eval=t_eval, t_delaunay=t_del, t_voronoi_mirrored=t_vor,
               t_delaunay_mirrored=t_del_m, eval_over_pebi=t_eval / t_pebi,
               eval_over_delaunay=t_eval / t_del, pebi_over_voronoi=t_pebi / t_vor,
               energy=r.energy, rss_before_mb=rss0, peak_rss_mb=rss1)
    if full:
        allm = [local * np.where(np.arange(3) == k, -1.0, 1.0)
                + np.where(np.arange(3) == k, 2 * prob.dom.local_offsets[2 * k + s] *
                           (1 if s else -1), 0.0) for k in range(3) for s in (0, 1)]
        full_pts = np.vstack([local, *allm])
        out["t_voronoi_all_mirrors"], _ = best_of(lambda: Voronoi(full_pts), 1)
        out["pebi_over_voronoi_all"] = t_pebi / out["t_voronoi_all_mirrors"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--full-mirrors", action="store_true",
                    help="also time scipy's Voronoi of the sites mirrored across every plane")
    ap.add_argument("--case", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.case:
        print(json.dumps(run_case(args.case, args.repeat, args.full_mirrors)))
        return
    print(f"{'sites':>7} {'mirrors':>7} {'pebi [s]':>8} {'eval [s]':>8} {'Del [s]':>7} "
          f"{'Del(s+m) [s]':>12} {'Vor(s+m) [s]':>12} {'eval/pebi':>9} {'eval/Del':>8} "
          f"{'pebi/Vor':>8} "
          f"{'us/site':>7} {'RSS [MB]':>8}" + ("  Vor(all mirrors) [s]" if args.full_mirrors
                                              else ""))
    for n in args.sizes:
        cmd = [sys.executable, __file__, "--case", str(n), "--repeat", str(args.repeat)]
        if args.full_mirrors:
            cmd.append("--full-mirrors")
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
        r = json.loads(out.strip().splitlines()[-1])
        line = (f"{n:7d} {r['mirrors']:7d} {r['t_pebi']:8.3f} {r['t_eval']:8.3f} "
                f"{r['t_delaunay']:7.3f} {r['t_delaunay_mirrored']:12.3f} "
                f"{r['t_voronoi_mirrored']:12.3f} "
                f"{r['eval_over_pebi']:9.2f} {r['eval_over_delaunay']:8.2f} "
                f"{r['pebi_over_voronoi']:8.2f} {1e6 * r['t_pebi'] / n:7.1f} "
                f"{r['peak_rss_mb']:8.0f}")
        if args.full_mirrors:
            line += f"  {r['t_voronoi_all_mirrors']:20.3f}"
        print(line, flush=True)


if __name__ == "__main__":
    main()
