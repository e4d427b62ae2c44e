"""Exception classes.

Every error that pebigrid raises on bad input is a :class:`PebigridError`, which is also a
:class:`ValueError`, so ``except ValueError`` keeps working for generic callers.
"""

from __future__ import annotations

__all__ = [
    "PebigridError",
    "InvalidGeometryError",
    "ConstraintConflictError",
    "ReadError",
    "InvalidGridError",
]


class PebigridError(ValueError):
    """Base class of every error pebigrid raises on bad input."""


class InvalidGeometryError(PebigridError):
    """Input geometry (sites, boundary polygon, constraint) is malformed or unusable."""


class ConstraintConflictError(PebigridError):
    """Constraints cannot be honoured together at the requested resolution."""


class ReadError(PebigridError):
    """A grid file cannot be read: unknown format, missing fields or corrupt content."""


class InvalidGridError(PebigridError):
    """A Grid violates one of its invariants (raised by :mod:`pebigrid.testing`)."""
