"""The driver's statuses as plain values (docs/interfaces.md, "/diagnostics"): a name of
``contract.DRIVER_STATUSES``, a level, a message and key/values. ``nodes/diagnostics.py`` makes
DiagnosticStatus messages of them; the simulator's core and the driver adapter build their event
statuses here, so that the two drivers' events read the same."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from weightlift_ros.rosio import contract

# diagnostic_msgs/DiagnosticStatus levels (the byte values of OK, WARN, ERROR)
OK, WARN, ERROR = 0, 1, 2


@dataclass(frozen=True)
class Status:
    name: str               # one of contract.DRIVER_STATUSES
    level: int              # OK, WARN or ERROR
    message: str
    values: dict[str, Any]  # strings in the message: nodes/diagnostics.py's text()


def protective_stop_event(event: str, stamp_ns: int, stops: int) -> Status:
    """The status sent at once when a stop latches: the event for a judge (contract.event_values)
    and the count of stops so far."""
    return Status(contract.PROTECTIVE_STOP_STATUS, ERROR, f"protective stop: {event}",
                  {**contract.event_values(event, stamp_ns), "protective_stops": stops})


def reset_event(t0_ns: int, resets: int, **more: Any) -> Status:
    """The status sent at once after a reset: the stamp of sample 0 and the count of resets."""
    return Status(contract.RESET_STATUS, OK, "reset", {"t0_ns": t0_ns, "resets": resets, **more})


def watchdog_event(timeout_ns: int, trips: int, stamp_ns: int) -> Status:
    return Status(contract.WATCHDOG_STATUS, WARN,
                  f"watchdog: no command for {timeout_ns * 1e-9:g} s, torque zeroed",
                  {"watchdog_trips": trips, "stamp_ns": stamp_ns})
