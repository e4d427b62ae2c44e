"""Validation of the options the CVT optimisers share (2D and 3D)."""

from __future__ import annotations

import numpy as np

from ..errors import OptionError


def check_cvt_options(max_iter, tol, method, callback) -> float:
    """Raise :class:`InvalidGeometryError` for a bad ``max_iter``, ``tol``, ``method`` or
    ``callback``; returns ``tol`` as a float."""
    if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) \
            or max_iter < 0:
        raise OptionError(f"max_iter must be a non-negative integer, got {max_iter!r}")
    try:
        tol = float(tol)
    except (TypeError, ValueError):
        raise OptionError(f"tol must be a number, got {tol!r}") from None
    if not (np.isfinite(tol) and tol >= 0):
        raise OptionError(f"tol must be finite and non-negative, got {tol!r}")
    if method not in ("lbfgs", "lloyd"):
        raise OptionError(f"method must be 'lbfgs' or 'lloyd', got {method!r}")
    if callback is not None and not callable(callback):
        raise OptionError(f"callback must be callable, got {type(callback).__name__}")
    return tol


def cvt_report(*, method, iterations, evaluations, stop, energies, gradient_norms,
               evaluation_counts, num_fixed, num_free, free, fixed, **extra) -> dict:
    """``G.info["cvt"]`` of :func:`~pebigrid.cpg_2d` and :func:`~pebigrid.cpg_3d`:
    ``free``/``fixed`` are ``(mean, max)`` centroid offsets; ``extra`` adds keys."""
    out = dict(method=method, iterations=iterations, evaluations=evaluations,
               converged=stop == "converged", stop_reason=stop, energies=energies,
               gradient_norms=gradient_norms, evaluation_counts=evaluation_counts,
               num_fixed=num_fixed, num_free=num_free, free_mean_offset=free[0],
               free_max_offset=free[1])
    out.update(extra)
    out.update(fixed_mean_offset=fixed[0], fixed_max_offset=fixed[1],
               site_order="fixed, then free")
    return out
