"""Worked example 1.6.3 of the upr chapter: areal grids adapted to a channelised property.

The chapter takes a layer of SPE10 (60 x 220 cells, fluvial channels), which cannot be
downloaded here; a seeded synthetic channelised field of the same size
(:func:`pebigrid.geomodel.raster.channelised_field`, 10 m pixels) stands in for it.  Three grids:

* the Cartesian original (one cell per pixel);
* a density-adapted PEBI grid: the thresholded, grown and smoothed channel indicator
  becomes a cell size (:func:`pebigrid.geomodel.raster.raster_size_function`), small in and along
  the channels and large in the background, passed to ``pebi_grid_2d(size_function=...)``;
* a contour-conforming PEBI grid: the channel outlines (contours of the smoothed
  ``log10`` permeability, :func:`pebigrid.geomodel.raster.raster_contours`, split at sharp turns)
  are face constraints traced along interpolated curves (``interpolate_fc=True``).

Printed: cell counts against the original next to the chapter's reductions (-40% and
-24%), and how well each grid preserves the property: the Wasserstein (earth mover)
distance between the area-weighted distributions of ``log10 k`` of the cells and of the
pixels, and the channel connectivity (connected components of channel cells over the
grid's faces, and whether a channel connects the left and right sides).  Cell values are
sampled at the cell centroids from the nearest pixel (MRST ``sampleFromBox``).

Run ``python examples/property_adapted_1_6_3.py [--out DIR] [--seed S] [--small]``.
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import numpy as np

import pebigrid
from pebigrid.geomodel.raster import channelised_field, raster_contours, raster_size_function

#: the SPE10 layer's size in cells, (ny, nx), and the pixel size here [m]
SHAPE = (60, 220)
PIXEL = 10.0
#: the chapter's reductions of the cell count against the Cartesian layer
CHAPTER = {"density": -0.40, "contour": -0.24}


def sample(values: np.ndarray, extent, xy: np.ndarray) -> np.ndarray:
    """The pixel value at points ``xy`` (nearest pixel, as MRST ``sampleFromBox``)."""
    ny, nx = values.shape
    x0, x1, y0, y1 = extent
    i = np.clip(((xy[:, 0] - x0) / (x1 - x0) * nx).astype(int), 0, nx - 1)
    j = np.clip(((xy[:, 1] - y0) / (y1 - y0) * ny).astype(int), 0, ny - 1)
    return values[j, i]


def channel_components(G: pebigrid.Grid, channel: np.ndarray, extent) -> tuple[int, bool]:
    """Connected components of the channel cells (neighbours across a face), and whether
    one of them touches both the left and the right side of the extent."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = G.neighbors
    inner = (n >= 0).all(axis=1)
    a, b = n[inner, 0], n[inner, 1]
    both = channel[a] & channel[b]
    A = coo_matrix((np.ones(int(both.sum())), (a[both], b[both])), shape=(G.num_cells,) * 2)
    _, label = connected_components(A, directed=False)
    comps = np.unique(label[channel])
    # cells with a face on the left / right side of the extent
    geo = G.geometry
    bf = G.boundary_faces
    cell = n[bf].max(axis=1)
    width = extent[1] - extent[0]
    x = geo.face_centroids[bf, 0]
    left = cell[np.abs(x - extent[0]) <= 1e-9 * width]
    right = cell[np.abs(x - extent[1]) <= 1e-9 * width]
    left = np.unique(label[left[channel[left]]])
    right = np.unique(label[right[channel[right]]])
    return int(comps.size), bool(np.intersect1d(left, right).size)


def preservation(G: pebigrid.Grid, k: np.ndarray, extent, threshold: float) -> dict:
    """Property preservation of grid ``G`` for the raster ``k`` (see the module
    docstring)."""
    from scipy.stats import wasserstein_distance

    geo = G.geometry
    kc = sample(k, extent, geo.cell_centroids)
    w1 = wasserstein_distance(np.log10(k).ravel(), np.log10(kc), v_weights=geo.cell_volumes)
    ncomp, spans = channel_components(G, kc > threshold, extent)
    return dict(cells=G.num_cells, w1=float(w1), components=ncomp, spans=spans,
                channel_area=float(geo.cell_volumes[kc > threshold].sum()))


