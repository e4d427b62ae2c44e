"""Stochastic fracture networks from the distributions fracture studies use (the inputs of
ensembles of grids, issue 17).

A network is a list of :class:`FractureSet`, each with

* a density: ``P21`` (fracture length per area, [m/m^2]) in 2D, ``P32`` (fracture area per
  volume, [m^2/m^3]) in 3D, measured *inside* the domain (after truncation);
* an orientation distribution: von Mises about a strike in 2D (axial: a fracture at
  angle ``a`` is the one at ``a + 180``), Fisher about a pole in 3D;
* a size distribution: ``"constant"``, ``"lognormal"`` (of the length, natural log) or
  ``"power_law"`` (truncated Pareto, ``n(l) ~ l^-alpha`` on ``[l_min, l_max]``); lengths
  are trace lengths in 2D, disc diameters in 3D.

Centres are a Poisson process (uniform) in the domain's bounding box grown by half the
largest size, so that fractures crossing the boundary are as frequent as inside (no edge
bias); each fracture is truncated to the domain, and fractures are drawn until the set's
density is reached.  Everything comes from one ``numpy.random.Generator`` seeded by
``seed``: the same seed gives the same network, bit for bit.

Examples
--------
>>> from pebigrid.geometry.fracture_sets import FractureSet, fracture_network_2d
>>> sets = [FractureSet(density=0.02, orientation=(30.0, 20.0), size=("constant", 20.0))]
>>> lines = fracture_network_2d((100.0, 50.0), sets, seed=1)
>>> p21 = sum(float(np.linalg.norm(l[1] - l[0])) for l in lines) / (100.0 * 50.0)
>>> bool(0.02 <= p21 < 0.02 + 20.0 / 5000.0)    # reached, overshot by one trace at most
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._options import random_generator
from ..errors import InvalidGeometryError, OptionError

__all__ = ["FractureSet", "fracture_network_2d", "fracture_network_3d"]

#: draws per set at most, whatever the density asks (a guard against densities far
#: beyond what the domain can hold with the given sizes)
MAX_FRACTURES_PER_SET = 200_000


@dataclass(frozen=True)
class FractureSet:
    """One set of a stochastic fracture network.

    Attributes
    ----------
    density : float
        ``P21`` [m/m^2] in 2D, ``P32`` [m^2/m^3] in 3D, inside the domain.
    orientation : tuple of float
        2D: ``(strike, kappa)``, the mean direction [degrees, counter-clockwise from the
        x axis] and the concentration of the axial von Mises law (the doubled angle is
        von Mises with ``kappa`` about twice the strike; 0: uniform, large: parallel).  3D:
        ``(dip_direction, dip, kappa)`` [degrees; dip direction clockwise from north = +y]
        of the mean plane, and the Fisher concentration of its pole.
    size : tuple
        ``("constant", l)``, ``("lognormal", mu, sigma)`` (``ln l`` normal) or
        ``("power_law", alpha, l_min, l_max)`` (``alpha > 1``); [m].
    name : str
    """

    density: float
    orientation: tuple[float, ...]
    size: tuple
    name: str = ""

    def __post_init__(self) -> None:
        if not (np.isfinite(self.density) and self.density > 0):
            raise OptionError(f"FractureSet density must be positive, got {self.density!r}")
        kind = self.size[0] if self.size else None
        if kind == "constant" and len(self.size) == 2 and self.size[1] > 0:
            return
        if kind == "lognormal" and len(self.size) == 3 and self.size[2] >= 0:
            return
        if kind == "power_law" and len(self.size) == 4:
            _, a, lo, hi = self.size
            if a > 1 and 0 < lo < hi:
                return
        raise OptionError(
            f"FractureSet size must be ('constant', l > 0), ('lognormal', mu, sigma >= 0) "
            f"or ('power_law', alpha > 1, 0 < l_min < l_max), got {self.size!r}")

    def lengths(self, rng: np.random.Generator, n: int) -> NDArray[np.float64]:
        """``n`` sizes drawn from the set's distribution [m]."""
        kind = self.size[0]
        if kind == "constant":
            return np.full(n, float(self.size[1]))
        if kind == "lognormal":
            return np.exp(rng.normal(self.size[1], self.size[2], n))
        _, a, lo, hi = self.size
        u = rng.random(n)
        e = 1.0 - a  # inverse CDF of the Pareto law truncated to [lo, hi]
        return (lo ** e + u * (hi ** e - lo ** e)) ** (1.0 / e)

    def largest(self) -> float:
        """A size beyond which draws are rare (the bounding box grows by half of it)."""
        kind = self.size[0]
        if kind == "constant":
            return float(self.size[1])
        if kind == "lognormal":
            return float(np.exp(self.size[1] + 3.0 * self.size[2]))
        return float(self.size[3])


