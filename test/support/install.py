"""A checkout's files copied elsewhere, as a fresh clone would have them (for builds and
installs from a copy)."""

from __future__ import annotations

import shutil
from pathlib import Path

from test.support.procs import REPO


def copy_sources(dst: Path) -> None:
    """The files a checkout has (no venv, no build output, no bags)."""
    skip = {".venv", ".git", "build", "install", "log", "bags", "out", ".pytest_cache",
            ".mypy_cache", ".ruff_cache", ".hypothesis", "__pycache__"}

    def ignore(_d: str, names: list[str]) -> set[str]:
        return {n for n in names if n in skip or n.endswith((".egg-info", ".nbi", ".nbc", ".pyc"))}

    shutil.copytree(REPO, dst, ignore=ignore)
