"""Sites for constraints: face constraints (faults, fractures), cell constraints (wells),
and conflict removal for background sites."""

from .._lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, {})
