"""Property-adapted areal grids (worked example 1.6.3 of the upr chapter, SPE10).

A raster property -- a Cartesian array ``values`` of shape ``(ny, nx)`` covering the
rectangle ``extent = (x0, x1, y0, y1)``, row 0 at ``y0`` (matplotlib's ``imshow(...,
origin="lower", extent=extent)``) -- steers an areal grid in two ways:

* :func:`raster_size_function`: a smoothed indicator (channel vs. background by a
  threshold, or the gradient of the log-property) becomes a cell size between ``h_min``
  and ``h_max``, a vectorised callable for :func:`pebigrid.distmesh_2d` (the chapter's
  density-based grid, whose DistMesh sites go to :func:`pebigrid.clipped_pebi_2d`);
* :func:`raster_contours`: contour lines of the raster (contourpy), clipped, cleaned and
  split, as ``face_constraints`` of :func:`pebigrid.pebi_grid_2d` (the chapter's
  contour-conforming grid).

:func:`channelised_field` makes a deterministic channelised test field (SPE10 cannot be
downloaded here).  Pixel centres are at ``x0 + (i + 1/2) dx``, ``y0 + (j + 1/2) dy``;
values between them are bilinear, and constant beyond the outermost centres.  Note the
axis order: ``(ny, nx)`` here (an image), ``(nx, ny)`` in
:func:`pebigrid.sample_from_box` (MRST's ``cartDims``): pass ``values.T`` there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._options import non_negative, positive, random_generator
from ..errors import InvalidGeometryError, OptionError, ReadError

__all__ = ["Raster", "RasterSizeFunction", "channelised_field", "raster_contours",
           "raster_size_function", "read_raster"]


# ----------------------------------------------------------------------------- checks

def _raster(values, name: str = "values") -> NDArray[np.float64]:
    try:
        v = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidGeometryError(f"{name} must be a 2D array of numbers") from None
    if v.ndim != 2 or min(v.shape) < 2:
        raise InvalidGeometryError(
            f"{name} must be a (ny, nx) array with ny, nx >= 2, got shape {v.shape}")
    bad = ~np.isfinite(v)
    if bad.any():
        j, i = np.argwhere(bad)[0]
        raise InvalidGeometryError(
            f"{name} must be finite; got {v[j, i]} at row {j}, column {i} "
            f"({int(bad.sum())} non-finite values)")
    return v


def _extent(extent) -> tuple[float, float, float, float]:
    try:
        e = np.asarray(extent, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise InvalidGeometryError(f"extent must be (x0, x1, y0, y1), got {extent!r}") from None
    if e.size != 4 or not np.isfinite(e).all() or not (e[1] > e[0] and e[3] > e[2]):
        raise InvalidGeometryError(
            f"extent must be four finite numbers (x0, x1, y0, y1) with x1 > x0 and "
            f"y1 > y0, got {extent!r}")
    return float(e[0]), float(e[1]), float(e[2]), float(e[3])


def _smooth(v: NDArray, sigma: float) -> NDArray:
    if sigma == 0:
        return v
    from scipy.ndimage import gaussian_filter

    return gaussian_filter(v, sigma, mode="nearest")


def _bilinear(v: NDArray, extent, xy) -> NDArray[np.float64]:
    """Values of raster ``v`` at points ``xy`` (..., 2): bilinear between pixel centres,
    constant beyond the outermost ones."""
    from scipy.ndimage import map_coordinates

    q = np.asarray(xy, dtype=np.float64)
    if q.shape[-1:] != (2,):
        raise InvalidGeometryError(f"points must have shape (..., 2), got {q.shape}")
    x0, x1, y0, y1 = extent
    ny, nx = v.shape
    flat = q.reshape(-1, 2)
    col = (flat[:, 0] - x0) * (nx / (x1 - x0)) - 0.5
    row = (flat[:, 1] - y0) * (ny / (y1 - y0)) - 0.5
    out = map_coordinates(v, [row, col], order=1, mode="nearest")
    return out.reshape(q.shape[:-1])


# ---------------------------------------------------------------------- size function

@dataclass(frozen=True, eq=False)
class RasterSizeFunction:
    """Cell size [m] from a raster, a vectorised callable ``size(xy) -> (n,)``.

    Attributes
    ----------
    sizes : (ny, nx) ndarray of float [m]
        The size at every pixel centre, in ``[h_min, h_max]``.  Read-only.
    indicator : (ny, nx) ndarray of float
        The smoothed indicator in ``[0, 1]`` the sizes come from (1: smallest cells).
        Read-only.
    extent : (4,) tuple of float [m]
        ``(x0, x1, y0, y1)``.
    h_min, h_max : float [m]
        The bounds given.
    """

    sizes: NDArray[np.float64]
    indicator: NDArray[np.float64]
    extent: tuple[float, float, float, float]
    h_min: float
    h_max: float

    def __call__(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Bilinear size at points ``xy`` of shape (..., 2); returns shape (...)."""
        return _bilinear(self.sizes, self.extent, xy)

    @property
    def smallest(self) -> float:
        """The smallest size the function takes, ``sizes.min()`` [m] (DistMesh's
        ``h0``)."""
        return float(self.sizes.min())