def _expected_draws(s: FractureSet, index: int, target: float, item: float, hit: float,
                    what: str) -> None:
    """Refuse at once a density whose expected number of draws (``target`` over the mean
    ``item`` -- length or area -- of the fractures that land, a fraction ``hit`` of the
    draws) exceeds :data:`MAX_FRACTURES_PER_SET`."""
    expected = target / max(item * hit, 1e-300)
    if expected > MAX_FRACTURES_PER_SET:
        raise OptionError(
            f"FractureSet {s.name or index}: {what} {s.density:g} needs about "
            f"{expected:.3g} fractures of these sizes, more than {MAX_FRACTURES_PER_SET}; "
            f"lower the density or raise the sizes")


def _within_budget(s: FractureSet, index: int, drawn: int, reached: float,
                   what: str) -> None:
    if drawn >= MAX_FRACTURES_PER_SET:
        raise OptionError(
            f"FractureSet {s.name or index}: {drawn} fractures drawn and {what} "
            f"{reached:.3g} of {s.density:g} reached; the density is out of reach of the "
            f"sizes in this domain")


def _domain_2d(domain_size, boundary):
    import shapely

    if (domain_size is None) == (boundary is None):
        raise InvalidGeometryError("give either domain_size (W, H) or boundary (a polygon)")
    if domain_size is not None:
        arr = np.asarray(domain_size, dtype=np.float64)
        if arr.shape != (2,) or not np.all(arr > 0):
            raise InvalidGeometryError(f"domain_size must be (W, H) > 0, got {domain_size!r}")
        return shapely.box(0.0, 0.0, float(arr[0]), float(arr[1]))
    arr = np.asarray(boundary, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2 or len(arr) < 3:
        raise InvalidGeometryError("boundary must be a polygon [[x, y], ...]")
    poly = shapely.Polygon(arr)
    if not poly.is_valid or poly.area <= 0:
        raise InvalidGeometryError("domain polygon must be simple with a positive area")
    return poly


def fracture_network_2d(domain_size: ArrayLike | None, sets: list[FractureSet], *,
                        boundary: ArrayLike | None = None,
                        seed: int | None = 0) -> list[NDArray[np.float64]]:
    """Straight fracture traces of the ``sets`` in the domain, truncated to it.

    Parameters
    ----------
    domain_size : (W, H) array_like [m] or None
        The box ``[0, W] x [0, H]``; None with ``boundary``.
    boundary : (k, 2) array_like [m], optional
        A simple polygon instead of the box.
    sets : list of FractureSet
        ``density`` is P21; ``orientation = (strike, kappa)``.
    seed : int or None
        Seed of the random generator; the same seed, the same network.

    Returns
    -------
    list of (2, 2) ndarray
        The traces inside the domain, set by set, in drawing order (a trace that
        crosses a non-convex boundary twice gives two traces).
    """
    import shapely

    poly = _domain_2d(domain_size, boundary)
    rng = random_generator(seed)
    area = poly.area
    x0, y0, x1, y1 = poly.bounds
    out: list[NDArray[np.float64]] = []
    for index, s in enumerate(sets):
        if len(s.orientation) != 2:
            raise OptionError(f"a 2D FractureSet orientation is (strike, kappa), got "
                              f"{s.orientation!r}")
        strike, kappa = (float(v) for v in s.orientation)
        grow = 0.5 * s.largest()
        target = s.density * area
        # (an estimate from a generator of its own: the network's stream is untouched)
        mean = float(np.mean(s.lengths(np.random.default_rng(0), 4096)))
        _expected_draws(s, index, target, mean,
                        area / ((x1 - x0 + 2 * grow) * (y1 - y0 + 2 * grow)), "P21")
        total, drawn = 0.0, 0
        while total < target:
            _within_budget(s, index, drawn, total / area, "P21")
            n = int(min(max(8, 1.2 * (target - total) / max(np.mean(s.lengths(rng, 32)),
                                                            1e-300)), 4096))
            drawn += n
            cx = rng.uniform(x0 - grow, x1 + grow, n)
            cy = rng.uniform(y0 - grow, y1 + grow, n)
            length = s.lengths(rng, n)
            # axial von Mises: the doubled angle is von Mises (kappa) about 2 * strike
            ang = np.radians(strike) + 0.5 * rng.vonmises(0.0, kappa, n) if kappa > 0 \
                else rng.uniform(0.0, np.pi, n)
            dx, dy = 0.5 * length * np.cos(ang), 0.5 * length * np.sin(ang)
            lines = shapely.linestrings(np.stack([np.column_stack([cx - dx, cy - dy]),
                                                  np.column_stack([cx + dx, cy + dy])],
                                                 axis=1))
            inside = shapely.intersection(lines, poly)
            for g in inside:
                if total >= target:
                    break
                parts = getattr(g, "geoms", [g])
                for part in parts:
                    if part.geom_type != "LineString" or part.length <= 0:
                        continue
                    c = np.asarray(part.coords)
                    out.append(np.array([c[0], c[-1]]))
                    total += part.length
    return out


def _rotate_from_z(normal: NDArray) -> NDArray:
    """Rotation matrix taking +z to the unit vector ``normal``."""
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, normal)
    c = float(z @ normal)
    if np.linalg.norm(v) < 1e-15:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def _clip_to_box(poly: NDArray, lo: NDArray, hi: NDArray) -> NDArray:
    """A convex planar polygon clipped to the box (Sutherland-Hodgman, 6 planes)."""
    pts = poly
    for axis in range(3):
        for bound, keep in ((lo[axis], 1.0), (hi[axis], -1.0)):
            if len(pts) == 0:
                return pts
            d = keep * (pts[:, axis] - bound)
            nxt_pts = np.roll(pts, -1, axis=0)
            dn = np.roll(d, -1)
            kept = []
            for p, q, a, b in zip(pts, nxt_pts, d, dn):
                if a >= 0:
                    kept.append(p)
                if (a >= 0) != (b >= 0):
                    kept.append(p + (a / (a - b)) * (q - p))
            pts = np.array(kept) if kept else np.zeros((0, 3))
    return pts


