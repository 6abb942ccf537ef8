"""The ROS I/O layer's exceptions (every one :mod:`weightlift_ros.rosio` raises is here)."""

from __future__ import annotations


class BagError(Exception):
    """A bag is missing, incomplete or corrupt; the message names the file. Deliberately not a
    ValueError: callers tell a bad bag apart from bad configuration or arguments."""


class CdrError(ValueError):
    """A serialized message that is not what its type says (truncated, wrong encoding, wrong
    number of values); the message names the type and the field."""


class ContractError(RuntimeError):
    """A node's answer or a bag's custom data does not follow the contract (docs/interfaces.md)."""
