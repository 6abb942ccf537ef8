"""Event codes shared by the compiled step and every reader of its events, and their names."""

from __future__ import annotations

# Event codes shared by the compiled step and every reader of its events.
EVENT_NONE = 0
EVENT_JOINT_LIMIT = 1
EVENT_SELF_CONTACT = 2
EVENT_FIRST_OBSTACLE = 3


def event_name(code: int, obstacle_names: tuple[str, ...]) -> str:
    if code == EVENT_JOINT_LIMIT:
        return "joint_limit"
    if code == EVENT_SELF_CONTACT:
        return "contact:self"
    if code >= EVENT_FIRST_OBSTACLE:
        return f"contact:{obstacle_names[code - EVENT_FIRST_OBSTACLE]}"
    raise ValueError(f"event code {code} names no event")
