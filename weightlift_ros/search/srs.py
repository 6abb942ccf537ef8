"""Simple random search (paper Table 1), with pycma's ask/tell interface.

The first ``ask`` returns the initial point (Table 1's initialise step, y_best <- EVALUATE(x));
each later ``ask`` returns a test point x + dx, dx ~ N(0, sigma^2 I). ``tell`` keeps the best,
moves the base point toward the test point (probability beta) or toward the best point
(probability 1 - beta) by the step alpha, and decays sigma <- max(gamma sigma, sigma_min).
Test points are projected onto an optional box (the motor program's valid parameter ranges);
the projected point is the one evaluated, kept and stepped toward.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from weightlift_ros.model.units import FloatArray, outside


@dataclass(frozen=True)
class SRSSettings:
    sigma: float
    sigma_min: float
    gamma: float
    alpha: float
    beta: float

    def validate(self, where: str = "srs") -> SRSSettings:
        for name, v, lo, hi in (("alpha", self.alpha, 0.0, 1.0), ("beta", self.beta, 0.0, 1.0),
                                ("gamma", self.gamma, 0.0, 1.0), ("sigma", self.sigma, 0.0, 1e3),
                                ("sigma_min", self.sigma_min, 0.0, 1e3)):
            if not (np.isfinite(v) and lo <= v <= hi):
                raise ValueError(outside(f"{where}.{name}", v, lo, hi))
        return self


class SimpleRandomSearch:
    def __init__(self, x0: FloatArray, settings: SRSSettings, rng: np.random.Generator,
                 lower: FloatArray | None = None, upper: FloatArray | None = None) -> None:
        self.settings = settings.validate()
        self.base = np.array(x0, dtype=np.float64)
        self.sigma = settings.sigma
        self.rng = rng
        self.lower = lower
        self.upper = upper
        self.x_best: FloatArray | None = None
        self.y_best = np.inf
        self.iterations = 0
        self._pending: FloatArray | None = None

    def _project(self, x: FloatArray) -> FloatArray:
        if self.lower is not None or self.upper is not None:
            x = np.clip(x, self.lower, self.upper)
        return x

    def ask(self) -> FloatArray:
        if self._pending is not None:
            raise RuntimeError("SRS: tell() the pending point before asking again")
        if self.x_best is None:
            x = self._project(self.base.copy())
        else:
            x = self._project(self.base + self.rng.normal(0.0, self.sigma, self.base.shape))
        self._pending = x
        return x.copy()

    def tell(self, x: FloatArray, y: float) -> None:
        if self._pending is None or not np.array_equal(x, self._pending):
            raise RuntimeError("SRS: tell() must answer the point of the last ask()")
        self._pending = None
        if not np.isfinite(y):
            raise ValueError(f"SRS: cost must be finite, got {y}")
        if self.x_best is None:
            self.base = x.copy()
            self.x_best = x.copy()
            self.y_best = float(y)
            return
        if y < self.y_best:
            self.x_best = x.copy()
            self.y_best = float(y)
        s = self.settings
        if self.rng.random() < s.beta:
            self.base = self.base + s.alpha * (x - self.base)
        else:
            self.base = self.base + s.alpha * (self.x_best - self.base)
        self.sigma = max(s.gamma * self.sigma, s.sigma_min)
        self.iterations += 1
