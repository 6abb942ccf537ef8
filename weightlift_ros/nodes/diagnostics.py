"""The drivers' statuses (:class:`weightlift_ros.driver.status.Status`) as diagnostic_msgs: the
key/values as text, a status as a DiagnosticStatus of the driver's hardware id, a stamped array."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from weightlift_ros.driver.status import Status
from weightlift_ros.nodes.markers import time_msg
from weightlift_ros.rosio import contract


def text(v: Any) -> str:
    """A value as docs/interfaces.md writes it: floats to 6 significant digits (a non-finite one
    as ``nan``), booleans as ``true``/``false``."""
    if isinstance(v, float):
        return f"{v:.6g}" if math.isfinite(v) else "nan"
    if isinstance(v, bool):
        return "true" if v else "false"
    return str(v)


def kv(values: dict[str, Any]) -> list[KeyValue]:
    return [KeyValue(key=k, value=text(v)) for k, v in values.items()]


def message(status: Status) -> DiagnosticStatus:
    # the level as the message type's own constants are (DiagnosticStatus.OK is b"\x00")
    return DiagnosticStatus(level=bytes((status.level,)), name=status.name, message=status.message,
                            hardware_id=contract.DRIVER_NODE, values=kv(status.values))


def array(stamp_ns: int, statuses: Iterable[Status]) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = time_msg(max(stamp_ns, 0))
    msg.status = [message(s) for s in statuses]
    return msg
