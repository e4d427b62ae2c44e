"""Benchmark: a randomized sweep of fault and well networks, counted by outcome (issue 15).

Run on demand (not part of the test suite; tests/test_random_networks.py keeps a seeded
few)::

    python benchmarks/bench_random_networks.py                # 200 2D cases, 40 3D cases
    python benchmarks/bench_random_networks.py --cases 1000 --cases-3d 200 --dense

Every case runs in a worker process with a memory limit (``--memory`` GB) and a time
limit (``--timeout`` s), so a blow-up is counted, not suffered.  A case is one of:

* ``valid``: a grid that passes :func:`pebigrid.testing.assert_valid_grid` and
  :func:`pebigrid.testing.assert_face_conformity`, every well with at least one cell;
* ``refused``: a :class:`pebigrid.ConstraintConflictError` (or another pebigrid error),
  the documented refusal;
* ``lost well``: a grid in which a well has no cell;
* ``invalid``: a grid that fails the checks (a defect);
* ``reported``: a 3D grid whose fault faces run past an outline, as the builder reported
  (``G.info["fault_overreach"]``, a warning): not silent, still a defect;
* ``internal``: any other exception (a defect);
* ``timeout`` / ``memory``: over the limits (a defect).

Networks: 2D, up to ``--max-lines`` polylines (``--dense``: 20-60) of 2-4 segments in the
unit square or in map coordinates (x 1e3, + 5e5), with crossings, T-junctions, ends near
the boundary, near-parallels and 0-3 wells, alternately ``pebi_grid_2d`` and
``composite_pebi_grid_2d``; 3D, 1-3 planar faults and 0-2 wells in a box for
``composite_pebi_grid_3d`` (and, with ``--hierarchy``, their faults through
``fracture_grid_3d``), checked with :func:`pebigrid.testing.assert_face_conformity_3d`
(labelled faces on their polygon to 1e-7 of the box diagonal, covering it).  Printed: the counts per class and builder, the median and
worst time, and the seeds of every defect (to be made regression tests).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import resource
import time
import traceback
import warnings
from collections import Counter

import numpy as np


def network_2d(seed: int, max_lines: int, dense: bool):
    from pebigrid.testing import random_fault_network_2d

    net = random_fault_network_2d(seed, dense=dense, max_lines=max_lines)
    return net.lines, net.wells, net.cell_size, net.frame


def network_3d(seed: int):
    from pebigrid.testing import random_fault_network_3d

    return random_fault_network_3d(seed)


def run_case(args):
    dim, seed, max_lines, dense, memory_gb = args
    resource.setrlimit(resource.RLIMIT_AS, (int(memory_gb * 2**30),) * 2)
    import pebigrid
    from pebigrid.testing import (assert_face_conformity, assert_face_conformity_3d,
                                  assert_valid_grid)

    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if dim == 2:
                lines, wells, h, frame = network_2d(seed, max_lines, dense)
                scale, shift = (1e3, 5e5) if frame == "map" else (1.0, 0.0)
                box = np.array([[0, 0], [1, 0], [1, 1], [0, 1]]) * scale + shift
                build = pebigrid.pebi_grid_2d if seed % 2 == 0 else \
                    pebigrid.composite_pebi_grid_2d
                name = build.__name__
                G = build(h * scale, boundary=box,
                          face_constraints=[p * scale + shift for p in lines],
                          cell_constraints=[w * scale + shift for w in wells])
            elif dim == 3:
                faults, wells, h = network_3d(seed)
                name = "composite_pebi_grid_3d"
                G = pebigrid.composite_pebi_grid_3d(h, (1, 1, 1), face_constraints=faults,
                                                    cell_constraints=wells)
                lines = faults
            else:     # the same 3D faults (no wells) through the 0D-3D hierarchy
                faults, _, h = network_3d(seed)
                name = "fracture_grid_3d"
                from pebigrid.hierarchy import fracture_grid_3d

                G = fracture_grid_3d(h, (1, 1, 1), face_constraints=faults)
                lines = faults
        try:
            assert_valid_grid(G)
            if dim == 2 and len(lines):
                assert_face_conformity(G, G.info.get("joined_face_constraints", None)
                                       or [p * scale + shift for p in lines], boundary=box)
            elif dim > 2:
                assert_face_conformity_3d(G, lines, box=((0, 0, 0), (1, 1, 1)), tol=1e-7,
                                          min_fraction=1 - 1e-7)
        except Exception as err:  # noqa: BLE001 - a defect, counted
            # (faces past a fault's outline that the builder itself reported and warned
            # about are counted apart from silent ones)
            reach = np.nan_to_num(np.asarray(G.info.get("fault_overreach", [0.0]), float))
            outcome = "reported" if dim == 3 and reach.max() > 0 else "invalid"
            return name, outcome, seed, time.perf_counter() - t0, str(err)[:200]
        cells = G.info.get("well_cells") or []
        if any(len(c) == 0 for c in cells):
            return name, "lost well", seed, time.perf_counter() - t0, ""
        return name, "valid", seed, time.perf_counter() - t0, ""
    except MemoryError:
        return "?", "memory", seed, time.perf_counter() - t0, ""
    except pebigrid.errors.InternalError:   # "please report this input": a defect
        return "?", "internal", seed, time.perf_counter() - t0, \
            traceback.format_exc().splitlines()[-1][:200]
    except pebigrid.PebigridError as err:
        return "?", "refused", seed, time.perf_counter() - t0, str(err)[:120]
    except Exception:  # noqa: BLE001 - a defect, counted
        return "?", "internal", seed, time.perf_counter() - t0, \
            traceback.format_exc().splitlines()[-1][:200]


def _worker(job, queue) -> None:
    queue.put(run_case(job))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=200, help="2D cases (default 200)")
    ap.add_argument("--cases-3d", type=int, default=40, help="3D cases (default 40)")
    ap.add_argument("--max-lines", type=int, default=12)
    ap.add_argument("--dense", action="store_true", help="20-60 fractures per 2D case")
    ap.add_argument("--timeout", type=float, default=120.0, help="seconds per case")
    ap.add_argument("--memory", type=float, default=4.0, help="GB per case")
    ap.add_argument("--seed", type=int, default=0, help="first seed")
    ap.add_argument("--hierarchy", action="store_true",
                    help="also build the 3D networks' faults with fracture_grid_3d")
    args = ap.parse_args()
    jobs = [(2, args.seed + k, args.max_lines, args.dense, args.memory)
            for k in range(args.cases)]
    jobs += [(3, args.seed + k, 0, False, args.memory) for k in range(args.cases_3d)]
    if args.hierarchy:
        jobs += [(4, args.seed + k, 0, False, args.memory) for k in range(args.cases_3d)]
    counts: Counter = Counter()
    times: list[float] = []
    defects = []
    ctx = mp.get_context("spawn")
    running: list = []   # (job, process, queue, start time)

    refusals = []

    def finish(job, outcome_row):
        name, outcome, seed, dt, why = outcome_row
        counts[(job[0], outcome)] += 1
        times.append(dt)
        if outcome == "refused":
            refusals.append((job[0], seed, why))
        if outcome in ("invalid", "reported", "internal", "timeout", "memory", "lost well"):
            defects.append((job[0], seed, outcome, name, why))
            print("defect:", job[0], seed, outcome, name, why, flush=True)

    todo = list(jobs)
    while todo or running:
        while todo and len(running) < 2:
            job = todo.pop(0)
            q = ctx.Queue()
            proc = ctx.Process(target=_worker, args=(job, q), daemon=True)
            proc.start()
            running.append((job, proc, q, time.perf_counter()))
        time.sleep(0.05)
        for item in list(running):
            job, proc, q, t0 = item
            if not q.empty():
                finish(job, q.get())
                proc.join()
                running.remove(item)
            elif not proc.is_alive():
                finish(job, ("?", "memory" if proc.exitcode else "internal", job[1],
                             time.perf_counter() - t0, f"worker exit code {proc.exitcode}"))
                running.remove(item)
            elif time.perf_counter() - t0 > args.timeout:
                proc.terminate()
                proc.join()
                finish(job, ("?", "timeout", job[1], args.timeout, ""))
                running.remove(item)
    for dim, what in ((2, "2D"), (3, "3D composite"), (4, "3D hierarchy")):
        row = {o: counts[(dim, o)] for o in ("valid", "refused", "lost well", "reported",
                                             "invalid", "internal", "timeout", "memory")}
        total = sum(row.values())
        if total:
            print(f"{what}: {total} cases: " + ", ".join(f"{o} {n}" for o, n in row.items())
                  + f"  ({100 * row['valid'] / total:.1f}% valid)")
    t = np.array(times)
    print(f"time per case: median {np.median(t):.2f} s, worst {t.max():.1f} s")
    for dim, seed, why in refusals:
        print(f"refused: {('2D', '3D composite', '3D hierarchy')[dim - 2]} seed {seed}: "
              f"{why}")
    print(f"{len(defects)} defects (listed above as they came)")


if __name__ == "__main__":
    main()
