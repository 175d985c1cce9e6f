"""Every docstring example of the library runs and prints what it shows (one test per module)."""
from __future__ import annotations

import doctest
import importlib
import logging
import importlib.util
import pkgutil

import pytest

import bbhgg

MODULES = sorted(m.name for m in pkgutil.walk_packages(bbhgg.__path__, "bbhgg."))
OPTIONAL = {"bbhgg.envs.gym_adapter": "gymnasium"}   # modules of an optional extra


SLOW = {"bbhgg.train.async_eval"}                       # its example starts a test worker process


@pytest.mark.parametrize("name", [pytest.param(m, marks=pytest.mark.slow) if m in SLOW else m for m in MODULES])
def test_docstring_examples(name):
    if name in OPTIONAL and importlib.util.find_spec(OPTIONAL[name]) is None:
        pytest.skip(f"{name} needs the optional {OPTIONAL[name]}")
    module = importlib.import_module(name)
    torchrl_logger = logging.getLogger("torchrl")      # its INFO lines (e.g. "Initialized LazyTensorStorage") go
    level = torchrl_logger.level                       # to stdout, where doctest would read them as output
    torchrl_logger.setLevel(logging.WARNING)
    try:
        result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    finally:
        torchrl_logger.setLevel(level)
    assert result.failed == 0, f"{result.failed} of {result.attempted} docstring examples of {name} failed (run " \
                               f"`python -m pytest --doctest-modules {module.__file__}` to see them)"


def test_the_modules_have_examples():
    """Not a count to keep up: a guard against the collection above silently finding nothing."""
    assert len(MODULES) > 30 and "bbhgg.train.async_eval" in MODULES
