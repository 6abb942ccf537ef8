"""The ROS I/O layer's exceptions."""

from __future__ import annotations


class BagError(ValueError):
    """A bag is missing, incomplete or corrupt; the message names the file."""


class CdrError(ValueError):
    """A serialized message that is not what its type says (truncated, wrong encoding)."""


class ContractError(RuntimeError):
    """A node's answer or a bag's custom data does not follow the contract (docs/interfaces.md)."""
