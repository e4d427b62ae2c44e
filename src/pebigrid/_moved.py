"""Old module paths that keep working after a move, with a :class:`DeprecationWarning`.

``import pebigrid.build`` (say) finds the module at its new home,
:mod:`pebigrid.builders.pebi_2d`, and registers the same module object under the old name,
so ``from pebigrid.build import pebi_grid_2d`` and ``pebigrid.build.pebi_grid_2d`` still
work.  The public names were never affected: ``pebigrid.pebi_grid_2d`` is the same function
wherever its module lives.  Old paths are removed two minor versions after the move.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

#: old module path -> new module path (moved in 0.2.0: docs/contributing.md)
MOVED = {
    "pebigrid.build": "pebigrid.builders.pebi_2d",
    "pebigrid.build_3d": "pebigrid.builders.pebi_3d",
    "pebigrid.structured": "pebigrid.builders.cartesian",
    "pebigrid.hierarchy_3d": "pebigrid.hierarchy",
    "pebigrid.edit": "pebigrid.grid.edit",
    "pebigrid.edit_cells": "pebigrid.grid.cells",
    "pebigrid.layered": "pebigrid.grid.layered",
    "pebigrid.geometry.grid_geometry": "pebigrid.grid.geometry",
    "pebigrid.geometry.geometry_3d": "pebigrid.grid.geometry_3d",
    "pebigrid.raster": "pebigrid.geomodel.raster",
    "pebigrid.plot3d": "pebigrid.plot.plot_3d",
    "pebigrid.casefile": "pebigrid.cases.casefile",
    "pebigrid.examples": "pebigrid.cases.examples",
}


class _Alias(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds a moved module under its old name; loading it returns the new module."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname not in MOVED:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec):
        new = MOVED[spec.name]
        warnings.warn(f"{spec.name} moved to {new}; import it from there (or use the "
                      "names pebigrid exports)", DeprecationWarning,
                      stacklevel=2)  # the import machinery's frames are skipped
        return importlib.import_module(new)

    def exec_module(self, module):
        pass  # the new module ran when it was imported


def install() -> None:
    """Put the alias finder on ``sys.meta_path`` (once)."""
    if not any(isinstance(f, _Alias) for f in sys.meta_path):
        sys.meta_path.append(_Alias())
