"""Worked example 1.6.6 of the upr chapter: a 2.5D geothermal geomodel, end to end.

outline + three faults + eight wells with near-well refinement -> ``pebi_grid_2d`` ->
compartments -> 23 layers -> erosion per compartment -> layered lognormal permeability
sampled per compartment -> folding with ``peaks`` -> ``.vtu``, MRST ``.mat``, TOUGH
``MESH``, MODFLOW 6 ``.disv`` and a PNG of the areal grid -> simulation inputs with the
eight wells and a hydrostatic boundary on the sides: MRST ``.mat`` with ``W``, ``rock`` and
``bc``, TOUGH ``MESH_bc`` (boundary elements) and ``GENER``, PFLOTRAN ``.uge`` with
regions, MODFLOW 6 GHB and WEL, a completion table (docs/simulation.md).

Run ``python examples/geothermal_1_6_6.py [--out DIR] [--cell-size H] [--small]``.
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import numpy as np

import pebigrid
from pebigrid.flow import write_completions_csv
from pebigrid.grid.cells import compartments
from pebigrid.geomodel import (erode_layers, lognormal_layers, peaks, sample_from_box,
                               shift_depth)

#: 23 layers [m], in the five groups of the chapter's permeability means
LAYER_THICKNESS = np.r_[np.full(4, 8.0), np.full(8, 5.0), np.full(2, 10.0), np.full(5, 6.0),
                        np.full(4, 8.0)]
PERM_MEAN = [10.0, 912.0, 790.0, 90.0, 10.0]       # mD, per group of layers
PERM_LAYERS = [0, 4, 12, 14, 19, 23]               # the chapter's [1,5,13,15,20,nLayers+1]
#: the chapter's bnds (top, bottom); its 1-based test removes bnds[:, 1] + 1 at the bottom
BNDS = np.array([[0, 8], [1, 7], [1, 7], [5, 3], [2, 6], [5, 3]])
Z_TOP = 1000.0                                     # depth of the top surface [m]
FOLD_AMPLITUDE = 5.0                               # m per unit of peaks (peaks: -6.5..8.1)
MILLIDARCY = 9.869233e-16                          # m^2
WATER_DENSITY, WATER_VISCOSITY, GRAVITY = 1000.0, 1e-3, 9.81   # kg/m^3, Pa s, m/s^2


def _extend_to_outline(fault: np.ndarray, boundary, gap: float) -> np.ndarray:
    """Extend fault ends that stop within ``gap`` of the outline across it (the data's
    faults "cut through the whole reservoir" but end 0.5-2 m short of the outline; the
    builders clip them to the domain)."""
    from shapely.geometry import Point, Polygon

    ring = Polygon(boundary).exterior
    f = np.array(fault, float)
    for end, prev in ((0, 1), (-1, -2)):
        if ring.distance(Point(f[end])) < gap:
            t = f[end] - f[prev]
            f[end] = f[end] + 2 * gap * t / np.linalg.norm(t)
    return f


def build(cell_size: float = 25.0, *, well_factor: float = 0.2, seed: int = 0) -> dict:
    """Build the geomodel; return the grids, labels, permeability and timings."""
    t = {}
    t0 = time.perf_counter()
    ex = pebigrid.load_example("geothermal")
    bnd = ex["boundary"]
    faults = [_extend_to_outline(f, bnd, 5.0) for f in ex["faults"]]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")    # DistMesh convergence notes
        g2 = pebigrid.pebi_grid_2d(cell_size, boundary=bnd, face_constraints=faults,
                                   cell_constraints=ex["wells"], interpolate_fc=True,
                                   cc_factor=well_factor, cc_refinement=True,
                                   cc_eps=4 * cell_size, seed=seed)
    t["areal grid"] = time.perf_counter() - t0
    p = compartments(g2)

    t0 = time.perf_counter()
    G0 = pebigrid.make_layered_grid(g2, LAYER_THICKNESS, z_top=Z_TOP)
    nl = LAYER_THICKNESS.size
    top, bottom = BNDS[:, 0], BNDS[:, 1] + 1
    if p.max() + 1 != len(BNDS):   # another number of compartments: erode none
        top = bottom = np.zeros(p.max() + 1, int)
    G1, maps = erode_layers(G0, p, top, bottom)
    t["layers and erosion"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    K = lognormal_layers((90, 30, nl), PERM_MEAN, layer_indices=PERM_LAYERS, std_log=1.0,
                         correlation=3.0, seed=seed)
    comp = G1.info["compartment"]
    perm = np.full(G1.num_cells, np.nan)
    for i in range(int(comp.max()) + 1):
        idx = np.flatnonzero(comp == i)
        perm[idx] = sample_from_box(G1, K, cells=idx)
    t["permeability"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    lo, hi = bnd.min(axis=0), bnd.max(axis=0)

    def fold(x, y):
        return FOLD_AMPLITUDE * peaks(6 * (x - lo[0]) / (hi[0] - lo[0]) - 3,
                                      6 * (y - lo[1]) / (hi[1] - lo[1]) - 3)

    G = shift_depth(G1, fold)
    t["folding"] = time.perf_counter() - t0
    return dict(grid_2d=g2, compartments=p, layered=G0, eroded=G1, grid=G, maps=maps,
                perm=perm, cube=K, fold=fold, timings=t)


def write_all(model: dict, out: Path) -> list[Path]:
    """Write the model's files into ``out``; return their paths."""
    out.mkdir(parents=True, exist_ok=True)
    G, g2 = model["grid"], model["grid_2d"]
    files = []
    for name in ("geothermal.vtu", "geothermal.mat"):
        pebigrid.write(G, out / name)
        files.append(out / name)
    np.save(out / "geothermal_perm_mD.npy", model["perm"])
    files.append(out / "geothermal_perm_mD.npy")
    # folded cells: distances from the centroids (sites may leave thin folded cells)
    pebigrid.write(G, out / "MESH", gravity=(0.0, 0.0, 1.0), centers="centroids",
                   material=[f"CMP{c:02d}" for c in G.info["compartment"]])
    files.append(out / "MESH")
    files += write_simulation_inputs(model, out)
    pebigrid.save_grid_png(g2, out / "geothermal_2d.png", cell_values=model["compartments"],
                           cmap="tab10", title="geothermal 1.6.6: compartments, faults, wells")
    files.append(out / "geothermal_2d.png")
    return files


