"""Pictures of grids with matplotlib (imported on first use; install ``pebigrid[plot]``).

:func:`plot_grid` draws a 2D grid into an Axes: cells as one ``PolyCollection``, faces as
one ``LineCollection``, faces on face constraints (faults, fractures) as a second, thicker
``LineCollection``, and cells on cell constraints (wells) filled in their own colour.  The
artists carry labels (``"cells"``, ``"faces"``, ``"face_constraints"``,
``"cell_constraints"``, ``"sites"``) so that they can be found again, e.g. in tests.
"""

from __future__ import annotations

import inspect
import os
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from .._deprecation import renamed
from ..errors import OptionError, PebigridError
from ..grid.core import Grid

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes

__all__ = ["plot_grid", "save_grid_png"]


@renamed(G="grid")
def plot_grid(
    grid: Grid,
    ax: Axes | None = None,
    *,
    cell_values: ArrayLike | None = None,
    show_sites: bool = False,
    face_color: Any = "white",
    edge_color: Any = "0.35",
    constraint_color: Any = "crimson",
    well_color: Any = "royalblue",
    linewidth: float = 0.6,
    cmap: Any = None,
    colorbar: bool = True,
    title: str | None = None,
    value_label: str | None = None,
    units: str = "m",
    legend: bool = True,
) -> Axes:
    """Draw a grid: cells, faces, face constraints and cell constraints.

    A 3D grid is drawn by :func:`~pebigrid.plot_grid_3d` (its faults, wells and outline,
    with ``edge_color``, ``well_color``, ``linewidth`` and ``title`` passed on; the
    options that only mean something in 2D must keep their defaults).

    Parameters
    ----------
    grid : Grid
        A 2D or 3D grid.
    ax : matplotlib.axes.Axes, optional
        Where to draw; by default a new pyplot figure (use :func:`save_grid_png`, or pass an
        Axes of a ``matplotlib.figure.Figure``, to stay clear of pyplot).
    cell_values : (num_cells,) array_like of float, optional
        A cell field to colour the cells with (NaN cells are left blank), with a colorbar.
        Cells on cell constraints are then outlined in ``well_color`` instead of filled.
    show_sites : bool
        Mark the generating point of each cell (cells without a site are skipped).
    face_color : matplotlib color
        Fill of the cells when ``cell_values`` is not given.
    edge_color : matplotlib color
        Colour of the faces.
    constraint_color : matplotlib color
        Colour of the faces with ``face_constraint >= 0``, drawn 3x thicker.
    well_color : matplotlib color
        Fill of the cells with ``cell_constraint >= 0``.
    linewidth : float [points]
        Width of the faces.
    cmap : matplotlib colormap or name, optional
        Colormap of ``cell_values``.
    colorbar : bool
        Add a colorbar for ``cell_values``.
    title : str, optional
    value_label : str, optional
        Label of the colorbar of ``cell_values`` (e.g. ``"permeability [mD]"``).
    units : str
        Length unit of the axis labels (``x [m]``, ``y [m]``).  Tick labels are written
        in full (``5403000``), never as an offset (``+5.4e6``): map coordinates read as
        they are.
    legend : bool
        A legend for the faults and wells, where the grid has any.

    Returns
    -------
    matplotlib.axes.Axes
        The Axes drawn into, with equal aspect ratio and limits set to the grid's extent.

    Raises
    ------
    OptionError
        For a 3D grid with a 2D-only option (``cell_values``, ``show_sites``,
        ``face_color``, ``constraint_color``, ``cmap``, ``colorbar``).
    PebigridError
        If ``cell_values`` does not have one value per cell.

    Notes
    -----
    Cell polygons come from :attr:`Grid.cell_nodes`, which expects the faces of each 2D
    cell in counter-clockwise order, as the builders give them.

    Examples
    --------
    >>> from matplotlib.figure import Figure
    >>> from pebigrid import cartesian_grid_2d
    >>> ax = plot_grid(cartesian_grid_2d((3, 2), (3.0, 2.0)), Figure().add_subplot())
    >>> [c.get_label() for c in ax.collections]
    ['cells', 'faces', 'face_constraints']
    """
    if not isinstance(grid, Grid):
        raise TypeError(f"plot_grid expects a pebigrid.Grid, got {type(grid).__name__}")
    if grid.dim == 3:
        return _plot_3d(grid, ax, dict(cell_values=cell_values, show_sites=show_sites,
                                       face_color=face_color,
                                       constraint_color=constraint_color, cmap=cmap,
                                       colorbar=colorbar),
                        dict(edge_color=edge_color, linewidth=linewidth,
                             well_color=well_color, title=title))
    from matplotlib.collections import LineCollection, PolyCollection

    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots()

    values = None
    if cell_values is not None:
        values = np.asarray(cell_values, dtype=np.float64).ravel()
        if values.size != grid.num_cells:
            raise PebigridError(f"cell_values must have one value per cell ({grid.num_cells}), "
                                f"got {values.size}")

    cn = grid.cell_nodes
    polygons = np.split(grid.nodes[cn.indices], cn.indptr[1:-1])
    wells = grid.cell_constraint >= 0
    cells = PolyCollection(polygons, edgecolors="none", label="cells", zorder=1)
    if values is None:
        colors = np.tile(np.asarray(_rgba(face_color)), (grid.num_cells, 1))
        colors[wells] = _rgba(well_color)
        cells.set_facecolor(colors)
    else:
        cells.set_array(np.ma.masked_invalid(values))
        if cmap is not None:
            cells.set_cmap(cmap)
    ax.add_collection(cells)

    segments = grid.nodes[grid.face_nodes.indices.reshape(-1, 2)]
    on_constraint = grid.face_constraint >= 0
    ax.add_collection(LineCollection(segments[~on_constraint], colors=edge_color,
                                     linewidths=linewidth, label="faces", zorder=2))
    ax.add_collection(LineCollection(segments[on_constraint], colors=constraint_color,
                                     linewidths=3 * linewidth, label="face_constraints",
                                     zorder=4))
    if values is not None and wells.any():
        ax.add_collection(PolyCollection([polygons[i] for i in np.flatnonzero(wells)],
                                         facecolors="none", edgecolors=well_color,
                                         linewidths=2 * linewidth, label="cell_constraints",
                                         zorder=3))
    if show_sites:
        ok = np.isfinite(grid.sites).all(axis=1)
        ax.scatter(grid.sites[ok, 0], grid.sites[ok, 1], s=4, c=edge_color, label="sites",
                   zorder=5)
    if values is not None and colorbar:
        bar = ax.figure.colorbar(cells, ax=ax)
        if value_label:
            bar.set_label(value_label)
    if legend and (on_constraint.any() or wells.any()):
        from matplotlib.lines import Line2D
        from matplotlib.patches import Patch

        handles = []
        if on_constraint.any():
            handles.append(Line2D([], [], color=constraint_color, lw=3 * linewidth,
                                  label="faults"))
        if wells.any():
            handles.append(Patch(facecolor=well_color if values is None else "none",
                                 edgecolor=well_color, label="well cells"))
        # a fixed corner: loc="best" costs seconds, testing every cell polygon for overlap
        ax.legend(handles=handles, loc="upper left", fontsize="small", framealpha=0.85)
    ax.set_xlabel(f"x [{units}]")
    ax.set_ylabel(f"y [{units}]")
    ax.ticklabel_format(axis="both", style="plain", useOffset=False)

    lo = grid.nodes.min(axis=0) if grid.num_nodes else np.zeros(2)
    hi = grid.nodes.max(axis=0) if grid.num_nodes else np.ones(2)
    pad = 0.02 * np.maximum(hi - lo, np.finfo(float).tiny)
    ax.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
    ax.set_ylim(lo[1] - pad[1], hi[1] + pad[1])
    ax.set_aspect("equal")
    if title is not None:
        ax.set_title(title)
    return ax


