"""The payload schedule (paper §3.2, SPEC §4): its parameters, their ranges and defaults, and the
two phases per payload."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from weightlift_ros.model.config import flatten, load_parameters
from weightlift_ros.model.errors import ConfigError
from weightlift_ros.model.units import PAYLOAD_RANGE
from weightlift_ros.search.optimizer import OPTIMIZERS
from weightlift_ros.search.srs import SRSSettings

TIMING = "timing"
PD = "pd"


# The schedule's parameters, as the learner node declares them and as config/learning.yaml sets
# them: dotted name -> (default, lowest, highest, meaning). The defaults are the paper's (SPEC §4).
SCHEDULE_PARAMETERS: dict[str, tuple[float | int, float, float, str]] = {
    "schedule.payload_start": (0.0, *PAYLOAD_RANGE, "first payload, kg"),
    "schedule.payload_step": (0.25, 1e-3, 100.0, "payload added after each payload's phases, kg"),
    "schedule.max_payload": (20.0, *PAYLOAD_RANGE, "the schedule's cap, kg"),
    "schedule.timing_trials": (50, 1, 1_000_000, "evaluations per timing phase (initial point included)"),
    "schedule.pd_trials": (200, 1, 1_000_000, "evaluations per PD phase (initial point included)"),
    "srs.alpha": (0.3, 0.0, 1.0, "SRS step toward the best / test point"),
    "srs.beta": (0.0, 0.0, 1.0, "SRS probability of stepping toward the test point"),
    "srs.timing.sigma": (0.10, 0.0, 1e3, "timing phase initial search size sigma, s"),
    "srs.timing.sigma_min": (0.01, 0.0, 1e3, "timing phase minimum sigma, s"),
    "srs.timing.gamma": (0.95, 0.0, 1.0, "timing phase sigma decay"),
    "srs.pd.sigma": (0.05, 0.0, 1e3, "PD phase initial search size sigma (rad, gain)"),
    "srs.pd.sigma_min": (0.01, 0.0, 1e3, "PD phase minimum sigma"),
    "srs.pd.gamma": (0.99, 0.0, 1.0, "PD phase sigma decay"),
}


@dataclass(frozen=True)
class PhaseSettings:
    trials: int                 # evaluations in the phase, the initial point's included
    srs: SRSSettings


@dataclass(frozen=True)
class ShapingSchedule:
    payload_start: float = 0.0
    payload_step: float = 0.25
    max_payload: float = 20.0
    timing: PhaseSettings = field(default_factory=lambda: PhaseSettings(
        50, SRSSettings(sigma=0.10, sigma_min=0.01, gamma=0.95)))
    pd: PhaseSettings = field(default_factory=lambda: PhaseSettings(
        200, SRSSettings(sigma=0.05, sigma_min=0.01, gamma=0.99)))
    optimizer: str = "srs"

    @property
    def trials_per_payload(self) -> int:
        return self.timing.trials + self.pd.trials

    @classmethod
    def from_params(cls, p: dict[str, Any]) -> ShapingSchedule:
        """From a node's nested parameters (``schedule.*``, ``srs.*``, ``optimizer``); every value
        missing takes its default from SCHEDULE_PARAMETERS, every value is range-checked."""
        flat = flatten({k: p[k] for k in ("schedule", "srs") if k in p})
        v: dict[str, Any] = {}
        for name, (default, lo, hi, _) in SCHEDULE_PARAMETERS.items():
            x = flat.get(name, default)
            want_int = isinstance(default, int)
            ok_type = isinstance(x, int) if want_int else isinstance(x, (int, float))
            if isinstance(x, bool) or not ok_type or not math.isfinite(x) or not lo <= x <= hi:
                rng = f"[{int(lo)}, {int(hi)}] (an integer)" if want_int else f"[{lo:g}, {hi:g}]"
                raise ConfigError(f"{name}: {x!r} is outside the allowed range {rng}")
            v[name] = x if want_int else float(x)
        unknown = sorted(set(flat) - set(SCHEDULE_PARAMETERS))
        if unknown:
            raise ConfigError(f"{unknown[0]}: not a schedule parameter "
                              f"(known: {', '.join(SCHEDULE_PARAMETERS)})")

        def phase(name: str) -> PhaseSettings:
            return PhaseSettings(v[f"schedule.{name}_trials"], SRSSettings(
                sigma=v[f"srs.{name}.sigma"], sigma_min=v[f"srs.{name}.sigma_min"],
                gamma=v[f"srs.{name}.gamma"], alpha=v["srs.alpha"], beta=v["srs.beta"]))

        opt = p.get("optimizer", "srs")
        if opt not in OPTIMIZERS:
            raise ConfigError(f"optimizer: expected one of {sorted(OPTIMIZERS)}, got {opt!r}")
        return cls(payload_start=v["schedule.payload_start"], payload_step=v["schedule.payload_step"],
                   max_payload=v["schedule.max_payload"], timing=phase(TIMING), pd=phase(PD),
                   optimizer=opt)

    @classmethod
    def load(cls, path: str = "learning.yaml", node: str = "learner") -> ShapingSchedule:
        return cls.from_params(load_parameters(path, node))

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)
