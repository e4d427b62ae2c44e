"""Every exception and warning pebigrid raises, in one place.

Every error that pebigrid raises on bad input is a :class:`PebigridError`, which is also a
:class:`ValueError`, so ``except ValueError`` keeps working for generic callers::

    PebigridError (ValueError)
    ├── InvalidGeometryError      input shapes: sites, outline, faults, wells, surfaces
    │   └── NearDegenerateSitesError  3D sites too nearly cospherical to clip
    ├── ConstraintConflictError   constraints that cannot be honoured together
    ├── OptionError               an option (a number, a name, a callable) out of range
    ├── CaseFileError             a case file: names file, key and problem
    ├── ReadError                 a grid file that cannot be read
    ├── WriteError                a grid that cannot be written in the chosen format
    ├── InvalidGridError          a Grid that violates an invariant (pebigrid.testing)
    └── InternalError             a step that failed where it should not (a bug: report it)

    ConvergenceWarning (UserWarning)  an iteration stopped at its cap

Internal control flow (a retry signal, the CLI's exit) uses private exceptions that
never leave the module raising them.
"""

from __future__ import annotations

__all__ = [
    "PebigridError",
    "InvalidGeometryError",
    "NearDegenerateSitesError",
    "ConstraintConflictError",
    "OptionError",
    "CaseFileError",
    "ReadError",
    "WriteError",
    "InvalidGridError",
    "InternalError",
    "ConvergenceWarning",
]


class PebigridError(ValueError):
    """Base class of every error pebigrid raises on bad input."""


class InvalidGeometryError(PebigridError):
    """Input geometry (sites, boundary polygon, constraint) is malformed or unusable."""


class NearDegenerateSitesError(InvalidGeometryError):
    """Near-cospherical 3D sites whose shared faces the clipping kernel cannot make
    agree; :func:`~pebigrid.mirrored_pebi_3d` (Qhull, convex domains) takes them."""


class ConstraintConflictError(PebigridError):
    """Constraints cannot be honoured together at the requested resolution."""


class OptionError(PebigridError):
    """An option is out of range or of the wrong kind (``cell_size=-1``,
    ``method="newton"``, ``max_iter=2.5``); the message names the option."""


class CaseFileError(PebigridError):
    """A case file cannot be read or is invalid; the message names file, key and problem."""


class ReadError(PebigridError):
    """A grid file cannot be read: unknown format, missing fields or corrupt content."""


class WriteError(PebigridError):
    """A grid cannot be written: unknown format, or content the format cannot hold (a
    value it has no field for, a cell shape its readers reject)."""


class InvalidGridError(PebigridError):
    """A Grid violates one of its invariants (raised by :mod:`pebigrid.testing`)."""


class InternalError(PebigridError):
    """A step failed where it should not have (a degenerate Voronoi topology, a failed
    walk); builders catch it and retry or re-raise it as a geometry error naming the
    input.  Seen by a user, it is a bug: please report it with the input."""


class ConvergenceWarning(UserWarning):
    """An iteration (DistMesh, the centroidal optimisation) stopped at its cap before the
    points came to rest."""