@dataclass(frozen=True)
class Raster:
    """A raster property as this module takes it: ``values`` ``(ny, nx)``, row 0 at ``y0``,
    over ``extent = (x0, x1, y0, y1)`` [m], and the CRS the file states (or None)."""

    values: NDArray[np.float64]
    extent: tuple[float, float, float, float]
    crs: str | None = None

    def __call__(self, xy: ArrayLike) -> NDArray[np.float64]:
        """The values at points ``(n, 2)``, bilinear between pixel centres."""
        return _bilinear(self.values, self.extent,
                         np.asarray(xy, dtype=np.float64).reshape(-1, 2))


def read_raster(path, *, band: int = 1) -> Raster:
    """A band of a GeoTIFF (or any raster GDAL reads) as a :class:`Raster`, through
    rasterio (``pip install "pebigrid[raster]"``).

    The file's north-up rows are flipped so that row 0 is at ``y0``, as this module
    expects; its CRS is kept (``EPSG:32632`` where GDAL finds a code, else WKT).

    Raises
    ------
    ReadError
        rasterio missing, the file unreadable, a rotated or sheared raster, or no-data or
        non-finite pixels (fill them first: a grid cannot be sized by a hole).
    """
    try:
        import rasterio
    except ImportError:
        raise ReadError("reading rasters needs rasterio: pip install \"pebigrid[raster]\" "
                        "(or pass the values and extent as arrays)") from None
    try:
        with rasterio.open(path) as src:
            t = src.transform
            data = src.read(band, masked=True)
            crs = src.crs.to_string() if src.crs is not None else None
    except Exception as e:  # noqa: BLE001 -- GDAL's errors are many and not ours
        raise ReadError(f"cannot read {str(path)!r} as a raster: {e}") from None
    if t.b != 0 or t.d != 0:
        raise ReadError(f"{str(path)!r}: a rotated or sheared raster (transform {tuple(t)[:6]}); "
                        f"warp it north-up first (gdalwarp)")
    values = np.ma.filled(np.ma.asarray(data, dtype=np.float64), np.nan)
    bad = ~np.isfinite(values)
    if bad.any():
        raise ReadError(f"{str(path)!r}: {int(bad.sum())} no-data or non-finite pixels of "
                        f"{values.size}; fill them first (e.g. gdal_fillnodata)")
    ny, nx = values.shape
    x0, x1 = sorted((t.c, t.c + t.a * nx))
    y0, y1 = sorted((t.f, t.f + t.e * ny))
    if t.e < 0:  # north-up: row 0 is the top
        values = values[::-1]
    if t.a < 0:
        values = values[:, ::-1]
    return Raster(np.ascontiguousarray(values), (float(x0), float(x1), float(y0), float(y1)),
                  crs)


