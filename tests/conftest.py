"""The quick loop and the whole suite.

``python -m pytest -q`` skips the tests marked ``slow`` (a quick loop, about two minutes
here); ``python -m pytest -q --slow`` runs everything, as CI and the README do.  A test is
``slow`` when it takes more than a few seconds and a faster test covers the same code:
the big example cases, the thread-count sweep, the map-coordinate catalogue.
"""

from __future__ import annotations

import pytest


def pytest_addoption(parser):
    parser.addoption("--slow", action="store_true", default=False,
                     help="also run the tests marked slow (the whole suite, as CI does)")


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: a test of more than a few seconds, skipped "
                                       "unless --slow is given")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--slow"):
        return
    skip = pytest.mark.skip(reason="slow: run with --slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
