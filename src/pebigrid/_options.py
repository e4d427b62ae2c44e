"""Checks of scalar options shared by every module: each returns the value as a float or
raises :class:`~pebigrid.errors.OptionError` naming the option and what it got."""

from __future__ import annotations

import math

from .errors import OptionError

__all__ = ["flags", "numbers", "positive", "non_negative", "random_generator"]


def _number(name: str, value, wanted: str) -> float:
    if isinstance(value, (str, bytes, bool)) or getattr(
            getattr(value, "dtype", None), "kind", "f") in "USb?":
        raise OptionError(f"{name} must be {wanted}, got {value!r} (a "
                          f"{type(value).__name__}, not a number)")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise OptionError(f"{name} must be {wanted}, got {value!r}") from None
    if not math.isfinite(v):
        raise OptionError(f"{name} must be {wanted} (finite), got {value!r}")
    return v


def positive(name: str, value) -> float:
    """``value`` as a finite float > 0."""
    v = _number(name, value, "a positive number")
    if not v > 0:
        raise OptionError(f"{name} must be a positive number, got {value!r}")
    return v


def non_negative(name: str, value) -> float:
    """``value`` as a finite float >= 0."""
    v = _number(name, value, "a number >= 0")
    if not v >= 0:
        raise OptionError(f"{name} must be a number >= 0, got {value!r}")
    return v


def child_seed(seed: int, k: int) -> int:
    """An independent seed ``k`` drawn from ``seed`` (``SeedSequence([seed, k])``): the
    stream of fracture set ``k`` of a realisation, or of realisation ``k`` of an
    ensemble; the same two integers, the same seed, on any machine."""
    import numpy as np

    return int(np.random.SeedSequence([int(seed), int(k)]).generate_state(1)[0])


def random_generator(seed, name: str = "seed"):
    """A numpy ``Generator`` from ``seed``: None, a non-negative integer, a sequence of
    them, a ``SeedSequence`` or a ``Generator`` (returned as it is); anything else (a
    string, a float, a negative number) raises :class:`OptionError` naming ``name``.

    Examples
    --------
    >>> float(random_generator(3).random()) == float(random_generator(3).random())
    True
    >>> random_generator("x")
    Traceback (most recent call last):
    ...
    pebigrid.errors.OptionError: seed must be None, a non-negative integer or a sequence of them, got 'x'
    """
    import numpy as np

    if seed is None or isinstance(seed, (np.random.Generator, np.random.SeedSequence)):
        return np.random.default_rng(seed)

    def whole(v) -> bool:
        return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)) \
            and v >= 0

    ok = whole(seed) or (isinstance(seed, (list, tuple, np.ndarray)) and len(seed) > 0
                         and all(whole(v) for v in np.asarray(seed, dtype=object).ravel()))
    if not ok:
        raise OptionError(f"{name} must be None, a non-negative integer or a sequence of "
                          f"them, got {seed!r}")
    return np.random.default_rng(seed)


def numbers(name: str, value, wanted: str = "a number"):
    """``value`` as a flat float array; strings, booleans and other non-numbers raise
    :class:`OptionError` (``float("0.1")`` would take a string).

    Examples
    --------
    >>> numbers("cell_size", [1, 2.5]).tolist()
    [1.0, 2.5]
    >>> numbers("cell_size", "0.1")
    Traceback (most recent call last):
    ...
    pebigrid.errors.OptionError: cell_size must be a number, got '0.1'
    """
    import numpy as np

    try:
        kind = np.asarray(value).dtype.kind
    except (TypeError, ValueError):
        kind = "O"
    if isinstance(value, (str, bytes)) or kind not in "iuf":
        raise OptionError(f"{name} must be {wanted}, got {value!r}")
    return np.asarray(value, dtype=float).ravel()


def flags(name: str, value, count: int):
    """``value`` (one bool, or one per item) as a ``(count,)`` bool array; anything else
    raises :class:`OptionError` naming ``name`` and the count wanted.

    Examples
    --------
    >>> flags("interpolate_fc", True, 2).tolist(), flags("interpolate_fc", [1, 0], 2).tolist()
    ([True, True], [True, False])
    >>> flags("interpolate_fc", [True, False], 3)
    Traceback (most recent call last):
    ...
    pebigrid.errors.OptionError: interpolate_fc must be one bool or one per constraint (3), got [True, False]
    """
    import numpy as np

    arr = np.asarray(value, dtype=object)
    items = arr.ravel().tolist()
    good = all(isinstance(v, (bool, np.bool_)) or (isinstance(v, (int, np.integer))
                                                   and v in (0, 1)) for v in items)
    if not good or arr.ndim > 1 or (arr.ndim == 1 and arr.size != count):
        raise OptionError(f"{name} must be one bool or one per constraint ({count}), got "
                          f"{value!r}")
    return np.broadcast_to(np.asarray(items if arr.ndim else bool(items[0]), dtype=bool),
                           (count,)).copy()