def raster_size_function(values: ArrayLike, extent: ArrayLike, *,
                         threshold: float | None = None, smooth: float = 2.0,
                         grow: int = 2, log: bool = True, h_min: float,
                         h_max: float) -> RasterSizeFunction:
    """A cell-size function adapted to a raster property (upr 1.6.3, density-based grid).

    Parameters
    ----------
    values : (ny, nx) array_like of float
        The property on a Cartesian raster (e.g. permeability [mD]), row 0 at ``y0``.
    extent : (4,) array_like of float [m]
        ``(x0, x1, y0, y1)``, the rectangle the raster covers.
    threshold : float, optional
        With a threshold, the indicator is ``values > threshold`` (the channels), grown
        by ``grow`` pixels (4-neighbour dilation: small cells on both sides of the
        contrast, as the chapter grows its indicator three cells) and smoothed.  Without,
        it is the gradient magnitude of the smoothed ``log10(values)`` (of ``values`` if
        ``log=False``), divided by its maximum (1 where the property changes fastest).
    smooth : float, default 2.0
        Width (standard deviation, in pixels) of the Gaussian smoothing; 0 for none.
    grow : int, default 2
        Pixels the thresholded indicator is grown by (ignored without ``threshold``).
    log : bool, default True
        Take the gradient of ``log10(values)`` (which must then be positive).
    h_min, h_max : float [m]
        Cell size where the indicator is 1 and where it is 0; ``h_max >= h_min``.

    Returns
    -------
    RasterSizeFunction
        ``size(xy) = h_max (h_min / h_max) ** s(xy)``, ``s`` the smoothed indicator
        interpolated bilinearly between pixel centres (a geometric blend: the size changes
        by the same factor per pixel across the transition).  Pass it to
        :func:`pebigrid.distmesh_2d` with ``h0=size.smallest``.

    Raises
    ------
    InvalidGeometryError
        Malformed raster or extent, non-positive values with ``log=True`` and no
        threshold, bad ``h_min``/``h_max``/``smooth``/``grow``, or an indicator that is
        the same everywhere (nothing above the threshold, a constant raster).

    See Also
    --------
    raster_contours, channelised_field, pebigrid.distmesh_2d, pebigrid.clipped_pebi_2d
    MRST: ``spe10LayerGrid.m`` of the upr module (indicator grown with the connectivity
    matrix, 20 smoothing steps, ``fh = 1 ./ (ind + 0.2)`` through ``scatteredInterpolant``);
    here the blend is geometric between sizes given in metres.

    Examples
    --------
    >>> v = np.ones((20, 40)); v[8:12, :] = 100.0          # one horizontal channel
    >>> size = raster_size_function(v, (0, 40, 0, 20), threshold=10, h_min=0.5, h_max=2)
    >>> size([[20.0, 10.0], [20.0, 1.0]]).round(2).tolist()  # in the channel, far away
    [0.54, 1.98]
    """
    v = _raster(values)
    ext = _extent(extent)
    h_min = positive("h_min", h_min)
    h_max = positive("h_max", h_max)
    if h_max < h_min:
        raise OptionError(f"h_max must be >= h_min = {h_min:.6g}, got {h_max:.6g}")
    sigma = non_negative("smooth", smooth)
    if isinstance(grow, bool) or not isinstance(grow, (int, np.integer)) or grow < 0:
        raise OptionError(f"grow must be an integer >= 0, got {grow!r}")
    if threshold is not None:
        from scipy.ndimage import binary_dilation

        t = float(threshold)
        if not np.isfinite(t):
            raise OptionError(f"threshold must be finite, got {threshold!r}")
        ind = v > t
        if not ind.any() or ind.all():
            raise OptionError(
                f"threshold {t:.6g} does not split the raster (values from {v.min():.6g} "
                f"to {v.max():.6g})")
        if grow:
            ind = binary_dilation(ind, iterations=int(grow))
        s = _smooth(ind.astype(np.float64), sigma)
    else:
        if log:
            if np.any(v <= 0):
                raise InvalidGeometryError(
                    f"values must be positive for log=True, got minimum {v.min():.6g}; "
                    "pass log=False or a threshold")
            v = np.log10(v)
        x0, x1, y0, y1 = ext
        ny, nx = v.shape
        gy, gx = np.gradient(_smooth(v, sigma), (y1 - y0) / ny, (x1 - x0) / nx)
        g = np.hypot(gx, gy)
        top = float(g.max())
        if not top > 0:
            raise InvalidGeometryError("values are constant: no gradient to adapt to")
        s = g / top
    s = np.clip(s, 0.0, 1.0)
    sizes = h_max * (h_min / h_max) ** s
    sizes.flags.writeable = False
    s.flags.writeable = False
    return RasterSizeFunction(sizes=sizes, indicator=s, extent=ext, h_min=h_min, h_max=h_max)


