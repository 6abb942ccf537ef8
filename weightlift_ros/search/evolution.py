"""Direct optimizers beyond SRS, behind the same sequential ask/tell protocol
(:class:`weightlift_ros.search.optimizer.Optimizer`) and registered with the shaping schedule:

- ``cmaes``: CMA-ES (Hansen), the ``cma`` package; a generation of lambda test points is asked
  one trial at a time and told to CMA-ES when its last cost is in.
- ``sep-cmaes``: the same with a diagonal covariance (``CMA_diagonal``): linear cost per update,
  often better at 24-36 dimensions and a budget of 200.
- ``one-plus-one``: the (1+1)-ES with the 1/5th success rule (Rechenberg; Kern et al. 2004's
  constants): a test point replaces the parent when no worse; sigma grows by exp(1/3) on a
  success (strictly better) and shrinks by exp(-1/12) otherwise, floored at sigma_min as in SRS.

Every optimizer uses the phase's SRS settings for what they share: the initial search size sigma
(s for the timing phase, rad and gain units for the PD phase) and sigma_min; the budget is the
schedule's (50 + 200 trials per payload), the first ask is the initial point (so a phase's
trial 0 evaluates the best program so far, exactly as with SRS), and x_best/y_best are the best
told point (the initial one, then each strictly better one). Randomness comes only from the run's
Generator, so runs are reproducible.

:mod:`weightlift_ros.search.optimizer` lists them beside SRS: ``ShapingSchedule(optimizer="cmaes")``
or ``optimizer: cmaes`` in a schedule file.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np

from weightlift_ros.model.units import FloatArray
from weightlift_ros.search.srs import SRSSettings


class _Sequential:
    """Shared bookkeeping: the pending point, the initial evaluation, the best point."""

    def __init__(self, x0: FloatArray, settings: SRSSettings,
                 bounds: tuple[FloatArray, FloatArray]) -> None:
        self.x0 = np.array(x0, dtype=np.float64)
        self.settings = settings.validate()
        self.lower, self.upper = (np.asarray(b, dtype=np.float64) for b in bounds)
        self.sigma = float(settings.sigma)
        self.x_best: FloatArray | None = None
        self.y_best = math.inf
        self.evaluations = 0
        self._pending: FloatArray | None = None

    def ask(self) -> FloatArray:
        if self._pending is not None:
            raise RuntimeError(f"{type(self).__name__}: tell() the pending point before asking again")
        x = np.clip(self.x0, self.lower, self.upper) if self.x_best is None else self._ask()
        self._pending = np.array(x, dtype=np.float64)
        return self._pending.copy()

    def tell(self, x: FloatArray, y: float) -> None:
        if self._pending is None or not np.array_equal(x, self._pending):
            raise RuntimeError(f"{type(self).__name__}: tell() must answer the point of the last ask()")
        if not math.isfinite(y):
            raise ValueError(f"{type(self).__name__}: cost must be finite, got {y}")
        self._pending = None
        self.evaluations += 1
        first = self.x_best is None
        if first or y < self.y_best:
            self.x_best = np.array(x, dtype=np.float64)
            self.y_best = float(y)
        if first:
            self._start(np.array(x, dtype=np.float64), float(y))
        else:
            self._tell(np.array(x, dtype=np.float64), float(y))

    def _start(self, x: FloatArray, y: float) -> None:
        raise NotImplementedError

    def _ask(self) -> FloatArray:
        raise NotImplementedError

    def _tell(self, x: FloatArray, y: float) -> None:
        raise NotImplementedError


class CMAES(_Sequential):
    """pycma's CMAEvolutionStrategy, asked and told one point at a time."""

    def __init__(self, x0: FloatArray, settings: SRSSettings, rng: np.random.Generator,
                 bounds: tuple[FloatArray, FloatArray], diagonal: bool = False) -> None:
        super().__init__(x0, settings, bounds)
        self.rng = rng
        self.diagonal = diagonal
        self._es: Any = None
        self._population: list[FloatArray] = []
        self._costs: list[float] = []

    def _start(self, x: FloatArray, y: float) -> None:
        import cma

        opts = {
            "bounds": [self.lower.tolist(), self.upper.tolist()],
            # pycma draws from numpy's global generator; reseeding it from the run's Generator at
            # every phase keeps a run reproducible and independent of the other runs
            "seed": int(self.rng.integers(1, 2**31 - 1)),
            "verbose": -9, "verb_log": 0, "verb_disp": 0,
            # the schedule, not CMA-ES, ends a phase: no termination on flat 500-cost plateaus
            "tolfun": 0.0, "tolfunhist": 0.0, "tolx": 0.0, "tolflatfitness": 10**9,
            "tolstagnation": 10**9, "tolconditioncov": math.inf,
            "CMA_diagonal": self.diagonal,
        }
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self._es = cma.CMAEvolutionStrategy(x.tolist(), self.settings.sigma, opts)
        self.sigma = float(self._es.sigma)

    def _ask(self) -> FloatArray:
        if not self._population:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                self._population = [np.asarray(p, dtype=np.float64) for p in self._es.ask()]
            self._asked: list[FloatArray] = list(self._population)
            self._costs = []
        return self._population.pop(0)

    def _tell(self, x: FloatArray, y: float) -> None:
        self._costs.append(y)
        if not self._population:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                self._es.tell(self._asked, self._costs)
            self.sigma = float(self._es.sigma)


class OnePlusOneES(_Sequential):
    """(1+1)-ES with the 1/5th success rule."""

    UP = math.exp(1.0 / 3.0)
    DOWN = math.exp(-1.0 / 12.0)

    def __init__(self, x0: FloatArray, settings: SRSSettings, rng: np.random.Generator,
                 bounds: tuple[FloatArray, FloatArray]) -> None:
        super().__init__(x0, settings, bounds)
        self.rng = rng
        self.parent = self.x0.copy()
        self.y_parent = math.inf

    def _start(self, x: FloatArray, y: float) -> None:
        self.parent = x
        self.y_parent = y

    def _ask(self) -> FloatArray:
        return np.clip(self.parent + self.rng.normal(0.0, self.sigma, self.parent.shape),
                       self.lower, self.upper)

    def _tell(self, x: FloatArray, y: float) -> None:
        if y <= self.y_parent:          # ties replace the parent: drift along plateaus
            self.parent = x
        if y < self.y_parent:
            self.y_parent = y
            self.sigma *= self.UP
        else:
            # a tie is no success: on the failure plateau (every cost 500) counting ties would
            # grow sigma by e^(1/3) per trial without bound
            self.sigma = max(self.sigma * self.DOWN, self.settings.sigma_min)
        self.sigma = min(self.sigma, 1e3)


def _cmaes(x0: FloatArray, settings: SRSSettings, rng: np.random.Generator,
           bounds: tuple[FloatArray, FloatArray]) -> CMAES:
    return CMAES(x0, settings, rng, bounds)


def _sep_cmaes(x0: FloatArray, settings: SRSSettings, rng: np.random.Generator,
               bounds: tuple[FloatArray, FloatArray]) -> CMAES:
    return CMAES(x0, settings, rng, bounds, diagonal=True)


def _one_plus_one(x0: FloatArray, settings: SRSSettings, rng: np.random.Generator,
                  bounds: tuple[FloatArray, FloatArray]) -> OnePlusOneES:
    return OnePlusOneES(x0, settings, rng, bounds)


FACTORIES = {"cmaes": _cmaes, "sep-cmaes": _sep_cmaes, "one-plus-one": _one_plus_one}
NAMES = tuple(FACTORIES)
