"""Parameter descriptors with ranges, and set-parameter results, for the nodes' declared parameters."""

from __future__ import annotations

from collections.abc import Sequence

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)


# --- parameter descriptors ------------------------------------------------------------------
def float_descriptor(description: str, lo: float | None = None, hi: float | None = None,
                     read_only: bool = False) -> ParameterDescriptor:
    """A double parameter; with a range, rclpy itself rejects a value outside [lo, hi] with a
    reason that names the parameter and both bounds."""
    d = ParameterDescriptor(type=ParameterType.PARAMETER_DOUBLE, description=description,
                            read_only=read_only)
    if lo is not None and hi is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                     step=0.0)]
    return d


def int_descriptor(description: str, lo: int | None = None, hi: int | None = None,
                   read_only: bool = False) -> ParameterDescriptor:
    d = ParameterDescriptor(type=ParameterType.PARAMETER_INTEGER, description=description,
                            read_only=read_only)
    if lo is not None and hi is not None:
        d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    return d


def string_descriptor(description: str, read_only: bool = False,
                      choices: Sequence[str] | None = None) -> ParameterDescriptor:
    text = description if not choices else f"{description} (one of {', '.join(choices)})"
    return ParameterDescriptor(type=ParameterType.PARAMETER_STRING, description=text,
                               read_only=read_only)


def bool_descriptor(description: str, read_only: bool = False) -> ParameterDescriptor:
    return ParameterDescriptor(type=ParameterType.PARAMETER_BOOL, description=description,
                               read_only=read_only)


def float_array_descriptor(description: str, read_only: bool = False) -> ParameterDescriptor:
    """rclpy checks no range on arrays: the node's on-set callback does (say the range in
    ``description``)."""
    return ParameterDescriptor(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                               description=description, read_only=read_only)


def rejected(reason: str) -> SetParametersResult:
    return SetParametersResult(successful=False, reason=reason)


def accepted() -> SetParametersResult:
    return SetParametersResult(successful=True, reason="")
