"""The ``>>>`` examples of the user docs run: docs/transforms.md ("use one transform in your own TorchRL env") and
any in README.md."""
from __future__ import annotations

import doctest
import logging
from pathlib import Path

import pytest
import torchrl  # noqa: F401  (imported first: its import sets its logger's level, which the test lowers)

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", ["docs/transforms.md", "README.md"])
def test_doc_examples_run(name):
    path = ROOT / name
    if ">>>" not in path.read_text():
        pytest.skip(f"{name} has no >>> example")
    torchrl_logger = logging.getLogger("torchrl")      # its INFO lines (e.g. "check_env_specs succeeded!") go
    level = torchrl_logger.level                       # to stdout, where doctest would read them as output
    torchrl_logger.setLevel(logging.WARNING)
    try:
        result = doctest.testfile(str(path), module_relative=False, raise_on_error=False, verbose=False,
                                  optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    finally:
        torchrl_logger.setLevel(level)
    assert result.attempted > 0 and result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"