def _polygon_area(p: NDArray) -> float:
    if len(p) < 3:
        return 0.0
    return 0.5 * float(np.linalg.norm(np.cross(p - p[0], np.roll(p, -1, axis=0) - p[0])
                                      .sum(axis=0)))


def fracture_network_3d(domain_size: ArrayLike, sets: list[FractureSet], *,
                        seed: int | None = 0, vertices: int = 8) -> list[NDArray[np.float64]]:
    """Planar disc fractures of the ``sets`` in a box, as polygons truncated to it.

    Parameters
    ----------
    domain_size : (W, H, D) array_like [m]
        The box ``[0, W] x [0, H] x [0, D]``.
    sets : list of FractureSet
        ``density`` is P32; ``orientation = (dip_direction, dip, kappa)``; sizes are disc
        diameters.
    seed : int or None
    vertices : int
        Vertices of the regular polygon that stands for a disc (8: its area is 90% of
        the disc's; the density counts the polygon's).

    Returns
    -------
    list of (k, 3) ndarray
        Planar convex polygons inside the box (``face_constraints`` of
        :func:`pebigrid.fracture_grid_3d` or :func:`pebigrid.composite_pebi_grid_3d`).
    """
    size = np.asarray(domain_size, dtype=np.float64).ravel()
    if size.shape != (3,) or not np.all(size > 0):
        raise InvalidGeometryError(f"domain_size must be (W, H, D) > 0, got {domain_size!r}")
    if int(vertices) < 3:
        raise OptionError(f"vertices must be at least 3, got {vertices!r}")
    rng = random_generator(seed)
    lo, hi = np.zeros(3), size
    volume = float(np.prod(size))
    t = np.linspace(0.0, 2.0 * np.pi, int(vertices), endpoint=False)
    ring = np.column_stack([np.cos(t), np.sin(t), np.zeros_like(t)])
    out: list[NDArray[np.float64]] = []
    for index, s in enumerate(sets):
        if len(s.orientation) != 3:
            raise OptionError(f"a 3D FractureSet orientation is (dip_direction, dip, kappa), "
                              f"got {s.orientation!r}")
        ddir, dip, kappa = (float(v) for v in s.orientation)
        # the mean pole: dip direction clockwise from north (+y), dip from horizontal
        a, d = np.radians(ddir), np.radians(dip)
        mean = np.array([np.sin(d) * np.sin(a), np.sin(d) * np.cos(a), np.cos(d)])
        to_mean = _rotate_from_z(mean)
        grow = 0.5 * s.largest()
        target = s.density * volume
        d = s.lengths(np.random.default_rng(0), 4096)
        mean = float(np.mean(0.125 * len(t) * d ** 2 * np.sin(2 * np.pi / len(t))))
        _expected_draws(s, index, target, mean, volume / float(np.prod(size + 2 * grow)),
                        "P32")
        total, drawn = 0.0, 0
        while total < target:
            _within_budget(s, index, drawn, total / volume, "P32")
            n = 64
            drawn += n
            centre = rng.uniform(lo - grow, hi + grow, (n, 3))
            diameter = s.lengths(rng, n)
            u = rng.random(n)
            if kappa > 0:  # Fisher: cos(theta) = 1 + ln(u + (1 - u) e^(-2 kappa)) / kappa
                cos_t = 1.0 + np.log(u + (1.0 - u) * np.exp(-2.0 * kappa)) / kappa
            else:
                cos_t = 2.0 * u - 1.0
            sin_t = np.sqrt(np.clip(1.0 - cos_t ** 2, 0.0, None))
            phi = rng.uniform(0.0, 2.0 * np.pi, n)
            spin = rng.uniform(0.0, 2.0 * np.pi, n)
            poles = np.column_stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t]) \
                @ to_mean.T
            for k in range(n):
                if total >= target:
                    break
                rot = _rotate_from_z(poles[k] / np.linalg.norm(poles[k]))
                c, sn = np.cos(spin[k]), np.sin(spin[k])
                disc = (ring @ np.array([[c, -sn, 0], [sn, c, 0], [0, 0, 1]]).T) \
                    * (0.5 * diameter[k])
                poly = _clip_to_box(disc @ rot.T + centre[k], lo, hi)
                area = _polygon_area(poly)
                if len(poly) >= 3 and area > 0:
                    out.append(poly)
                    total += area
    return out