def _figure_size(grid: Grid) -> tuple[float, float]:
    """8 inches wide, the height from the grid's extent (an outline 3 km x 9 km is drawn
    tall, not squeezed into a 4:3 frame), with room for the labels."""
    if grid.num_nodes == 0:
        return (8.0, 6.0)
    w, h = np.ptp(grid.nodes, axis=0)
    aspect = float(h / w) if w > 0 else 1.0
    return (8.0, float(np.clip(6.5 * aspect + 1.2, 3.0, 12.0)))


def _rgba(color: Any) -> tuple[float, float, float, float]:
    from matplotlib.colors import to_rgba

    return to_rgba(color)


def _is_default(value, default) -> bool:
    return value is default or (not isinstance(value, np.ndarray)
                                and type(value) is type(default) and value == default)


def _plot_3d(grid: Grid, ax, only_2d: dict, shared: dict) -> Axes:
    """:func:`plot_grid` of a 3D grid: by :func:`~pebigrid.plot_grid_3d`, with the options
    both draw (those left at :func:`plot_grid`'s defaults keep ``plot_grid_3d``'s)."""
    from .plot_3d import plot_grid_3d

    defaults = {n: p.default for n, p in inspect.signature(plot_grid).parameters.items()}
    given = [k for k, v in only_2d.items() if not _is_default(v, defaults[k])]
    if given:
        raise OptionError(f"plot_grid: {', '.join(given)} draw 2D grids only; for this "
                          "3D grid see pebigrid.plot_grid_3d")
    kw = {k: v for k, v in shared.items()
          if k in ("well_color", "title") or not _is_default(v, defaults[k])}
    return plot_grid_3d(grid, ax, **kw)


@renamed(G="grid")
def save_grid_png(grid: Grid, path: str | os.PathLike, *, dpi: float = 150,
                  figsize: tuple[float, float] | None = None, **kw: Any) -> None:
    """Draw a grid with :func:`plot_grid` and save it as a PNG, headless (a 3D grid with
    :func:`~pebigrid.save_grid_3d_png`, ``title`` passed on).

    Uses the Agg canvas on a ``matplotlib.figure.Figure`` of its own, so it works without a
    display and leaves pyplot's state (current figure, backend) untouched.

    Parameters
    ----------
    grid : Grid
    path : str, os.PathLike or a binary file object
    dpi : float
    figsize : (2,) tuple of float [inches], optional
        Default: 8 inches wide, as tall as the grid's aspect ratio asks (3 to 12 inches).
    **kw
        Passed to :func:`plot_grid`.
    """
    if isinstance(grid, Grid) and grid.dim == 3:
        from .plot_3d import save_grid_3d_png

        extra = sorted(set(kw) - {"title"})
        if extra:
            raise OptionError(f"save_grid_png: {', '.join(extra)} draw 2D grids only; for "
                              "this 3D grid see pebigrid.save_grid_3d_png")
        save_grid_3d_png(grid, path, title=kw.get("title"))
        return
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize or _figure_size(grid), layout="constrained")
    FigureCanvasAgg(fig)
    plot_grid(grid, fig.add_subplot(), **kw)
    fig.savefig(path if hasattr(path, "write") else os.fspath(path), dpi=dpi, format="png")
