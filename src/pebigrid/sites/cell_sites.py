"""Sites whose cells trace cell constraints (well paths): ``line_sites_2d``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._options import flags
from .._deprecation import renamed
from ..errors import OptionError

__all__ = ["LineSites2D", "line_sites_2d"]


@dataclass(frozen=True, eq=False)
class LineSites2D:
    """Sites generated for cell constraints (see :func:`line_sites_2d`).

    Attributes
    ----------
    sites : (n, 2) float [m]
        Sites along the paths, path by path, in order along each path.
    spacing : (n,) float [m]
        Local distance between consecutive sites (MRST ``cGs``): background sites closer
        than this are conflicts.
    site_constraint : (n,) int
        Index of the user's cell constraint of every site.
    protection : (k, 2) float [m]
        Protection sites (two per constraint site, offset normal to the path), if asked.
    protection_spacing : (k,) float [m]
        Conflict radius of every protection site.
    """

    sites: NDArray[np.float64]
    spacing: NDArray[np.float64]
    site_constraint: NDArray[np.int64]
    protection: NDArray[np.float64]
    protection_spacing: NDArray[np.float64]


@renamed(paths="cell_constraints", interpolate="interpolate_cc", size_function="cc_rho")
def line_sites_2d(cell_constraints, cell_size, *, prot_layer: bool = False, prot_d=None,
                  interpolate_cc=False, cc_rho=None) -> LineSites2D:
    """Sites spaced ``cell_size`` along each path, whose cells then trace it.

    Parameters
    ----------
    cell_constraints : sequence of (k, 2) array_like of float [m]
        Cell constraints (well paths); a single point is a vertical well.
    cell_size : float [m]
        Target distance between consecutive sites.
    prot_layer : bool, default False
        Add protection sites at distance ``prot_d`` on both sides of every site, so
        the constrained cells are about ``prot_d`` wide and centred on the path.
    prot_d : float [m] or callable, optional
        Protection offset (default ``cell_size``); a callable ``prot_d(xy)`` is evaluated
        at the sites.
    interpolate_cc : bool or sequence of bool, default False
        Per path: place sites by arc length along the whole path (corners are cut)
        instead of subdividing each segment separately (which keeps a site at every
        corner).
    cc_rho : callable, optional
        ``size_function(xy) -> factor`` multiplying ``cell_size`` along the paths.

    Returns
    -------
    LineSites2D

    See Also
    --------
    MRST ``lineSites2D``.
    """
    from ..geometry.polylines import as_polylines

    h0 = float(cell_size)
    if not (np.isfinite(h0) and h0 > 0):
        raise OptionError(f"cell_size must be a positive number, got {cell_size!r}")
    cell_constraints = as_polylines(cell_constraints, "cell_constraints", allow_points=True)
    interp = flags("interpolate_cc", interpolate_cc, len(cell_constraints))
    sites, spacing, owner, normals = [], [], [], []
    for c, path in enumerate(cell_constraints):
        path = np.asarray(path, dtype=float).reshape(-1, 2)
        if len(path) == 1:
            sites.append(path)
            h = h0 * (float(np.asarray(cc_rho(path)).ravel()[0])
                      if cc_rho else 1.0)
            spacing.append([h])
            owner.append([c])
            normals.append(np.full((1, 2), np.nan))
            continue
        seg = np.diff(path, axis=0)
        sl = np.linalg.norm(seg, axis=1)
        cum = np.concatenate([[0], np.cumsum(sl)])
        if interp[c]:
            s = _equidistribute(path, cum, 0.0, cum[-1], h0, cc_rho)
        else:
            s = np.concatenate([_equidistribute(path, cum, cum[k], cum[k + 1], h0,
                                                cc_rho)[:-1]
                                for k in range(len(seg))] + [[cum[-1]]])
        k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
        t = (s - cum[k]) / sl[k]
        pts = path[k] + t[:, None] * seg[k]
        d = np.diff(pts, axis=0)
        dl = np.linalg.norm(d, axis=1)
        sp = np.empty(len(pts))
        sp[0] = dl[0]
        sp[-1] = dl[-1]
        sp[1:-1] = np.maximum(dl[:-1], dl[1:])
        tang = np.zeros_like(pts)
        tang[:-1] += d / dl[:, None]
        tang[1:] += d / dl[:, None]
        tang /= np.linalg.norm(tang, axis=1)[:, None]
        sites.append(pts)
        spacing.append(sp)
        owner.append(np.full(len(pts), c))
        normals.append(np.column_stack([-tang[:, 1], tang[:, 0]]))
    S = np.vstack(sites) if sites else np.zeros((0, 2))
    sp = np.concatenate(spacing) if spacing else np.zeros(0)
    own = np.concatenate(owner).astype(np.int64) if owner else np.zeros(0, np.int64)
    nrm = np.vstack(normals) if normals else np.zeros((0, 2))
    prot = np.zeros((0, 2))
    prot_sp = np.zeros(0)
    if prot_layer and len(S):
        if prot_d is None:
            dist = sp.copy()
        elif callable(prot_d):
            dist = np.asarray(prot_d(S), dtype=float).reshape(-1)
        else:
            dist = np.full(len(S), float(prot_d))
        if not np.all(np.isfinite(dist) & (dist > 0)):
            raise OptionError("prot_d must be positive")
        ok = np.isfinite(nrm).all(axis=1)
        prot = np.vstack([S[ok] + dist[ok, None] * nrm[ok], S[ok] - dist[ok, None] * nrm[ok]])
        prot_sp = np.concatenate([dist[ok], dist[ok]])
    return LineSites2D(S, sp, own, prot, prot_sp)


def _equidistribute(path, cum, s0, s1, h0, size_function):
    """Arc-length positions from s0 to s1 (both included), spaced by the size field."""
    n = 64
    s = np.linspace(s0, s1, n)
    if size_function is None:
        h = np.full(n, h0)
    else:
        k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(path) - 2)
        seg = path[k + 1] - path[k]
        t = (s - cum[k]) / np.maximum(cum[k + 1] - cum[k], 1e-300)
        h = h0 * np.asarray(size_function(path[k] + t[:, None] * seg), dtype=float).ravel()
    w = np.concatenate([[0], np.cumsum(np.diff(s) * 0.5 * (1 / h[1:] + 1 / h[:-1]))])
    m = max(1, int(np.round(w[-1])))
    return np.interp(np.arange(m + 1) * w[-1] / m, w, s)


#: the name before 0.2 (kept as an alias)
CellSites = LineSites2D
