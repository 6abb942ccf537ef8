"""Optional sensor noise (SPEC §2): zero-mean Gaussian on the measured q and qd, seeded."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from weightlift_ros.model.units import NOISE_STD_RANGE, FloatArray

_BLOCK = 1024


@dataclass(frozen=True)
class SensorNoise:
    q_std: float = 0.0      # rad
    qd_std: float = 0.0     # rad/s
    seed: int = 0

    @property
    def enabled(self) -> bool:
        return self.q_std > 0.0 or self.qd_std > 0.0

    def validate(self) -> SensorNoise:
        for name, v in (("noise.q_std", self.q_std), ("noise.qd_std", self.qd_std)):
            lo, hi = NOISE_STD_RANGE
            if not (np.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"{name}: {v} is outside the allowed range [{lo:g}, {hi:g}]")
        if not (0 <= self.seed < 2**63):
            raise ValueError(f"noise.seed: {self.seed} is outside the allowed range [0, 2^63)")
        return self


class NoiseStream:
    """Sample k's noise, (q1..q3, qd1..qd3), drawn in order from one seeded Generator.

    Drawing in fixed blocks keeps sample k's value independent of how far anyone looked ahead,
    so the simulator node and the in-process trial see the same numbers.
    """

    def __init__(self, noise: SensorNoise) -> None:
        self._scale = np.array([noise.q_std] * 3 + [noise.qd_std] * 3)
        self._rng = np.random.default_rng(noise.seed)
        self._table = np.zeros((0, 6))

    def table(self, n: int) -> FloatArray:
        """The first n samples' noise, shape (n, 6)."""
        while self._table.shape[0] < n:
            block = self._rng.standard_normal((_BLOCK, 6)) * self._scale
            self._table = np.vstack([self._table, block])
        return self._table[:n]

    def sample(self, k: int) -> FloatArray:
        return self.table(k + 1)[k]
