"""What the shaping schedule needs of an optimizer (sequential ask/tell, the best point), and the
optimizers a schedule can name: SRS (paper Table 1) and the evolution strategies beside it."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from weightlift_ros.model.units import FloatArray
from weightlift_ros.search import evolution, scaled
from weightlift_ros.search.srs import SimpleRandomSearch, SRSSettings


class Optimizer(Protocol):
    """What the shaping schedule needs of an optimizer: sequential ask/tell and the best point."""

    sigma: float
    x_best: FloatArray | None
    y_best: float

    def ask(self) -> FloatArray: ...

    def tell(self, x: FloatArray, y: float) -> None: ...


def _srs(x0: FloatArray, settings: SRSSettings, rng: np.random.Generator,
         bounds: tuple[FloatArray, FloatArray]) -> Optimizer:
    return SimpleRandomSearch(x0, settings, rng, *bounds)


OptimizerFactory = Callable[[FloatArray, SRSSettings, np.random.Generator,
                             tuple[FloatArray, FloatArray]], Optimizer]
OPTIMIZERS: dict[str, OptimizerFactory] = {"srs": _srs, **evolution.FACTORIES, **scaled.FACTORIES}

