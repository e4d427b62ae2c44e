"""Centroidal PEBI grids in 3D: the CVT energy of a convex polyhedral domain and its
minimisation, :func:`cpg_3d` (MRST ``upr``'s ``CPG3D``).

The energy of sites ``s_i`` with Voronoi cells ``V_i`` (clipped to the domain) and density
``rho`` is ``E = sum_i ∫_{V_i} rho |x - s_i|^2 dx``; its gradient is
``dE/ds_i = 2 m_i (s_i - c_i)`` with ``m_i`` the cell's mass and ``c_i`` its mass centroid
(the terms from the moving cell boundaries cancel).  Both come from one mirrored Voronoi
diagram (:func:`pebigrid.mirrored_pebi_3d`'s pipeline, without building a Grid) and one
pass over its faces in a numba kernel (:mod:`pebigrid.optimize._cvt_3d_kernels`): every
cell is split into tetrahedra from its site to the fan triangles of its faces, integrated
exactly for a uniform density and exactly for the linear interpolant of any other density.

The minimiser is L-BFGS preconditioned by the Lloyd step (the initial inverse Hessian is
``1 / (2 m_i)``, so the first step is exactly Lloyd's), with a backtracking line search
that projects moved sites back into the domain and accepts a step only if the energy
decreases enough (Armijo), so the energy never increases.  ``method="lloyd"`` is plain
Lloyd iteration ``s_i <- c_i``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InternalError, InvalidGeometryError, OptionError
from ..geometry.polygons import as_points
from ..geometry.polyhedra import ConvexPolyhedron, as_convex_polyhedron
from ..grid.core import Grid, read_only
from ..voronoi.mirrored_3d import (
    Diagram,
    diagram_grid,
    mirrored_diagram,
    sites_inside,
)
from ._lbfgs import iterate, lbfgs_step
from ._options import check_cvt_options, cvt_report

__all__ = ["cpg_3d", "cvt_energy_3d"]

Density = Callable[[NDArray[np.float64]], ArrayLike]
Callback = Callable[[int, float, float], "bool | None"]

_MEMORY = 8           # L-BFGS pairs
_ARMIJO = 1e-4        # sufficient-decrease constant
_MAX_BACKTRACK = 20   # step reductions before the line search gives up
_MARGIN = 1e-3        # moved sites stay this many mean spacings inside the domain
_SNAP_TOL = 1e-11
_DUPLICATE_TOL = 1e-9


@dataclass
class _Integrals:
    mass: NDArray[np.float64]     # (n,)
    m1: NDArray[np.float64]       # (n, 3): ∫ rho (x - s)
    j: NDArray[np.float64]        # (n,): ∫ rho |x - s|^2
    volume: NDArray[np.float64]   # (n,)
    diagram: Diagram

    @property
    def energy(self) -> float:
        return float(np.sum(self.j))


class _Problem:
    """The domain, tolerances and density of one energy."""

    def __init__(self, boundary, density):
        self.dom: ConvexPolyhedron = as_convex_polyhedron(boundary)
        if density is not None and not callable(density):
            raise OptionError(
                f"density must be callable (points -> values), got {type(density).__name__}")
        self.density = density
        L = self.dom.diameter
        ulp = 64.0 * np.finfo(float).eps * float(np.abs(self.dom.vertices).max())
        self.r_snap = max(_SNAP_TOL * L, ulp)
        self.tol_out = max(1e-10 * L, 4 * ulp)

    def rho(self, local: NDArray[np.float64], what: str) -> NDArray[np.float64]:
        vals = np.asarray(self.density(local + self.dom.centre), dtype=np.float64)
        if vals.shape != (len(local),):
            vals = vals.reshape(-1)
            if vals.size != len(local):
                raise OptionError(
                    f"density must return one value per point: got {vals.size} values for "
                    f"{len(local)} points")
        bad = np.flatnonzero(~(np.isfinite(vals) & (vals > 0)))
        if bad.size:
            k = int(bad[0])
            p = local[k] + self.dom.centre
            raise OptionError(
                f"density must be finite and positive; it is {vals[k]!r} at the {what} "
                f"({p[0]:.9g}, {p[1]:.9g}, {p[2]:.9g}) ({bad.size} bad values)")
        return vals

    def integrate(self, pts: NDArray[np.float64]) -> _Integrals:
        """Energy integrals of the sites ``pts`` (local frame)."""
        from . import _cvt_3d_kernels as K

        diag = mirrored_diagram(pts, self.dom, self.r_snap, self.tol_out)
        n = len(pts)
        cptr, cfaces, csign = K.cell_face_csr(diag.face_a, diag.face_b, n)
        nodes = np.ascontiguousarray(diag.nodes)
        fcent = K.face_centres(diag.face_ptr, diag.face_nodes, nodes)
        if self.density is None:
            one = np.ones(1)
            out = K.cell_moments(cptr, cfaces, csign, diag.face_ptr, diag.face_nodes, nodes,
                                 fcent, pts, one, one, one, False)
            vol = out[:, 0]
        else:
            rn = self.rho(nodes, "Voronoi vertex")
            rf = self.rho(fcent, "face centre")
            rs = self.rho(pts, "site")
            out = K.cell_moments(cptr, cfaces, csign, diag.face_ptr, diag.face_nodes, nodes,
                                 fcent, pts, rn, rf, rs, True)
            one = np.ones(1)
            vol = K.cell_moments(cptr, cfaces, csign, diag.face_ptr, diag.face_nodes, nodes,
                                 fcent, pts, one, one, one, False)[:, 0]
        return _Integrals(mass=out[:, 0], m1=out[:, 1:4], j=out[:, 4], volume=vol,
                          diagram=diag)


def _project(dom: ConvexPolyhedron, x: NDArray[np.float64], margin: float,
             interior: NDArray[np.float64]) -> NDArray[np.float64]:
    """Points moved back into the domain shrunk by ``margin`` (local frame).

    Cyclic projection onto the violated planes (a few sweeps), then, for any point still
    outside (sharp corners), the point where the segment to ``interior`` enters.
    """
    off = dom.local_offsets - margin
    sd = x @ dom.normals.T - off
    bad = np.flatnonzero((sd > 0).any(axis=1))
    if not bad.size:
        return x
    x = x.copy()
    y = x[bad]
    for _ in range(8):
        moved = False
        for j in range(dom.num_planes):
            d = y @ dom.normals[j] - off[j]
            o = d > 0
            if o.any():
                y[o] -= d[o, None] * dom.normals[j]
                moved = True
        if not moved:
            break
    sd = y @ dom.normals.T - off
    still = (sd > 0).any(axis=1)
    if still.any():
        v = y[still] - interior
        gap = off - interior @ dom.normals  # > 0
        rate = v @ dom.normals.T
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(rate > 0, gap / rate, np.inf).min(axis=1)
        y[still] = interior + np.minimum(t, 1.0)[:, None] * v * (1.0 - 1e-12)
    x[bad] = y
    return x


def _prepare_sites(prob: _Problem, sites, fixed_points):
    dom = prob.dom
    L = dom.diameter
    free_user = as_points(sites, dim=3) if np.size(sites) else np.zeros((0, 3))
    fixed_user = (as_points(fixed_points, "fixed_points", dim=3)
                  if fixed_points is not None and np.size(fixed_points) else np.zeros((0, 3)))
    if len(free_user) + len(fixed_user) == 0:
        raise InvalidGeometryError("no sites: give sites and/or fixed_points")
    fixed = fixed_user - dom.centre
    free = free_user - dom.centre
    sites_inside(dom, fixed_user, fixed, _DUPLICATE_TOL * L, "fixed point")
    sites_inside(dom, free_user, free, _DUPLICATE_TOL * L, "site")
    allp = np.vstack([fixed, free])
    if len(allp) > 1:
        from scipy.spatial import cKDTree

        pairs = cKDTree(allp).query_pairs(_DUPLICATE_TOL * L, output_type="ndarray")
        if pairs.size:
            i, j = (int(v) for v in np.sort(pairs[0]))
            nf = len(fixed)

            def name(k):
                return f"fixed point {k}" if k < nf else f"site {k - nf}"
            raise InvalidGeometryError(
                f"{len(pairs)} pair(s) of sites coincide (closer than {_DUPLICATE_TOL:g} of "
                f"the domain's diagonal): {name(i)} and {name(j)}")
    return fixed_user, free_user, fixed, free


def cvt_energy_3d(sites: ArrayLike, boundary, *, density: Density | None = None
                  ) -> tuple[float, NDArray[np.float64], dict]:
    """CVT energy of 3D sites in a convex polyhedron, its gradient and the cells' moments
    (the same three values as :func:`~pebigrid.cvt_energy_2d`).

    Parameters
    ----------
    sites : (n, 3) array_like of float [m]
        Distinct sites strictly inside the domain.
    boundary : (k, 3) array_like of float [m], or tuple ((m, 3), (m,)) of array_like
        Vertices of a convex polyhedron, or half-spaces ``(normals, offsets)``
        (as :func:`pebigrid.mirrored_pebi_3d`).
    density : callable, optional
        ``density(xyz) -> (k,)``, finite and positive; default uniform (1).

    Returns
    -------
    energy : float [rho · m^5]
        ``sum_i ∫_{V_i} rho |x - s_i|^2 dx``.
    gradient : (n, 3) ndarray of float [rho · m^4]
        ``2 m_i (s_i - c_i)``.
    info : dict
        ``mass`` (n,) [rho · m^3], ``volume`` (n,) [m^3], ``centroids`` (n, 3) [m] (mass
        centroids ``c_i``) and ``cell_energy`` (n,) [rho · m^5], rows in the order of
        ``sites``.  (Before 0.2 only ``energy, gradient`` were returned.)

    Raises
    ------
    InvalidGeometryError
        As :func:`cpg_3d`.

    Examples
    --------
    >>> cube = [[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)]
    >>> E, g, info = cvt_energy_3d([[0.5, 0.5, 0.5]], cube)   # ∫ |x - c|^2, unit cube
    >>> round(E, 12), float(abs(g).max()) < 1e-15, round(float(info["volume"][0]), 12)
    (0.25, True, 1.0)
    """
    prob = _Problem(boundary, density)
    _, _, _, pts = _prepare_sites(prob, sites, None)
    try:
        r = prob.integrate(pts)
    except InternalError as exc:
        raise InvalidGeometryError(f"cvt_energy_3d: {exc}") from None
    s = np.asarray(sites, dtype=float)
    info = dict(mass=r.mass, volume=r.volume, centroids=s + r.m1 / r.mass[:, None],
                cell_energy=r.j)
    return r.energy, -2.0 * r.m1, info


def cpg_3d(sites: ArrayLike, boundary, *, fixed_points: ArrayLike | None = None,
           density: Density | None = None, max_iter: int = 200, tol: float = 1e-6,
           method: Literal["lbfgs", "lloyd"] = "lbfgs",
           callback: Callback | None = None) -> Grid:
    """Centroidal 3D PEBI grid: move the sites until they sit on their cells' centroids.

    Minimises the CVT energy (:func:`cvt_energy_3d`) over the free ``sites`` with the
    ``fixed_points`` held in place, by L-BFGS (default) or Lloyd iteration, and returns the
    mirrored PEBI grid (:func:`pebigrid.mirrored_pebi_3d`) of the final sites.

    Parameters
    ----------
    sites : (n, 3) array_like of float [m]
        Starting positions of the free sites, strictly inside the domain.
    boundary : (k, 3) array_like of float [m], or tuple ((m, 3), (m,)) of array_like
        Vertices of a convex polyhedron, or half-spaces ``(normals, offsets)``:
        ``normals[j] . x <= offsets[j]``.
    fixed_points : (m, 3) array_like of float [m], optional
        Sites that never move (e.g. the sites of a face constraint), strictly inside the
        domain.  They come first in the site list of the result, bit for bit as given,
        then the free sites: ``G.sites[i]`` is fixed point ``i`` for ``i < m`` and free
        site ``i - m`` otherwise.
    density : callable, optional
        ``density(xyz) -> (k,)``, finite and positive [any unit]; cells come out smaller
        where it is larger (size roughly ``density ** -1/5``).  Integrated exactly for its
        linear interpolant over the tetrahedra of every cell.  Default: uniform.
    max_iter : int, default 200
        Iterations (L-BFGS steps or Lloyd updates); 0 returns the grid of the given sites.
    tol : float, default 1e-6
        Stop when the mean distance ``|c_i - s_i|`` between free sites and their mass
        centroids is at most ``tol`` times the free cells' mean diameter (``converged``).
    method : {"lbfgs", "lloyd"}, default "lbfgs"
        L-BFGS with a projected backtracking line search (the energy never increases), or
        plain Lloyd iteration ``s_i <- c_i`` (stopped if the energy would rise).
    callback : callable, optional
        ``callback(iteration, energy, grad_norm)`` after every iteration (1-based; energy
        [rho · m^5], Euclidean norm of the free sites' gradient [rho · m^4]).  Returning
        True stops.

    Returns
    -------
    Grid
        The grid of the fixed, then the free sites (``kind="mirroredPebi3D"``).
        ``G.info["cvt"]`` holds

        * ``method``, ``iterations``, ``evaluations`` (energy + gradient evaluations, line
          search trials included), ``converged`` (the ``tol`` test held) and
          ``stop_reason`` (``"converged"``, ``"max_iter"``, ``"callback"``,
          ``"line search failed"``: no step lowers the energy, round-off at convergence;
          ``"energy rose"``: a Lloyd step would raise it);
        * ``energies``, ``gradient_norms``, ``evaluation_counts`` (evaluations so far):
          lists, the start then after every iteration;
        * ``num_fixed``, ``num_free``;
        * ``free_mean_offset``, ``free_max_offset``: mean and max of ``|c_i - s_i|`` over
          the free sites, over the free cells' mean diameter; ``fixed_mean_offset``,
          ``fixed_max_offset`` the same for the fixed sites (None without fixed points).
          A cell's diameter is that of the ball of its volume, ``(6 V / pi)^(1/3)``.

    Raises
    ------
    InvalidGeometryError
        Malformed boundary (non-convex vertices, empty or unbounded half-spaces), sites or
        fixed points (shape, NaN); a site or fixed point outside the domain or on its
        boundary; coincident sites; ``max_iter`` not a non-negative integer; ``tol``
        negative or NaN; an unknown ``method``; a ``density`` or ``callback`` that is not
        callable; density values that are not finite and positive.

    See Also
    --------
    cvt_energy_3d : the energy and gradient.
    pebigrid.cpg_2d : the 2D version.
    MRST ``upr``'s ``CPG3D`` (L-BFGS on the same energy, mirrored Voronoi cells).

    Notes
    -----
    An iteration costs one energy evaluation in most steps, a little more than one
    ``mirrored_pebi_3d`` of the same sites; more when the line search backtracks.  Moved
    sites are kept ``1e-3`` mean site spacings inside the domain.  The result is
    deterministic: the same input gives bit-identical output.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(1)
    >>> cube = [[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)]
    >>> G = cpg_3d(rng.random((30, 3)), cube, max_iter=60, tol=1e-4)
    >>> G.num_cells, G.info["cvt"]["free_mean_offset"] < 1e-3
    (30, True)
    >>> e = G.info["cvt"]["energies"]
    >>> all(b <= a for a, b in zip(e, e[1:]))
    True
    """
    prob = _Problem(boundary, density)
    dom = prob.dom
    tol = check_cvt_options(max_iter, tol, method, callback)
    fixed_user, free_user, fixed, x = _prepare_sites(prob, sites, fixed_points)
    nfix, nfree = len(fixed), len(x)
    ntot = nfix + nfree
    margin = max(_MARGIN * (dom.volume / ntot) ** (1.0 / 3.0), 1e-7 * dom.diameter)
    # a point deep inside, for projections: the vertex mean
    interior = dom.vertices.mean(axis=0) - dom.centre
    x_start = x.copy()
    evals = 0

    def evaluate(xf):
        nonlocal evals
        evals += 1
        return prob.integrate(np.vstack([fixed, xf]))

    def offsets(r: _Integrals, rows: slice):
        off = np.linalg.norm(r.m1[rows], axis=1) / r.mass[rows]
        if off.size == 0:
            return None, None
        scale = float(np.mean((6.0 * r.volume[rows] / np.pi) ** (1.0 / 3.0)))
        return float(np.mean(off)) / scale, float(np.max(off)) / scale

    try:
        r = evaluate(x)
    except InternalError as exc:
        raise InvalidGeometryError(f"cpg_3d: {exc}") from None
    free_rows = slice(nfix, ntot)

    def trial(xt):
        try:
            return evaluate(xt)
        except InternalError:
            return None  # e.g. two sites met: treat as an infinite energy

    def measure(x, r):
        mean_off, _ = offsets(r, free_rows)
        return 0.0 if mean_off is None else mean_off

    def step(x, r, E, g, mem):
        if method == "lloyd":
            xt = _project(dom, x + r.m1[nfix:] / r.mass[nfix:, None], margin, interior)
            rt = trial(xt)
            return "energy rose" if rt is None or not rt.energy <= E else (xt, rt)
        moved = lbfgs_step(
            x, E, g, (0.5 / r.mass[nfix:])[:, None], mem,
            project=lambda xt, _x: _project(dom, xt, margin, interior), evaluate=trial,
            gradient=lambda rt: -2.0 * rt.m1[nfix:], memory=_MEMORY,
            max_backtrack=_MAX_BACKTRACK, armijo=_ARMIJO)
        return "line search failed" if moved is None else moved

    x, r, stop, it, energies, gnorms, counts = iterate(
        x, r, step=step, measure=measure, gradient=lambda r: -2.0 * r.m1[nfix:],
        max_iter=max_iter, tol=tol, callback=callback, evaluations=lambda: evals)
    info = cvt_report(method=method, iterations=it, evaluations=evals, stop=stop,
                      energies=energies, gradient_norms=gnorms, evaluation_counts=counts,
                      num_fixed=nfix, num_free=nfree, free=offsets(r, free_rows),
                      fixed=offsets(r, slice(0, nfix)))
    moved = np.any(x != x_start, axis=1)
    free_out = np.where(moved[:, None], x + dom.centre, free_user)
    sites_user = np.vstack([fixed_user, free_out])
    site_index = np.arange(ntot, dtype=np.int64)
    read_only(sites_user, site_index)
    base = dict(duplicate_tol=_DUPLICATE_TOL, snap_tol=_SNAP_TOL, length_scale=dom.diameter,
                num_sites_input=ntot, num_duplicate_sites=0, boundary_planes=dom.planes(),
                domain_volume=dom.volume, cvt=info)
    return diagram_grid(r.diagram, dom, sites_user, site_index, base)
