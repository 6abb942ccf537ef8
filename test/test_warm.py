"""The set-up's compile step (weightlift_ros/warm.py): its parts by name, an unknown one refused
in one line that lists them."""

from __future__ import annotations

import pytest

from weightlift_ros import warm


def test_an_unknown_part_is_refused_naming_the_parts(capsys: pytest.CaptureFixture[str]) -> None:
    assert warm.main(["graph", "kernel"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'kernel'" in err and "graph, homing, envs" in err


def test_the_makefile_compiles_every_part() -> None:
    from test.support.procs import REPO

    text = (REPO / "Makefile").read_text()
    assert all(f"-m weightlift_ros.warm {part}" in text for part in warm.PARTS)
