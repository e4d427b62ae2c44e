"""Compile pebigrid's numba kernels ahead of use, stage by stage.

pebigrid's loops over cells and faces are numba kernels, compiled to machine code the first
time they run and kept in numba's on-disk cache (``__pycache__`` beside the sources, or
``NUMBA_CACHE_DIR``).  The first build after an install therefore spends most of its time
compiling -- about 25 s for the 2D kernels and 40 s more for the 3D ones on a 2-core
machine of 2026 -- and every later run loads them in a fraction of a second.

:func:`warm_up` does that compilation at a moment of the user's choosing (``pebigrid
warm-up``; the command line does it by itself, with a note, when a build finds the cache
cold): it builds a few small grids that run the same kernels, with the same argument types,
as the builders do, and reports each stage.  :func:`kernels_cached` tells whether the
cache already holds a scope's kernels.

Examples
--------
>>> from pebigrid.warmup import STAGES
>>> [name for name, scope, _ in STAGES][:2]
['2D Voronoi cells', '2D faults and wells']
"""

from __future__ import annotations

import time
from typing import Callable, Iterable

import numpy as np

__all__ = ["STAGES", "kernels_cached", "warm_up"]

#: an L-shaped outline: the clipping of cells by a non-convex boundary runs too
_L_SHAPE = [[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 1.0], [1.0, 2.0], [0.0, 2.0]]


def _voronoi_2d() -> None:
    from .voronoi.clipped_2d import clipped_pebi_2d

    rng = np.random.default_rng(0)
    clipped_pebi_2d(rng.random((200, 2)) * 2.0, _L_SHAPE)


def _faults_2d() -> None:
    from .builders.pebi_2d import pebi_grid_2d

    faults = [[[0.2, 0.3], [1.7, 0.6]], [[0.5, 0.1], [0.6, 1.6]]]
    wells = [[[0.2, 1.2], [0.8, 1.5]], [[1.5, 0.3]]]
    pebi_grid_2d(0.15, face_constraints=faults, cell_constraints=wells,
                 boundary=_L_SHAPE, interpolate_fc=True)
    pebi_grid_2d(0.15, face_constraints=faults, boundary=_L_SHAPE)


def _composite_2d() -> None:
    from .builders.pebi_2d import composite_pebi_grid_2d

    composite_pebi_grid_2d(0.15, face_constraints=[[[0.2, 0.3], [1.7, 0.6]]],
                           cell_constraints=[[[0.2, 1.2], [0.8, 1.5]]], boundary=_L_SHAPE)


def _centroidal_2d() -> None:
    from .builders.pebi_2d import pebi_grid_2d
    from .optimize.cvt import cpg_2d

    rng = np.random.default_rng(0)
    cpg_2d(rng.random((60, 2)), _L_SHAPE, max_iter=3)
    pebi_grid_2d(0.2, face_constraints=[[[0.2, 0.3], [1.7, 0.6]]],
                 boundary=_L_SHAPE, optimize="cvt")


def _voronoi_3d() -> None:
    from .voronoi.clipped_3d import clipped_pebi_3d

    rng = np.random.default_rng(0)
    s = rng.random((150, 3)) * [2.0, 2.0, 1.0]
    s = s[(s[:, 0] < 1) | (s[:, 1] < 1)]
    clipped_pebi_3d(s, (_L_SHAPE, 0.0, 1.0))


def _wells_faults_3d() -> None:
    from .builders.pebi_3d import composite_pebi_grid_3d

    well = [[0.1, 0.45, 0.55], [0.9, 0.45, 0.55]]
    fault = [[0.5, -1.0, -1.0], [0.5, 2.0, -1.0], [0.5, 2.0, 2.0], [0.5, -1.0, 2.0]]
    composite_pebi_grid_3d(0.25, (1.0, 1.0, 1.0), cell_constraints=[well])
    composite_pebi_grid_3d(0.25, (1.0, 1.0, 1.0), face_constraints=[fault],
                           cell_constraints=[well])


#: ``(name, scope, build)``: the stages of :func:`warm_up`, in order
STAGES: list[tuple[str, str, Callable[[], None]]] = [
    ("2D Voronoi cells", "2d", _voronoi_2d),
    ("2D faults and wells", "2d", _faults_2d),
    ("2D composite grids", "2d", _composite_2d),
    ("2D centroidal optimisation", "2d", _centroidal_2d),
    ("3D Voronoi cells", "3d", _voronoi_3d),
    ("3D wells and faults", "3d", _wells_faults_3d),
]

# one kernel per scope that every build of the scope compiles: its cache entry stands for
# the scope's
_SENTINELS = {
    "2d": ("pebigrid.voronoi._kernels", "clip_cells_grid_rows"),
    "3d": ("pebigrid.voronoi._kernels_clip3d", "_clip_part"),
}


def kernels_cached(scope: str = "2d") -> bool | None:
    """Whether numba's cache holds the compiled kernels of ``scope`` (``"2d"`` or ``"3d"``)
    for the installed sources: ``False`` means the next build compiles them first.

    ``None`` when it cannot tell (numba's cache layout is not the one this function reads).
    """
    import importlib

    if scope not in _SENTINELS:
        raise ValueError(f"scope must be one of {sorted(_SENTINELS)}, got {scope!r}")
    module, name = _SENTINELS[scope]
    try:
        kernel = getattr(importlib.import_module(module), name)
        cache = kernel._cache if kernel._cache is not None else None
        if cache is None or not hasattr(cache, "_cache_file"):
            return None
        return bool(cache._cache_file._load_index())  # {} when absent or stale
    except Exception:  # noqa: BLE001 -- private numba internals: unknown is an answer
        return None


def warm_up(scopes: Iterable[str] = ("2d", "3d"),
            progress: Callable[[str, int, int], None] | None = None
            ) -> list[tuple[str, float]]:
    """Compile the numba kernels of ``scopes`` by building small grids, stage by stage.

    Parameters
    ----------
    scopes : iterable of str
        ``"2d"`` (clipped Voronoi cells, conforming and composite builders, centroidal
        optimisation) and/or ``"3d"`` (3D cells, wells and fault surfaces).
    progress : callable, optional
        Called as ``progress(stage_name, stage_number, num_stages)`` before each stage
        (numbered from 1).

    Returns
    -------
    list of (str, float)
        Each stage run and its seconds; a stage whose kernels are cached takes well under
        a second.

    Examples
    --------
    >>> times = warm_up(["2d"])
    >>> [name for name, _ in times]
    ['2D Voronoi cells', '2D faults and wells', '2D composite grids', '2D centroidal optimisation']
    """
    import warnings

    wanted = set(scopes)
    unknown = wanted - set(_SENTINELS)
    if unknown:
        raise ValueError(f"unknown scope(s) {sorted(unknown)}: use '2d' and/or '3d'")
    stages = [s for s in STAGES if s[1] in wanted]
    times = []
    for k, (name, _, build) in enumerate(stages, 1):
        if progress is not None:
            progress(name, k, len(stages))
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # small grids: their notes are not the user's
            build()
        times.append((name, time.perf_counter() - t0))
    return times
