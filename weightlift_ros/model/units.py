"""Units and the allowed ranges of the inputs every layer takes (one place each): the float array
type, the one nanoseconds-to-seconds conversion, and the ranges of payloads, seeds and noise."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from weightlift_ros.jit import njit

FloatArray = NDArray[np.float64]

# The payloads anything accepts, kg: a point mass at the tip of link 3.
PAYLOAD_RANGE = (0.0, 100.0)
# The seeds a user may give; runs and trials add their index to them, which stays below 2**63.
SEED_RANGE = (0, 2**62)
# A seed after a run's or trial's index was added to it (what a driver's noise_seed accepts).
DERIVED_SEED_RANGE = (0, 2**63 - 1)


def outside(name: str, value: object, lo: float, hi: float, unit: str = "") -> str:
    """The one message for a value outside its allowed range: it names the field and the range."""
    u = f" {unit}" if unit else ""
    return f"{name}: {value} is outside the allowed range [{lo:g}, {hi:g}]{u}"


def range_error(name: str, value: object, lo: float, hi: float, unit: str = "") -> str | None:
    """None if ``value`` is a finite number in [lo, hi], else :func:`outside`'s message."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or not lo <= value <= hi:
        return outside(name, repr(value), lo, hi, unit)
    return None


@njit
def seconds(ns: int) -> float:
    """Nanoseconds to seconds. Every clock in the package converts through here, so that the
    in-process trial, the compiled kernel and the ROS graph compute bit-identical times."""
    return ns * 1e-9


# The standard deviations anything accepts (rad for q, rad/s for qd).
NOISE_STD_RANGE = (0.0, 1.0)
# The live view (weightlift view): its WebSocket port (0: any free one) and the joint states it
# sends per second of sample time; the defaults are config/nodes.yaml's (section view).
VIEW_PORT_RANGE = (0, 65535)
VIEW_RATE_RANGE = (1.0, 1000.0)