# --------------------------------------------------------------------------- contours

def _line_parts(geom) -> list:
    """The LineStrings of a (multi) geometry, in order."""
    import shapely

    if geom.is_empty:
        return []
    if geom.geom_type == "LineString":
        return [geom]
    if geom.geom_type in ("MultiLineString", "GeometryCollection"):
        out = []
        for part in shapely.get_parts(geom):
            out += _line_parts(part)
        return out
    return []                                     # points: a contour touching a corner


def raster_contours(values: ArrayLike, extent: ArrayLike, level: float, *,
                    min_length: float | None = None, simplify: float | None = None,
                    smooth: float = 0.0, split_closed: bool = True,
                    max_turn: float | None = None) -> list[NDArray[np.float64]]:
    """Contour lines of a raster as face constraints (upr 1.6.3, contour-conforming grid).

    Parameters
    ----------
    values : (ny, nx) array_like of float
        The property on a Cartesian raster, row 0 at ``y0`` (e.g. a smoothed
        ``log10`` permeability).
    extent : (4,) array_like of float [m]
        ``(x0, x1, y0, y1)``, the rectangle the raster covers.
    level : float
        The contour level (in the units of ``values``).
    min_length : float [m], optional
        Contour lines shorter than this (salt-and-pepper clutter) are dropped; default
        three pixels (``3 * max(dx, dy)``); 0 keeps every line.
    simplify : float [m], optional
        Douglas-Peucker tolerance (shapely ``simplify`` with ``preserve_topology``, on all
        lines at once, so simplified lines neither cross themselves nor each other);
        default half a pixel (``0.5 * min(dx, dy)``); 0 for none.  Vertices are kept or
        dropped, never moved, so every vertex stays on the level set.
    smooth : float, default 0
        Gaussian smoothing (standard deviation in pixels) of the raster before
        contouring (the chapter's mean filter, for smoother outlines).
    split_closed : bool, default True
        Split every closed contour into two open halves (as the chapter does).
    max_turn : float [degrees], optional
        Split the lines at every vertex where the direction turns by more than this
        angle (in ``(0, 180)``; default: never), so that the corner becomes an end
        point shared by two lines.  Use it with ``pebi_grid_2d(...,
        interpolate_fc=True)`` (``max_turn=90`` is a good start): an interpolated
        constraint is traced along a smooth curve through its vertices and cuts its
        corners, and at a sharp turn (a hairpin of a simplified contour) the traced
        arms come too close for the mirror sites of one arm to stay out of the other
        arm's circles, so :class:`~pebigrid.ConstraintConflictError` names the corner;
        end points are traced exactly, at any angle.  A closed contour with one sharp
        corner starts and ends there (and is then split in halves as usual); with
        several it is split at all of them.

    Returns
    -------
    list of (k, 2) ndarray of float [m]
        Open (or, with ``split_closed=False``, closed) polylines inside the extent; a line
        that leaves the raster ends exactly on the extent's edge.  Ready for
        ``pebi_grid_2d(..., face_constraints=lines)`` on the extent (often with
        ``interpolate_fc=True``).

    Raises
    ------
    InvalidGeometryError
        Malformed raster, extent or options (``max_turn`` outside ``(0, 180)``), or a
        non-finite level.
    ImportError
        contourpy is not installed (it comes with matplotlib, extra ``plot``).

    Notes
    -----
    The raster is padded by one pixel of its edge values placed on the extent's edge, so
    the contours cover the whole extent; marching squares (contourpy) puts every vertex
    where the values interpolated linearly along a pixel edge equal ``level``, which is
    also where the bilinear interpolation of the raster equals it.

    See Also
    --------
    raster_size_function, pebigrid.pebi_grid_2d
    MRST: ``spe10LayerGrid.m`` (``contourc`` on the smoothed indicator, circular lines
    split, passed as ``faceConstraints`` with ``interpolateFC``).

    Examples
    --------
    >>> y, x = np.mgrid[0:10, 0:20] + 0.5
    >>> lines = raster_contours(x + 0 * y, (0, 20, 0, 10), 7.0)
    >>> len(lines), lines[0][:, 0].round(9).tolist(), sorted(lines[0][[0, -1], 1].tolist())
    (1, [7.0, 7.0], [0.0, 10.0])
    """
    try:
        import contourpy
    except ImportError as exc:  # pragma: no cover - contourpy comes with matplotlib
        raise ImportError("raster_contours needs contourpy (pip install contourpy, or "
                          "pebigrid[plot])") from exc
    import shapely

    v = _raster(values)
    x0, x1, y0, y1 = _extent(extent)
    try:
        lev = float(level)
    except (TypeError, ValueError):
        raise OptionError(f"level must be a number, got {level!r}") from None
    if not np.isfinite(lev):
        raise OptionError(f"level must be finite, got {level!r}")
    ny, nx = v.shape
    dx, dy = (x1 - x0) / nx, (y1 - y0) / ny
    min_len = 3 * max(dx, dy) if min_length is None else non_negative("min_length", min_length)
    tol = 0.5 * min(dx, dy) if simplify is None else non_negative("simplify", simplify)
    turn = None if max_turn is None else positive("max_turn", max_turn)
    if turn is not None and not turn < 180:
        raise OptionError(
            f"max_turn must be an angle in (0, 180) degrees, got {max_turn!r}")
    v = np.pad(_smooth(v, non_negative("smooth", smooth)), 1, mode="edge")
    xs = np.concatenate([[x0], x0 + (np.arange(nx) + 0.5) * dx, [x1]])
    ys = np.concatenate([[y0], y0 + (np.arange(ny) + 0.5) * dy, [y1]])
    gen = contourpy.contour_generator(xs, ys, v, line_type="Separate")
    raw = [np.asarray(c, dtype=np.float64) for c in gen.lines(lev) if len(c) >= 2]
    box = shapely.box(x0, y0, x1, y1)
    lines = []
    for c in raw:
        c = np.clip(c, [x0, y0], [x1, y1])           # round-off at the padded edge
        ls = shapely.linestrings(c)
        if ls.length < max(min_len, 1e-12 * (x1 - x0 + y1 - y0)):
            continue
        closed = bool(np.array_equal(c[0], c[-1]))
        parts = [ls] if closed else _line_parts(shapely.intersection(ls, box))
        lines += [p for p in parts if p.length >= min_len]
    if tol > 0 and lines:
        multi = shapely.simplify(shapely.multilinestrings(lines), tol,
                                 preserve_topology=True)
        lines = _line_parts(multi)
    out = []
    for ls in lines:
        c = shapely.get_coordinates(ls)
        keep = np.r_[True, np.any(c[1:] != c[:-1], axis=1)]
        c = c[keep]
        if len(c) < 2:
            continue
        closed = bool(np.array_equal(c[0], c[-1]))
        if closed and len(c) < 4:                    # a degenerate ring
            continue
        if turn is not None:
            pieces = _split_at_turns(c, closed, turn)
            if len(pieces) > 1:
                out += pieces
                continue
            c = pieces[0]                            # a ring rotated to its one corner
        if closed:
            if split_closed:
                k = (len(c) - 1) // 2
                out += [c[:k + 1].copy(), c[k:].copy()]
                continue
        out.append(c)
    return out


