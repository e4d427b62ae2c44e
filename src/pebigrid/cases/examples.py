"""Bundled example datasets: :func:`load_example` and :func:`list_examples`.

The datasets are the worked examples of MRST's ``upr`` module, stored as JSON in
``pebigrid/data/`` (GPLv3 data from MRST; see the ``README.md`` and
``LICENSE-GPL-3.0.txt`` there).

* ``branets``: ``branets_fault_network.json``, a 41-vertex boundary (not closed) and 21
  faults (units arbitrary, y negative);
* ``fractures``: ``statistical_fractures.json``, a 35 x 120 m box and 51 straight
  fractures;
* ``geothermal``: ``geothermal_reservoir_outline.json``, a 100-vertex outline (closed,
  clockwise, in metres), 3 faults and 8 vertical wells.

Each example may also be named by its file name without ``.json`` (the ``"name"`` field of
the file), e.g. ``"branets_fault_network"``.

Examples
--------
>>> ex = load_example("branets")
>>> ex["boundary"].shape, len(ex["faults"])
((41, 2), 21)
"""

from __future__ import annotations

import json
from importlib import resources
from typing import TYPE_CHECKING, Any

import numpy as np

from .._options import random_generator
from ..errors import PebigridError

if TYPE_CHECKING:  # pragma: no cover
    from ..grid.core import Grid

__all__ = ["demo_grid", "list_examples", "load_example"]

# short name -> file in pebigrid/data (without .json)
_EXAMPLES: dict[str, str] = {
    "branets": "branets_fault_network",
    "fractures": "statistical_fractures",
    "geothermal": "geothermal_reservoir_outline",
}


def list_examples() -> list[str]:
    """Names of the bundled examples, sorted, as :func:`load_example` accepts them.

    Returns
    -------
    list of str

    Examples
    --------
    >>> list_examples()
    ['branets', 'fractures', 'geothermal']
    """
    return sorted(_EXAMPLES)


def _resolve(name: str) -> str:
    if not isinstance(name, str):
        raise PebigridError(f"example name must be a string, got {type(name).__name__}")
    key = name.strip().lower()
    if key in _EXAMPLES:
        return key
    for short, stem in _EXAMPLES.items():
        if key in (stem, f"{stem}.json"):
            return short
    raise PebigridError(
        f"unknown example {name!r}; known examples: {', '.join(list_examples())}")


def _points(value: Any, what: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise PebigridError(f"{what} must be a list of (x, y) points, got shape {arr.shape}")
    return arr


def _polylines(value: Any, what: str) -> list[np.ndarray]:
    return [_points(v, f"{what} {k}") for k, v in enumerate(value)]


def load_example(name: str) -> dict[str, Any]:
    """Load a bundled example dataset.

    Parameters
    ----------
    name : str
        One of :func:`list_examples` (``"branets"``, ``"fractures"``, ``"geothermal"``), or
        the dataset's file name without ``.json`` (case-insensitive).

    Returns
    -------
    dict
        A new dictionary (change it freely) with the keys

        ``name`` : str
            The short name (as :func:`list_examples` gives it).
        ``dataset`` : str
            The dataset's own name (its file name without ``.json``).
        ``boundary`` : (k, 2) ndarray of float
            Vertices of the domain polygon, as stored (the ``geothermal`` outline repeats
            its first vertex at the end; ``branets`` does not).  For an example given as a
            box (``domain``), the four corners counter-clockwise from the origin.
        ``domain`` : (2,) ndarray of float or None
            ``(width, height)`` of a box with its lower corner at the origin, as MRST's
            ``domain_size``; None where the example gives a polygon.
        ``faults``, ``wells``, ``fractures`` : list of (k, 2) ndarray of float
            Face constraints (fault polylines, fracture segments) and cell constraints
            (wells; a vertical well is a single point, ``k = 1``); empty where the example
            has none.
        ``description``, ``origin``, ``units`` : str
            What the example is, where the data come from (MRST upr, GPLv3), the length
            unit.

    Raises
    ------
    PebigridError
        If ``name`` is not a bundled example; the message lists the known ones.

    Examples
    --------
    >>> ex = load_example("geothermal")
    >>> len(ex["faults"]), len(ex["wells"]), ex["wells"][0].shape
    (3, 8, (1, 2))
    >>> load_example("fractures")["domain"].tolist()
    [35.0, 120.0]
    """
    short = _resolve(name)
    stem = _EXAMPLES[short]
    text = resources.files("pebigrid").joinpath("data", f"{stem}.json").read_text("utf-8")
    raw = json.loads(text)
    domain = None
    if "domain" in raw:
        domain = np.asarray(raw["domain"], dtype=np.float64).ravel()
        if domain.shape != (2,) or not np.all(domain > 0):
            raise PebigridError(f"example {short!r}: domain must be (width, height) > 0, "
                                f"got {raw['domain']!r}")
    if "boundary" in raw:
        boundary = _points(raw["boundary"], f"example {short!r}: boundary")
    elif domain is not None:
        w, h = domain
        boundary = np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])
    else:  # pragma: no cover - every bundled file has one or the other
        raise PebigridError(f"example {short!r} has neither a boundary nor a domain")
    return {
        "name": short,
        "dataset": str(raw.get("name", stem)),
        "boundary": boundary,
        "domain": domain,
        "faults": _polylines(raw.get("faults", []), f"example {short!r}: fault"),
        "wells": _polylines(raw.get("wells", []), f"example {short!r}: well"),
        "fractures": _polylines(raw.get("fractures", []), f"example {short!r}: fracture"),
        "description": str(raw.get("description", "")),
        "origin": str(raw.get("origin", "")),
        "units": str(raw.get("units", "")),
    }


def demo_grid(name: str = "branets", num_sites: int = 3000, seed: int | None = 0) -> Grid:
    """Clipped PEBI grid of random sites in a bundled example's boundary (``pebigrid demo
    --cells N``).

    ``num_sites`` points are drawn uniformly in the bounding box of the example's boundary
    polygon; :func:`~pebigrid.voronoi.clipped_2d.clipped_pebi_2d` drops those outside, so the
    grid has fewer cells than ``num_sites`` wherever the domain is not a box.  The example's
    faults, fractures and wells are not honoured (that is what the constrained builders are
    for).

    Parameters
    ----------
    name : str
        A bundled example, see :func:`list_examples`.
    num_sites : int
        Number of random sites drawn in the bounding box, at least 1.
    seed : int or None
        Seed of :func:`numpy.random.default_rng`; the same seed gives the same grid.

    Returns
    -------
    Grid
        ``kind="clippedPebi2D"``; ``Grid.info`` records the sites dropped.

    Raises
    ------
    PebigridError
        Unknown example, ``num_sites < 1``, or no site inside the boundary.

    Examples
    --------
    >>> g = demo_grid("fractures", num_sites=100, seed=1)   # a box: every site is kept
    >>> g.num_cells
    100
    """
    if isinstance(num_sites, bool) or not isinstance(num_sites, (int, np.integer)) \
            or num_sites < 1:
        raise PebigridError(f"num_sites must be a positive integer, got {num_sites!r}")
    boundary = load_example(name)["boundary"]
    from ..voronoi.clipped_2d import clipped_pebi_2d

    lo = boundary.min(axis=0)
    hi = boundary.max(axis=0)
    rng = random_generator(seed)
    sites = lo + (hi - lo) * rng.random((int(num_sites), 2))
    return clipped_pebi_2d(sites, boundary)
