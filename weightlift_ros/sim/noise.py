"""Optional sensor noise (SPEC §2): zero-mean Gaussian on the measured q and qd, seeded."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from weightlift_ros.model.units import DERIVED_SEED_RANGE, NOISE_STD_RANGE, FloatArray, outside

_BLOCK = 1024


@dataclass(frozen=True)
class SensorNoise:
    q_std: float = 0.0      # rad
    qd_std: float = 0.0     # rad/s
    seed: int = 0

    @property
    def enabled(self) -> bool:
        return self.q_std > 0.0 or self.qd_std > 0.0

    def of_trial(self, trial: int) -> SensorNoise:
        """Trial k's noise: the same stds, seed + k (in-process and over the graph alike)."""
        return SensorNoise(self.q_std, self.qd_std, self.seed + trial)

    def validate(self) -> SensorNoise:
        for name, v in (("noise.q_std", self.q_std), ("noise.qd_std", self.qd_std)):
            lo, hi = NOISE_STD_RANGE
            if not (np.isfinite(v) and lo <= v <= hi):
                raise ValueError(outside(name, v, lo, hi))
        lo_s, hi_s = DERIVED_SEED_RANGE
        if not (lo_s <= self.seed <= hi_s):
            raise ValueError(outside("noise.seed", self.seed, lo_s, hi_s))
        return self


class NoiseStream:
    """Sample k's noise, (q1..q3, qd1..qd3): row k of ``default_rng(seed).standard_normal((n, 6))
    * scale``, drawn in order on demand.

    Drawing the same generator in chunks into one table yields the very same numbers however far
    anyone looked ahead, so the simulator node, the in-process trial and the compiled kernel (which
    asks for rows in chunks of its own) see the same noise - and a trial that ends after 2 s draws
    2 s of noise, not 5."""

    def __init__(self, noise: SensorNoise, rows_max: int | None = None) -> None:
        self._rng = np.random.default_rng(noise.seed)
        self._scale = np.array([noise.q_std] * 3 + [noise.qd_std] * 3)
        self._max = rows_max
        self._table = np.empty((min(rows_max or _BLOCK, _BLOCK), 6))
        self.rows = 0

    def table(self, n: int) -> FloatArray:
        """The first n rows (at most ``rows_max``), shape (n, 6)."""
        if self._max is not None:
            n = min(n, self._max)
        if n > self._table.shape[0]:
            grown = np.empty((max(n, 2 * self._table.shape[0]), 6))
            grown[:self.rows] = self._table[:self.rows]
            self._table = grown
        if n > self.rows:
            block = self._table[self.rows:n]
            self._rng.standard_normal(out=block)
            block *= self._scale
            self.rows = n
        return self._table[:n]

    def sample(self, k: int) -> FloatArray:
        if k >= self.rows:
            self.table(max(k + 1, self.rows + _BLOCK))
        return self._table[k]
