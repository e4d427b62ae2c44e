"""Pictures of grids: ``plot_2d`` (matplotlib), ``plot_3d`` (matplotlib or pyvista)."""

from __future__ import annotations

from .._lazy import lazy_exports

_NAMES = {
    "plot_grid": ".plot_2d",
    "save_grid_png": ".plot_2d",
    "plot_grid_3d": ".plot_3d",
    "save_grid_3d_png": ".plot_3d",
}

__all__ = list(_NAMES)
__getattr__, __dir__ = lazy_exports(__name__, _NAMES)
