"""One switch for compiling the core's formulas.

Every formula of the core is written once, in plain Python on floats and numpy arrays, and
decorated with :func:`njit` (or :func:`leaf`, for formulas that allocate nothing). With numba
installed it is compiled; with ``NUMBA_DISABLE_JIT=1`` (or without numba) the very same source
runs as pure Python. The compiled trial kernel and the step-by-step in-process trial therefore
share every formula.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, cast

F = TypeVar("F", bound=Callable[..., Any])


def _drop_stale_cache() -> None:
    """numba's on-disk cache checks only the source file of the cached function itself, but a
    compiled caller (the trial kernel) has its callees from other modules inlined: after an edit
    to dynamics.py it would keep running the old dynamics. So the whole package's cache is keyed
    on a digest of every module that compiles formulas; any change there drops all of it."""
    pkg = Path(__file__).resolve().parent
    try:
        sources = [p.read_bytes() for p in sorted(pkg.rglob("*.py"))]
        digest = hashlib.sha256(b"\0".join(s for s in sources if b"weightlift_ros.jit import" in s
                                            or b"def leaf(" in s)).hexdigest()
        cache = pkg / "__pycache__"
        stamp = cache / "numba-sources.sha256"
        if stamp.is_file() and stamp.read_text(encoding="ascii") == digest:
            return
        for f in pkg.rglob("__pycache__/*.nb[ic]"):
            f.unlink(missing_ok=True)
        cache.mkdir(exist_ok=True)
        tmp = cache / f"numba-sources.{os.getpid()}.tmp"
        tmp.write_text(digest, encoding="ascii")
        os.replace(tmp, stamp)
    except OSError:     # a read-only install: numba then caches per user, as it decides
        pass

try:
    import numba as _numba

    _drop_stale_cache()

    def njit(fn: F) -> F:
        return cast(F, _numba.njit(cache=True, nogil=True)(fn))

    def leaf(fn: F) -> F:
        """:func:`njit` for a formula that allocates nothing: compiled without the runtime's
        reference counting. A compiled caller then passes it arrays without two atomic calls per
        array and call, and LLVM inlines it - most of the compiled trial's speed (docs/performance.md).
        A leaf that allocated would fail to compile, loudly."""
        return cast(F, _numba.njit(cache=True, nogil=True, _nrt=False)(fn))

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - numba is a dependency; this keeps a pure install usable

    def njit(fn: F) -> F:
        return fn

    leaf = njit

    HAVE_NUMBA = False
