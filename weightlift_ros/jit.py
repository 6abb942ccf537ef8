"""One switch for compiling the core's formulas.

Every formula of the core is written once, in plain Python on floats and numpy arrays, and
decorated with :func:`njit`. With numba installed it is compiled; with ``NUMBA_DISABLE_JIT=1`` (or
without numba) the very same source runs as pure Python. The compiled trial kernel and the
step-by-step in-process trial therefore share every formula.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

try:
    import numba as _numba

    def njit(fn: F) -> F:
        return _numba.njit(cache=True, nogil=True)(fn)  # type: ignore[no-any-return]

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - numba is a dependency; this keeps a pure install usable

    def njit(fn: F) -> F:
        return fn

    HAVE_NUMBA = False
