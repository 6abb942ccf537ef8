"""The search layer's exceptions."""

from __future__ import annotations


class RecordError(ValueError):
    """A stored trial record does not parse; the message names the field."""
