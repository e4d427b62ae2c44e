"""Cases: ``casefile`` (TOML case files: read, check, build), ``examples`` (the bundled
inputs of the chapter's worked examples)."""

from __future__ import annotations

from .._lazy import lazy_exports

_NAMES = {
    "Case": ".casefile",
    "Layers": ".casefile",
    "build_case": ".casefile",
    "case_to_toml": ".casefile",
    "example_case": ".casefile",
    "layer_case": ".casefile",
    "load_case": ".casefile",
    "parse_case": ".casefile",
    "demo_grid": ".examples",
    "list_examples": ".examples",
    "load_example": ".examples",
}

__all__ = list(_NAMES)
__getattr__, __dir__ = lazy_exports(__name__, _NAMES)
