"""The package's optional extras in the tests. A test module of an extra skips only when that
extra's distribution is not installed at all; once installed it is imported like any other
module, so an import that breaks fails the tests instead of skipping them.
requirements-dev.txt installs every extra the tests use (test/test_suite_rules.py checks), so in
CI none of them skips."""

from __future__ import annotations

import importlib
import importlib.metadata
from types import ModuleType

import pytest


def optional_extra(module: str, distribution: str, extra: str) -> ModuleType:
    """``module``, imported; a module-level skip if ``distribution`` (of the extra ``extra``) is
    not installed."""
    try:
        importlib.metadata.distribution(distribution)
    except importlib.metadata.PackageNotFoundError:
        pytest.skip(f"{distribution} is not installed: the optional extra, pip install .[{extra}]",
                    allow_module_level=True)
    return importlib.import_module(module)
