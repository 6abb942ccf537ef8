"""The model layer's exception."""

from __future__ import annotations


class ConfigError(ValueError):
    """A configuration value is missing or out of range; the message names the field."""
