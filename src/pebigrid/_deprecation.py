"""Renamed parameters keep working for a while, with a :class:`DeprecationWarning`.

:func:`renamed` wraps a function whose keyword ``old`` is now called ``new``: a call with
``old=`` warns and passes the value on as ``new=``; a call with both raises
:class:`~pebigrid.errors.OptionError`.  The wrapper's signature is the function's own
(``inspect.signature`` follows ``__wrapped__``), and ``__renamed__`` lists the old names,
so the case-file reader accepts them too.  See docs/conventions.md.
"""

from __future__ import annotations

import functools
import warnings
from typing import Any, Callable

from .errors import OptionError


def renamed(**old_to_new: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorator: ``@renamed(G="grid")`` keeps ``f(G=...)`` working as ``f(grid=...)``."""

    def decorate(func: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(func)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            for old, new in old_to_new.items():
                if old in kwargs:
                    if new in kwargs:
                        raise OptionError(f"{func.__name__}: give {new}= only ({old}= is its "
                                          "old name)")
                    warnings.warn(f"{func.__name__}({old}=...) is deprecated: the parameter "
                                  f"is now called {new}", DeprecationWarning, stacklevel=2)
                    kwargs[new] = kwargs.pop(old)
            return func(*args, **kwargs)

        wrapper.__renamed__ = {**getattr(func, "__renamed__", {}), **old_to_new}
        return wrapper

    return decorate