def _turn_angles(c: NDArray, closed: bool) -> NDArray[np.float64]:
    """Turn of the direction [degrees] at every interior vertex of an open line, at every
    vertex of a closed one (``c[0] == c[-1]``; entry ``i`` for vertex ``i``)."""
    d = np.diff(c, axis=0)
    if closed:
        d_in, d_out = np.roll(d, 1, axis=0), d
    else:
        d_in, d_out = d[:-1], d[1:]
    cross = d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0]
    dot = np.einsum("ij,ij->i", d_in, d_out)
    return np.degrees(np.abs(np.arctan2(cross, dot)))


def _split_at_turns(c: NDArray, closed: bool, max_turn: float) -> list[NDArray]:
    """``c`` split at the vertices turning by more than ``max_turn`` degrees; a closed
    line with a single such vertex comes back whole, starting and ending there."""
    if not closed:
        if len(c) < 3:
            return [c]
        cut = np.flatnonzero(_turn_angles(c, False) > max_turn) + 1
        bounds = np.r_[0, cut, len(c) - 1]
        return [c[a:b + 1].copy() for a, b in zip(bounds[:-1], bounds[1:])]
    cut = np.flatnonzero(_turn_angles(c, True) > max_turn)
    if cut.size == 0:
        return [c]
    ring = np.roll(c[:-1], -int(cut[0]), axis=0)
    ring = np.vstack([ring, ring[:1]])
    bounds = np.r_[cut - cut[0], len(ring) - 1]
    return [ring[a:b + 1].copy() for a, b in zip(bounds[:-1], bounds[1:])]


