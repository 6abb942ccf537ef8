"""The payload schedule (paper §3.2, SPEC §4): its parameters and their ranges, read from the
schedule files, and the two phases per payload."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from weightlift_ros.model.config import deep_update, flatten, load_parameters
from weightlift_ros.model.errors import ConfigError
from weightlift_ros.model.units import PAYLOAD_RANGE
from weightlift_ros.search.optimizer import OPTIMIZERS
from weightlift_ros.search.srs import SRSSettings

TIMING = "timing"
PD = "pd"


# The paper's schedule (SPEC §4) is config/learning.yaml; every other schedule file overrides what
# differs from it (config/learning_short.yaml). Node section the files are read for:
PAPER_SCHEDULE = "learning.yaml"
NODE = "learner"

# The schedule's parameters as the learner node declares them: dotted name -> (type, lowest,
# highest, meaning). Their values live in the schedule files only.
SCHEDULE_PARAMETERS: dict[str, tuple[type, float, float, str]] = {
    "schedule.payload_start": (float, *PAYLOAD_RANGE, "first payload, kg"),
    "schedule.payload_step": (float, 1e-3, 100.0, "payload added after each payload's phases, kg"),
    "schedule.max_payload": (float, *PAYLOAD_RANGE, "the schedule's cap, kg"),
    "schedule.timing_trials": (int, 1, 1_000_000, "evaluations per timing phase (initial point included)"),
    "schedule.pd_trials": (int, 1, 1_000_000, "evaluations per PD phase (initial point included)"),
    "srs.alpha": (float, 0.0, 1.0, "SRS step toward the best / test point"),
    "srs.beta": (float, 0.0, 1.0, "SRS probability of stepping toward the test point"),
    "srs.timing.sigma": (float, 0.0, 1e3, "timing phase initial search size sigma, s"),
    "srs.timing.sigma_min": (float, 0.0, 1e3, "timing phase minimum sigma, s"),
    "srs.timing.gamma": (float, 0.0, 1.0, "timing phase sigma decay"),
    "srs.pd.sigma": (float, 0.0, 1e3, "PD phase initial search size sigma (rad, gain)"),
    "srs.pd.sigma_min": (float, 0.0, 1e3, "PD phase minimum sigma"),
    "srs.pd.gamma": (float, 0.0, 1.0, "PD phase sigma decay"),
}


def schedule_file_parameters(path: str = PAPER_SCHEDULE) -> dict[str, Any]:
    """The learner's parameters of a schedule file over the paper's (nested maps)."""
    p = load_parameters(PAPER_SCHEDULE, NODE)
    if path != PAPER_SCHEDULE:
        deep_update(p, load_parameters(path, NODE))
    return p


@dataclass(frozen=True)
class PhaseSettings:
    trials: int                 # evaluations in the phase, the initial point's included
    srs: SRSSettings


@dataclass(frozen=True)
class ShapingSchedule:
    payload_start: float
    payload_step: float
    max_payload: float
    timing: PhaseSettings
    pd: PhaseSettings
    optimizer: str

    @property
    def trials_per_payload(self) -> int:
        return self.timing.trials + self.pd.trials

    @classmethod
    def from_params(cls, p: dict[str, Any]) -> ShapingSchedule:
        """From a node's nested parameters (``schedule.*``, ``srs.*``, ``optimizer``); every value
        must be there and is range-checked."""
        flat = flatten({k: p[k] for k in ("schedule", "srs") if k in p})
        v: dict[str, Any] = {}
        for name, (kind, lo, hi, _) in SCHEDULE_PARAMETERS.items():
            if name not in flat:
                raise ConfigError(f"{name}: missing")
            x = flat[name]
            want_int = kind is int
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

        if "optimizer" not in p:
            raise ConfigError("optimizer: missing")
        opt = p["optimizer"]
        if opt not in OPTIMIZERS:
            raise ConfigError(f"optimizer: expected one of {sorted(OPTIMIZERS)}, got {opt!r}")
        return cls(payload_start=v["schedule.payload_start"], payload_step=v["schedule.payload_step"],
                   max_payload=v["schedule.max_payload"], timing=phase(TIMING), pd=phase(PD),
                   optimizer=opt)

    @classmethod
    def load(cls, path: str = PAPER_SCHEDULE) -> ShapingSchedule:
        """A schedule file, over the paper's (:func:`schedule_file_parameters`)."""
        try:
            return cls.from_params(schedule_file_parameters(path))
        except ConfigError as e:
            raise ConfigError(f"{path}: {e}") from None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)