def build(shape=SHAPE, *, seed: int = 0, pixel: float = PIXEL, h_min: float | None = None,
          h_max: float | None = None, contour_cell: float | None = None) -> dict:
    """The field, the three grids and their preservation metrics.

    Sizes default to the pixel (``h_min``) and 2.2 pixels (``h_max``) for the density
    grid, 1.6 pixels for the contour grid's background.
    """
    ny, nx = shape
    extent = (0.0, nx * pixel, 0.0, ny * pixel)
    box = [[0, 0], [extent[1], 0], [extent[1], extent[3]], [0, extent[3]]]
    h_min = pixel if h_min is None else h_min
    h_max = 2.2 * pixel if h_max is None else h_max
    contour_cell = 1.6 * pixel if contour_cell is None else contour_cell
    k = channelised_field(shape, seed=seed)
    threshold = float(np.sqrt(1000.0))   # channels: above sqrt(k_channel k_background)
    t = {}

    t0 = time.perf_counter()
    cart = pebigrid.cartesian_grid_2d((nx, ny), (extent[1], extent[3]))
    t["cartesian"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    size = raster_size_function(k, extent, threshold=threshold, grow=2, smooth=2.0,
                                h_min=h_min, h_max=h_max)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")             # DistMesh convergence notes
        density = pebigrid.pebi_grid_2d(h_max, boundary=box,
                                        size_function=lambda p: size(p) / h_max, seed=seed)
    t["density"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    lines = raster_contours(np.log10(k), extent, np.log10(threshold), smooth=1.0,
                            min_length=4 * pixel, max_turn=90.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        contour = pebigrid.pebi_grid_2d(contour_cell, boundary=box, face_constraints=lines,
                                        fc_factor=0.6, interpolate_fc=True, seed=seed)
    t["contour"] = time.perf_counter() - t0

    grids = {"cartesian": cart, "density": density, "contour": contour}
    metrics = {name: preservation(G, k, extent, threshold) for name, G in grids.items()}
    return dict(field=k, extent=extent, threshold=threshold, size=size, lines=lines,
                grids=grids, metrics=metrics, timings=t)


def report(model: dict) -> str:
    """The table of cell counts and preservation metrics."""
    from scipy.ndimage import label

    k, thr = model["field"], model["threshold"]
    lab, n_raster = label(k > thr)
    spans = bool(np.intersect1d(lab[:, 0][lab[:, 0] > 0], lab[:, -1][lab[:, -1] > 0]).size)
    m = model["metrics"]
    n0 = m["cartesian"]["cells"]
    rows = [f"channelised field {k.shape[0]} x {k.shape[1]} pixels: {n_raster} channel "
            f"components, left-right connected: {spans}",
            f"{'grid':10} {'cells':>6} {'change':>7} {'chapter':>7} {'W1(log10 k)':>11} "
            f"{'components':>10} {'left-right':>10} {'time [s]':>8}"]
    for name, r in m.items():
        ch = f"{CHAPTER[name]:+.0%}" if name in CHAPTER else ""
        rows.append(f"{name:10} {r['cells']:6d} {r['cells'] / n0 - 1:+7.0%} {ch:>7} "
                    f"{r['w1']:11.4f} {r['components']:10d} {str(r['spans']):>10} "
                    f"{model['timings'][name]:8.2f}")
    return "\n".join(rows)


def save_picture(model: dict, path: Path) -> None:
    """The three grids coloured by ``log10 k`` (sampled per cell), one above the other."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    k, extent = model["field"], model["extent"]
    aspect = (extent[3] - extent[2]) / (extent[1] - extent[0])
    fig = Figure(figsize=(11.0, 3 * 11.0 * aspect + 1.5), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 1)
    lo, hi = np.log10(k.min()), np.log10(k.max())
    for ax, (name, G) in zip(axes, model["grids"].items()):
        v = np.log10(sample(k, extent, G.geometry.cell_centroids))
        r = model["metrics"][name]
        pebigrid.plot_grid(G, ax, cell_values=v, cmap="viridis", linewidth=0.15,
                           title=f"{name}: {r['cells']} cells, W1 = {r['w1']:.3f}, "
                                 f"{r['components']} channel components")
        ax.collections[0].set_clim(lo, hi)
    fig.savefig(path, dpi=130, format="png")


def main(argv: list[str] | None = None) -> list[Path]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("."), help="output folder")
    ap.add_argument("--seed", type=int, default=0, help="seed of the channelised field")
    ap.add_argument("--small", action="store_true", help="a 30 x 80 field (for the tests)")
    args = ap.parse_args(argv)
    model = build((30, 80) if args.small else SHAPE, seed=args.seed)
    print(report(model))
    args.out.mkdir(parents=True, exist_ok=True)
    files = []
    for name, G in model["grids"].items():
        if name != "cartesian":
            pebigrid.write(G, args.out / f"property_adapted_{name}.vtu")
            files.append(args.out / f"property_adapted_{name}.vtu")
    save_picture(model, args.out / "property_adapted_1_6_3.png")
    files.append(args.out / "property_adapted_1_6_3.png")
    for f in files:
        print("wrote", f)
    return files


if __name__ == "__main__":
    main()