# ------------------------------------------------------------------------- test field

def channelised_field(shape: tuple[int, int], *, seed: int = 0,
                      correlation: tuple[float, float] = (4.0, 16.0),
                      fraction: float = 0.3, k_channel: float = 1000.0,
                      k_background: float = 1.0,
                      std_log: float = 0.5) -> NDArray[np.float64]:
    """A deterministic synthetic channelised permeability field (stands in for SPE10).

    White noise filtered with an anisotropic Gaussian kernel is a smooth Gaussian random
    field ``w``; its zero set is a family of sinuous lines, and the band ``|w| < a`` around
    it (``a`` chosen so the band covers ``fraction`` of the pixels) gives meandering,
    mostly connected channels, elongated along the axis with the longer correlation.

    Parameters
    ----------
    shape : (ny, nx) tuple of int
        Raster size, ``ny, nx >= 2``.
    seed : int, default 0
        Seed of :func:`numpy.random.default_rng`; the same arguments give the same array,
        bit for bit.
    correlation : (sigma_y, sigma_x) tuple of float, default (4, 16)
        Width of the Gaussian kernel along the rows and the columns, in pixels (periodic
        filtering); the default makes channels run mostly along x.
    fraction : float, default 0.3
        Fraction of the pixels in channels, in (0, 1).
    k_channel, k_background : float, default 1000 and 1
        Geometric mean of the property in the channels and outside (e.g. [mD]).
    std_log : float, default 0.5
        Standard deviation of the natural logarithm within each facies (a second,
        short-correlated field, clipped at 3 standard deviations).

    Returns
    -------
    (ny, nx) ndarray of float
        The property, positive.  When ``3 std_log < ln(k_channel / k_background) / 2``
        (the default), ``values > sqrt(k_channel * k_background)`` is exactly the channel
        mask.

    Raises
    ------
    InvalidGeometryError
        Bad shape, correlation, fraction or property values.

    See Also
    --------
    raster_size_function, raster_contours, pebigrid.lognormal_layers

    Examples
    --------
    >>> k = channelised_field((30, 60), seed=1)
    >>> k.shape, round(float((k > np.sqrt(1000.0)).mean()), 2)
    ((30, 60), 0.3)
    >>> bool(np.array_equal(k, channelised_field((30, 60), seed=1)))
    True
    """
    from scipy.ndimage import gaussian_filter

    try:
        ny, nx = (int(s) for s in shape)
    except (TypeError, ValueError):
        raise InvalidGeometryError(f"shape must be (ny, nx), got {shape!r}") from None
    if min(ny, nx) < 2:
        raise InvalidGeometryError(f"shape must be (ny, nx) with ny, nx >= 2, got {shape!r}")
    sig = np.asarray(correlation, dtype=float).ravel()
    if sig.size != 2 or not np.all(np.isfinite(sig) & (sig > 0)):
        raise OptionError(
            f"correlation must be two positive numbers (sigma_y, sigma_x), got {correlation!r}")
    f = float(fraction)
    if not 0 < f < 1:
        raise OptionError(f"fraction must lie in (0, 1), got {fraction!r}")
    kc = positive("k_channel", k_channel)
    kb = positive("k_background", k_background)
    sd = non_negative("std_log", std_log)
    rng = random_generator(seed)
    w = gaussian_filter(rng.standard_normal((ny, nx)), tuple(sig), mode="wrap")
    w = np.abs(w - w.mean())
    channel = w <= np.quantile(w, f)
    noise = gaussian_filter(rng.standard_normal((ny, nx)), 1.0, mode="wrap")
    noise = np.clip((noise - noise.mean()) / max(float(noise.std()), 1e-300), -3.0, 3.0)
    return np.exp(np.where(channel, np.log(kc), np.log(kb)) + sd * noise)
