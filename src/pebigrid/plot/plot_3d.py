"""Pictures of 3D grids with matplotlib (imported on first use; install ``pebigrid[plot]``).

:func:`plot_grid_3d` draws a 3D grid into a matplotlib 3D Axes as
``Poly3DCollection`` artists: the outer surface of the grid (``"hull"``), the faces on
face constraints (fault surfaces, one colour per surface, ``"face_constraints"``) and the
outer surface of the cells on cell constraints (well cells, ``"cell_constraints"``).  A
``cutaway`` plane hides the cells on one side of it, so the picture opens the grid up the
way the chapter's Figures 1.23 and 1.24 do (given in the grid's coordinates).  Grids whose
z is depth (layered grids) are drawn the right way up, at z = -depth, the axis labelled
``-depth``.  For large grids or interactive work write a ``.vtu`` (:func:`pebigrid.write`)
and open it in ParaView.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._deprecation import renamed
from ..errors import PebigridError
from ..grid.core import Grid
from ..grid.vertical import grid_vertical

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes

__all__ = ["plot_grid_3d", "save_grid_3d_png"]

_DEFAULT_COLORS = ("crimson", "darkorange", "seagreen", "mediumpurple", "goldenrod",
                   "teal", "deeppink", "olive")


def _selection(spec: Any, labels: NDArray[np.int64], n: int, what: str) -> NDArray[np.bool_]:
    """A boolean mask from ``None``, ``"constraints"``, a mask or an index array."""
    if spec is None:
        return np.zeros(n, dtype=bool)
    if isinstance(spec, str):
        if spec != "constraints":
            raise PebigridError(f"{what} must be None, 'constraints', a boolean mask or "
                                f"indices, got {spec!r}")
        return labels >= 0
    arr = np.asarray(spec)
    if arr.dtype == bool:
        if arr.shape != (n,):
            raise PebigridError(f"{what} as a boolean mask must have shape ({n},), got "
                                f"{arr.shape}")
        return arr.copy()
    try:
        idx = arr.astype(np.int64, casting="safe").ravel()
    except TypeError:
        raise PebigridError(f"{what} must be None, 'constraints', a boolean mask or "
                            f"integer indices, got an array of {arr.dtype}") from None
    if idx.size and (idx.min() < -n or idx.max() >= n):
        raise PebigridError(f"{what}: indices must lie in [0, {n}), got {idx.min()}.."
                            f"{idx.max()}")
    mask = np.zeros(n, dtype=bool)
    mask[idx] = True
    return mask


def _cut_mask(G: Grid, cutaway: Any) -> NDArray[np.bool_]:
    """Cells kept by a cutaway plane ``(point, normal)``: those not on the normal's side."""
    if cutaway is None:
        return np.ones(G.num_cells, dtype=bool)
    try:
        point, normal = cutaway
        p = np.asarray(point, dtype=np.float64).ravel()
        nrm = np.asarray(normal, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise PebigridError(f"cutaway must be (point, normal), two 3-vectors, got "
                            f"{cutaway!r}") from None
    if p.shape != (3,) or nrm.shape != (3,) or not np.all(np.isfinite(np.r_[p, nrm])) \
            or not np.any(nrm):
        raise PebigridError(f"cutaway must be (point, normal), two finite 3-vectors with a "
                            f"non-zero normal, got {cutaway!r}")
    return (G.geometry.cell_centroids - p) @ nrm <= 0.0


def _surface_of(G: Grid, inside: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Faces with exactly one neighbour in ``inside`` (outside the domain counts as out)."""
    nb = G.neighbors
    ins = np.zeros(nb.shape, dtype=bool)
    ok = nb >= 0
    ins[ok] = inside[nb[ok]]
    return ins[:, 0] != ins[:, 1]


@renamed(G="grid")
def plot_grid_3d(
    grid: Grid,
    ax: Axes | None = None,
    *,
    faces: str | ArrayLike | None = "constraints",
    cells: str | ArrayLike | None = "constraints",
    cutaway: tuple[ArrayLike, ArrayLike] | None = None,
    hull: bool = True,
    hull_color: Any = "khaki",
    hull_alpha: float = 0.35,
    edge_color: Any = "0.3",
    linewidth: float = 0.2,
    face_colors: Sequence[Any] | None = None,
    well_color: Any = "royalblue",
    view: tuple[float, float] | None = None,
    title: str | None = None,
) -> Axes:
    """Draw a 3D grid: its outer surface, labelled fault faces and well cells.

    Parameters
    ----------
    grid : Grid
        A 3D grid.
    ax : mpl_toolkits.mplot3d.axes3d.Axes3D, optional
        Where to draw; by default a new pyplot figure with a 3D Axes (pass
        ``Figure().add_subplot(projection="3d")`` to stay clear of pyplot).
    faces : None, ``"constraints"``, (num_faces,) bool or sequence of int
        Faces to draw in colour: by default those with ``face_constraint >= 0``, one
        colour per constraint (fault surface); a mask or indices draw the chosen faces in
        the first colour of ``face_colors``.
    cells : None, ``"constraints"``, (num_cells,) bool or sequence of int
        Cells to draw as a solid in ``well_color`` (their outer faces): by default those
        with ``cell_constraint >= 0`` (well cells).
    cutaway : (point, normal), each (3,) array_like of float [m], optional
        Hide every cell whose centroid lies strictly on the side of the plane through
        ``point`` that ``normal`` points to: the hull becomes the outer surface of the
        cells left, cut surface included.  The coloured ``faces`` and ``cells`` are drawn
        whole, on top of the hull, so the cut reveals them.
    hull : bool
        Draw the outer surface of the (kept) cells, translucent, beneath the coloured
        faces and cells (``ax.computed_zorder`` is switched off for that).
    hull_color : matplotlib color
    hull_alpha : float in [0, 1]
        Opacity of the hull.
    edge_color : matplotlib color
        Colour of the polygon edges.
    linewidth : float [points]
        Width of the polygon edges.
    face_colors : sequence of matplotlib colors, optional
        Colours of face constraints 0, 1, ... (cycled); default crimson, darkorange, ...
    well_color : matplotlib color
        Fill of the selected cells.
    view : (elev, azim) [degrees], optional
        Passed to ``ax.view_init``.
    title : str, optional

    Returns
    -------
    mpl_toolkits.mplot3d.axes3d.Axes3D
        The Axes, with limits and box aspect set to the grid's extent.  Its collections
        are labelled ``"hull"``, ``"face_constraints"`` and ``"cell_constraints"`` (each
        only when it has polygons).

    Raises
    ------
    PebigridError
        For a 2D grid (use :func:`pebigrid.plot_grid`), an Axes that is not 3D, or a
        malformed ``faces``, ``cells`` or ``cutaway``.

    See Also
    --------
    pebigrid.plot_grid : the 2D picture.
    MRST ``plotGrid``, ``plotFaces`` (the chapter's 3D figures).

    Examples
    --------
    >>> from matplotlib.figure import Figure
    >>> from pebigrid.builders.cartesian import cartesian_grid_3d
    >>> grid = cartesian_grid_3d((4, 4, 4), (1.0, 1.0, 1.0))
    >>> ax = Figure().add_subplot(projection="3d")
    >>> ax = plot_grid_3d(grid, ax, cells=[0, 1], cutaway=([0.5, 0.5, 0.5], [1, 0, 0]))
    >>> [c.get_label() for c in ax.collections]
    ['hull', 'cell_constraints']
    """
    if not isinstance(grid, Grid):
        raise TypeError(f"plot_grid_3d expects a pebigrid.Grid, got {type(grid).__name__}")
    if grid.dim != 3:
        raise PebigridError(f"plot_grid_3d draws 3D grids, got a {grid.dim}D grid; use "
                            f"pebigrid.plot_grid")
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    if ax is None:
        import matplotlib.pyplot as plt

        ax = plt.figure().add_subplot(projection="3d")
    if not hasattr(ax, "zaxis"):
        raise PebigridError("plot_grid_3d needs a 3D Axes: add_subplot(projection='3d')")

    keep = _cut_mask(grid, cutaway)
    # draw in the order added (hull, faults, wells): matplotlib's per-collection depth
    # sort would put the translucent hull over the wells it surrounds
    ax.computed_zorder = False

    fn = grid.face_nodes
    nodes = _drawn_nodes(grid)
    polygons = np.split(nodes[fn.indices], fn.indptr[1:-1]) if grid.num_faces else []

    def add(mask: NDArray[np.bool_], label: str, **style: Any) -> None:
        idx = np.flatnonzero(mask)
        if not idx.size:
            return
        coll = Poly3DCollection([polygons[i] for i in idx], label=label,
                                edgecolors=edge_color, linewidths=linewidth,
                                zorder=len(ax.collections) + 1, **style)
        ax.add_collection3d(coll)

    if hull:
        add(_surface_of(grid, keep), "hull", facecolors=hull_color, alpha=hull_alpha)
    fmask = _selection(faces, grid.face_constraint, grid.num_faces, "faces")
    if fmask.any():
        colors = list(face_colors) if face_colors is not None else list(_DEFAULT_COLORS)
        if not colors:
            raise PebigridError("face_colors must not be empty")
        from matplotlib.colors import to_rgba

        if isinstance(faces, str):
            which = grid.face_constraint[fmask] % len(colors)
        else:
            which = np.zeros(int(fmask.sum()), dtype=np.int64)
        rgba = np.array([to_rgba(c) for c in colors])[which]
        add(fmask, "face_constraints", facecolors=rgba)
    cmask = _selection(cells, grid.cell_constraint, grid.num_cells, "cells")
    if cmask.any():
        add(_surface_of(grid, cmask), "cell_constraints", facecolors=well_color)

    lo = nodes.min(axis=0) if grid.num_nodes else np.zeros(3)
    hi = nodes.max(axis=0) if grid.num_nodes else np.ones(3)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(np.maximum(hi - lo, 1e-12 * max(float(np.ptp(grid.nodes)), 1.0))))
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("-depth" if grid_vertical(grid) == "depth" else "z")
    if view is not None:
        ax.view_init(*view)
    if title is not None:
        ax.set_title(title)
    return ax


def _drawn_nodes(grid: Grid) -> NDArray[np.float64]:
    """The nodes as drawn: up is up, so a grid whose z is depth is drawn at z = -depth."""
    return grid.nodes * [1.0, 1.0, -1.0] if grid_vertical(grid) == "depth" else grid.nodes


@renamed(G="grid")
def save_grid_3d_png(
    grid: Grid,
    path: Any,
    *,
    faces: Any = "constraints",
    cells: Any = "constraints",
    cutaway: tuple[ArrayLike, ArrayLike] | None = None,
    backend: str = "auto",
    title: str | None = None,
    window_size: tuple[int, int] = (1200, 900),
) -> str:
    """Write a picture of a 3D grid: its surface, the fault faces and the well cells.

    Parameters
    ----------
    grid : Grid
        A 3D grid.
    path : str or os.PathLike
        The PNG to write.
    faces, cells, cutaway
        As :func:`plot_grid_3d`.
    backend : {"auto", "pyvista", "matplotlib"}, default "auto"
        ``"auto"``: pyvista (VTK rendering, off-screen) when it is installed, otherwise
        matplotlib (:func:`plot_grid_3d`).
    title : str, optional
    window_size : (int, int), default (1200, 900)
        Picture size in pixels (pyvista; matplotlib uses 8 x 6 inches at 150 dpi).

    Returns
    -------
    str
        The backend used.

    Raises
    ------
    PebigridError
        A 2D grid, an unknown backend, or ``"pyvista"`` asked for but not installed.
    """
    import importlib.util
    import os

    if grid.dim != 3:
        raise PebigridError("save_grid_3d_png draws 3D grids (use save_grid_png in 2D)")
    if backend not in ("auto", "pyvista", "matplotlib"):
        raise PebigridError(f"backend must be 'auto', 'pyvista' or 'matplotlib', got "
                            f"{backend!r}")
    have_pv = importlib.util.find_spec("pyvista") is not None
    if backend == "pyvista" and not have_pv:
        raise PebigridError("backend='pyvista' needs pyvista: pip install pyvista")
    path = os.fspath(path)
    if backend == "matplotlib" or (backend == "auto" and not have_pv):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=(8.0, 6.0), layout="constrained")
        FigureCanvasAgg(fig)
        plot_grid_3d(grid, fig.add_subplot(projection="3d"), faces=faces, cells=cells,
                     cutaway=cutaway, title=title)
        fig.savefig(path, dpi=150, format="png")
        return "matplotlib"

    import pyvista as pv

    keep = _cut_mask(grid, cutaway)
    fn = grid.face_nodes
    counts = np.diff(fn.indptr)

    def polydata(mask: NDArray[np.bool_]):
        idx = np.flatnonzero(mask)
        rows = np.repeat(idx, counts[idx])
        starts = np.repeat(fn.indptr[idx], counts[idx])
        within = np.arange(rows.size) - np.repeat(np.cumsum(counts[idx]) - counts[idx],
                                                  counts[idx])
        nodes = fn.indices[starts + within]
        lengths = counts[idx]
        cell_arr = np.insert(nodes, np.cumsum(np.r_[0, lengths[:-1]]), lengths)
        return pv.PolyData(_drawn_nodes(grid), faces=cell_arr.astype(np.int64))

    plotter = pv.Plotter(off_screen=True, window_size=list(window_size))
    surface = _surface_of(grid, keep)
    if surface.any():
        plotter.add_mesh(polydata(surface), color="lightgrey", opacity=0.25,
                         show_edges=True, edge_color="grey")
    fmask = _selection(faces, grid.face_constraint, grid.num_faces, "faces")
    for c in np.unique(grid.face_constraint[fmask]):
        m = fmask & (grid.face_constraint == c)
        plotter.add_mesh(polydata(m), color=_DEFAULT_COLORS[int(c) % len(_DEFAULT_COLORS)]
                         if c >= 0 else _DEFAULT_COLORS[0], show_edges=True)
    cmask = _selection(cells, grid.cell_constraint, grid.num_cells, "cells")
    if cmask.any():
        plotter.add_mesh(polydata(_surface_of(grid, cmask)), color="#1f77b4", show_edges=True)
    if title:
        plotter.add_text(title, font_size=10)
    plotter.screenshot(path)
    plotter.close()
    return "pyvista"
