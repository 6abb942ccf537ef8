"""The experiments' statistics: the Wilson interval (reported for every rate in docs/results.md)."""

from __future__ import annotations

import math

import pytest

from weightlift_ros.experiments.common import mann_whitney, welch, wilson


@pytest.mark.parametrize("k, n, lo, hi", [
    (0, 50, 0.0, 0.0713500342),         # results/reversal: plain, 0/50
    (6, 50, 0.0561752371, 0.2380507889),
    (3, 50, 0.0206145964, 0.1621734337),
    (3, 20, 0.0523678, 0.3604233),        # 5.2-36.0 %
    (20, 20, 0.8388699, 1.0),
])
def test_wilson_numbers(k: int, n: int, lo: float, hi: float) -> None:
    a, b = wilson(k, n)
    assert a == pytest.approx(lo, abs=1e-7) and b == pytest.approx(hi, abs=1e-7)
    assert 0.0 <= a <= k / n <= b <= 1.0


def test_wilson_empty() -> None:
    assert all(math.isnan(x) for x in wilson(0, 0))


def test_tests_see_a_shift() -> None:
    a = [4.0, 4.25, 4.5, 4.75, 5.0, 4.5]
    b = [x + 2.0 for x in a]
    assert welch(a, b) < 1e-4 and mann_whitney(a, b) < 0.01
    assert welch(a, a) == 1.0 and mann_whitney(a, a) == 1.0
