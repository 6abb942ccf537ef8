"""config/diagnostic_aggregator.yaml groups exactly the driver's stable status names
(rosio/contract.py), so the sample analyzer and the driver cannot drift apart."""

from __future__ import annotations

from weightlift_ros.model.config import load_parameters
from weightlift_ros.rosio import contract


def test_the_sample_analyzer_expects_every_driver_status_under_one_prefix() -> None:
    p = load_parameters("diagnostic_aggregator.yaml", "analyzers")
    arm = p[contract.DRIVER_NODE]
    assert arm["type"] == "diagnostic_aggregator/GenericAnalyzer"
    assert arm["startswith"] == [contract.DIAGNOSTICS_PREFIX]
    assert arm["remove_prefix"] == [contract.DIAGNOSTICS_PREFIX]
    assert arm["expected"] == list(contract.DRIVER_STATUSES)
    assert all(n.startswith(contract.DIAGNOSTICS_PREFIX) for n in contract.DRIVER_STATUSES)
    assert len(set(contract.DRIVER_STATUSES)) == 4
