"""SRS with per-parameter search sizes (search/scaled.py): SRS itself in scaled coordinates."""

from __future__ import annotations

import numpy as np
import pytest

from weightlift_ros.search.optimizer import OPTIMIZERS
from weightlift_ros.search.scaled import ScaledSRS, gain_scale, range_scale
from weightlift_ros.search.srs import SimpleRandomSearch, SRSSettings

SETTINGS = SRSSettings(sigma=0.05, sigma_min=0.01, gamma=0.99, alpha=0.3, beta=0.0)


def _drive(opt: object, n: int, cost: object) -> list[np.ndarray]:
    xs = []
    for _ in range(n):
        x = opt.ask()          # type: ignore[attr-defined]
        xs.append(x)
        opt.tell(x, cost(x))   # type: ignore[attr-defined,operator]
    return xs


def test_unit_scale_is_srs() -> None:
    x0 = np.linspace(-1, 1, 24)
    bounds = (np.full(24, -20.0), np.full(24, 20.0))
    a = SimpleRandomSearch(x0, SETTINGS, np.random.default_rng(3), *bounds)
    b = ScaledSRS(x0, SETTINGS, np.random.default_rng(3), bounds, np.ones(24))
    cost = lambda x: float(np.sum((x - 0.3) ** 2))      # noqa: E731
    for xa, xb in zip(_drive(a, 200, cost), _drive(b, 200, cost), strict=True):
        assert np.array_equal(xa, xb)
    assert a.x_best is not None and b.x_best is not None
    assert np.array_equal(a.x_best, b.x_best) and a.y_best == b.y_best and a.sigma == b.sigma


def test_gain_entries_move_16x_more() -> None:
    x0 = np.zeros(24)
    scale = gain_scale(16.0)(24)
    assert np.array_equal(scale[:6], np.ones(6)) and np.array_equal(scale[6:], np.full(18, 16.0))
    opt = ScaledSRS(x0, SRSSettings(0.05, 0.05, 1.0, 0.3, 0.0), np.random.default_rng(0),
                    (np.full(24, -1e3), np.full(24, 1e3)), scale)
    steps = np.array(_drive(opt, 2000, lambda x: 1.0)[1:])   # never better: base stays at x0
    ratio = steps[:, 6:].std() / steps[:, :6].std()
    assert ratio == pytest.approx(16.0, rel=0.1)
    assert steps[:, :6].std() == pytest.approx(0.05, rel=0.1)


def test_first_point_is_x0_and_box_holds() -> None:
    x0 = np.array([0.1] * 6 + [1.0, 0.0, 0.0] * 6)
    lo, hi = np.full(24, -2.0), np.full(24, 2.0)
    opt = OPTIMIZERS["srs-gains16"](x0, SRSSettings(1.0, 1.0, 1.0, 0.3, 0.0), np.random.default_rng(1),
                                    (lo, hi))
    xs = _drive(opt, 300, lambda x: float(np.sum(x ** 2)))
    assert np.array_equal(xs[0], x0)
    assert all(np.all(lo <= x) and np.all(x <= hi) for x in xs)


def test_timing_vector_unscaled() -> None:
    assert np.array_equal(gain_scale(16.0)(2), np.ones(2))
    assert np.array_equal(range_scale(3), np.ones(3))
    assert range_scale(24)[6] == pytest.approx(40.0 / (4.0 * np.pi))
