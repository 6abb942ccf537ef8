"""SRS with a search size per parameter (a diagnostic beside the paper's one sigma for all).

The PD vector mixes targets (rad) and gain-matrix entries (dimensionless). With Kp = 1000 the
shoulder's initial PD output is thousands of Nm (-777 to -4377 Nm over the first controller), so
its saturated torque changes sign only when row 1 of W1 moves by about 1 - at sigma = 0.05 a
rare walk. Here SRS runs unchanged (srs.SimpleRandomSearch, Table 1) in scaled coordinates
z = x / s: a test point is x + s * dz, dz ~ N(0, sigma^2 I), so parameter i is searched with
sigma * s_i; sigma_min, gamma, alpha and the box are those of the schedule, scaled alike.

Scales (the timing vector is never scaled):
- ``srs-gains4`` / ``srs-gains16``: every gain entry's sigma 4x / 16x the targets' (powers of
  two, so x -> z -> x is exact and the phase's initial point is the best program itself);
- ``srs-range``: each parameter's sigma in proportion to its allowed range, targets at 1
  (gains then get 40 / 4 pi = 3.2x).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from weightlift_ros.model.units import FloatArray
from weightlift_ros.policy.motor_program import GAIN_RANGE, TARGET_RANGE
from weightlift_ros.search.srs import SimpleRandomSearch, SRSSettings


def _pd_controllers(size: int) -> int | None:
    """n when a vector of ``size`` is the PD vector of n controllers (12 n values), else None (a
    timing vector has n <= 8 values)."""
    return size // 12 if size >= 12 and size % 12 == 0 else None


def gain_scale(factor: float) -> Callable[[int], FloatArray]:
    def scale(size: int) -> FloatArray:
        n = _pd_controllers(size)
        if n is None:
            return np.ones(size)
        return np.concatenate([np.ones(3 * n), np.full(9 * n, factor)])
    return scale


def range_scale(size: int) -> FloatArray:
    n = _pd_controllers(size)
    if n is None:
        return np.ones(size)
    ratio = (GAIN_RANGE[1] - GAIN_RANGE[0]) / (TARGET_RANGE[1] - TARGET_RANGE[0])
    return np.concatenate([np.ones(3 * n), np.full(9 * n, ratio)])


class ScaledSRS:
    """SimpleRandomSearch on z = x / s; asks and tells in x."""

    def __init__(self, x0: FloatArray, settings: SRSSettings, rng: np.random.Generator,
                 bounds: tuple[FloatArray, FloatArray], scale: FloatArray) -> None:
        self.scale = np.asarray(scale, dtype=np.float64)
        lo, hi = bounds
        self._srs = SimpleRandomSearch(np.asarray(x0) / self.scale, settings, rng,
                                       lo / self.scale, hi / self.scale)
        self._z: FloatArray | None = None
        self._x: FloatArray | None = None
        self.sigma = self._srs.sigma
        self.x_best: FloatArray | None = None
        self.y_best = self._srs.y_best

    def ask(self) -> FloatArray:
        self._z = self._srs.ask()
        self._x = self._z * self.scale
        return self._x.copy()

    def tell(self, x: FloatArray, y: float) -> None:
        if self._x is None or self._z is None or not np.array_equal(x, self._x):
            raise RuntimeError("scaled SRS: tell() must answer the point of the last ask()")
        z, self._z, self._x = self._z, None, None
        self._srs.tell(z, y)
        self.sigma = self._srs.sigma
        self.y_best = self._srs.y_best
        zb = self._srs.x_best
        self.x_best = None if zb is None else zb * self.scale


Factory = Callable[[FloatArray, SRSSettings, np.random.Generator, tuple[FloatArray, FloatArray]],
                   ScaledSRS]


def factory(scale: Callable[[int], FloatArray]) -> Factory:
    def make(x0: FloatArray, settings: SRSSettings, rng: np.random.Generator,
             bounds: tuple[FloatArray, FloatArray]) -> ScaledSRS:
        return ScaledSRS(x0, settings, rng, bounds, scale(len(x0)))
    return make


FACTORIES = {"srs-gains4": factory(gain_scale(4.0)), "srs-gains16": factory(gain_scale(16.0)),
             "srs-range": factory(range_scale)}
