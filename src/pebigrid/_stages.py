"""Stage reports of long builds: builders name each main step as they start it
(:func:`stage`), and whoever listens (the command line's progress display, a log) hears
it.  Nothing is printed when nobody listens.

Examples
--------
>>> heard = []
>>> with listening(lambda name, count, unit: heard.append((name, count, unit))):
...     stage("constraint sites", 120, "sites")
>>> heard
[('constraint sites', 120, 'sites')]
>>> stage("not heard")  # no listener: nothing happens
"""

from __future__ import annotations

import contextlib
from typing import Callable, Iterator

Listener = Callable[[str, "int | None", str], None]
_listeners: list[Listener] = []


def stage(name: str, count: int | None = None, unit: str = "") -> None:
    """Tell the listeners that the step ``name`` starts (``count`` ``unit``: what it works
    on, where known: ``1021, "sites"``)."""
    for listener in list(_listeners):
        listener(name, count, unit)


@contextlib.contextmanager
def listening(listener: Listener) -> Iterator[None]:
    """Call ``listener(name, count, unit)`` for every :func:`stage` inside the block."""
    _listeners.append(listener)
    try:
        yield
    finally:
        _listeners.remove(listener)
