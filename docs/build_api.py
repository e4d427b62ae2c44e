"""Write docs/api.md: the public API of pebigrid, from its docstrings.

Run ``python docs/build_api.py`` after changing a public signature or docstring; the test
suite checks that every public name is documented here.
"""

from __future__ import annotations

import inspect
from pathlib import Path

import pebigrid

MODULES = ["pebigrid.testing", "pebigrid.io", "pebigrid.io.tough", "pebigrid.io.pflotran",
           "pebigrid.io.modflow", "pebigrid.builders.cartesian", "pebigrid.cases.examples",
           "pebigrid.cases.casefile"]


def _entry(name: str, obj) -> str:
    try:
        sig = str(inspect.signature(obj))
    except (TypeError, ValueError):
        sig = ""
    doc = inspect.getdoc(obj) or ""
    summary = doc.split("\n\n")[0].replace("\n", " ")
    kind = "class" if inspect.isclass(obj) else "function"
    return f"### `{name}{sig}`\n\n*{kind}* — {summary}\n"


def build() -> str:
    out = ["# pebigrid API reference", "",
           "Generated from the docstrings by `docs/build_api.py`; the full parameter "
           "descriptions are in each docstring (`help(pebigrid.clipped_pebi_2d)`).", "",
           "## `pebigrid`", ""]
    for name in sorted(pebigrid.__all__):
        if name.startswith("__"):
            continue
        out.append(_entry(f"pebigrid.{name}", getattr(pebigrid, name)))
    import importlib

    for mod_name in MODULES:
        mod = importlib.import_module(mod_name)
        names = getattr(mod, "__all__", None) or [
            n for n, v in vars(mod).items()
            if not n.startswith("_") and callable(v) and getattr(v, "__module__", "") == mod_name]
        out += [f"## `{mod_name}`", ""]
        for name in sorted(names):
            out.append(_entry(f"{mod_name}.{name}", getattr(mod, name)))
    return "\n".join(out)


if __name__ == "__main__":
    Path(__file__).with_name("api.md").write_text(build())