def hydrostatic(points: np.ndarray) -> np.ndarray:
    """Hydrostatic pressure [Pa] at the points (z is depth [m])."""
    return 1e5 + WATER_DENSITY * GRAVITY * points[:, 2]


def write_simulation_inputs(model: dict, out: Path) -> list[Path]:
    """The model with its eight wells and a hydrostatic outer boundary, for MRST, TOUGH,
    PFLOTRAN and MODFLOW 6 (docs/simulation.md): the first four wells inject, the others
    produce; the sides of the reservoir are held at hydrostatic pressure, top and bottom
    are closed."""
    G, g2 = model["grid"], model["grid_2d"]
    k = model["perm"] * MILLIDARCY                                   # m^2
    wells = pebigrid.well_completions(G, permeability=k)
    files = [out / "geothermal_wells.csv", out / "geothermal_sim.mat", out / "MESH_bc",
             out / "GENER", out / "geothermal.uge"]
    write_completions_csv(wells, files[0], G)
    # MRST: G, rock.perm, W (addWell's fields; set W(k).type / W(k).val), bc (addBC's)
    pebigrid.write(G, files[1], wells=wells, permeability=k, bc={"sides": hydrostatic})
    # TOUGH: boundary elements on the sides, injection at 10 kg/s and 95 C water
    # (4e5 J/kg), production on deliverability at 5 bar below hydrostatic
    names = pebigrid.write_tough_mesh(G, files[2], centers="centroids", boundary="sides",
                                      material=[f"CMP{c:02d}" for c in G.info["compartment"]])
    p_well = {w.name: float(hydrostatic(G.sites[w.cells[:1]])[0]) - 5e5 for w in wells[4:]}
    pebigrid.write_tough_gener(files[3], wells, names,
                               rate={w.name: 10.0 for w in wells[:4]}, pressure=p_well,
                               enthalpy={w.name: 4e5 for w in wells[:4]})
    # PFLOTRAN: the grid, a boundary region of the sides, a cell region per well
    files += list(pebigrid.write_pflotran_uge(G, files[4], centers="centroids",
                                              boundaries={"sides": "sides"},
                                              wells=wells).values())
    try:   # MODFLOW 6 DISV: the eroded, folded model (removed cells inactive), elevation
        (out / "modflow").mkdir(exist_ok=True)   # = -depth; heads in m, K in m/day
        conductivity = k * WATER_DENSITY * GRAVITY / WATER_VISCOSITY * 86400.0
        pebigrid.write(G, out / "modflow" / "geothermal.disv", areal=g2, k=conductivity,
                       centers="centroids",
                       ghb={"sides": lambda x: -x[:, 2] + hydrostatic(x) /
                            (WATER_DENSITY * GRAVITY)},
                       wells=wells, well_rates=[864.0] * 4 + [-864.0] * 4)
        files.append(out / "modflow" / "geothermal.disv")
    except ImportError:   # flopy not installed
        pass
    return files


def main(argv: list[str] | None = None) -> list[Path]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("."), help="output folder")
    ap.add_argument("--cell-size", type=float, default=25.0, help="background cell size [m]")
    ap.add_argument("--small", action="store_true", help="coarse grid (60 m, for the tests)")
    args = ap.parse_args(argv)
    model = build(60.0 if args.small else args.cell_size)
    files = write_all(model, args.out)
    g2, G0, G = model["grid_2d"], model["layered"], model["grid"]
    q = pebigrid.quality(G)
    print(f"areal grid: {g2.num_cells} cells, {g2.num_faces} faces, "
          f"{model['compartments'].max() + 1} compartments")
    print(f"layered: {G0.num_cells} cells; eroded and folded: {G.num_cells} cells, "
          f"{G.num_faces} faces; min volume {G.geometry.cell_volumes.min():.4g} m^3")
    print(f"site TPFA error after folding: {q.tpfa_site_error:.3g}")
    print(f"permeability: {np.nanmin(model['perm']):.3g} .. {np.nanmax(model['perm']):.3g} mD")
    print("timings [s]: " + ", ".join(f"{k} {v:.2f}" for k, v in model["timings"].items()))
    for f in files:
        print("wrote", f)
    return files


if __name__ == "__main__":
    main()
