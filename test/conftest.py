"""Shared test fixtures. ROS traffic stays on loopback: every process a test starts gets
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a ROS_DOMAIN_ID that no other running test holds.
What the fixtures stand on is in ``test/support/``; test modules import from there, not from here."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from test.support.procs import Processes, allocate_domain, ros_environment
from weightlift_ros.nodes.dds_profile import use_profile

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("PYTHONUNBUFFERED", "1")
# The tests' own participants stand in for processes of the graph: the graph's Fast DDS profile
use_profile()

# The marker a test needs when it uses a fixture (directly or through another fixture): `ros` for
# one that joins a ROS domain or starts ROS processes, `slow` for a colcon build or a Ray cluster,
# so that `make test-fast` (-m "not ros and not slow") never starts one.
MARKER_OF_FIXTURE = {"ros_domain": "ros", "ros_env": "ros", "processes": "ros", "module_graph": "ros",
                     "install": "slow", "local_ray": "slow"}


def missing_markers(item: pytest.Item) -> dict[str, list[str]]:
    """The markers ``item`` lacks, each with the fixtures that need it."""
    fixtures = getattr(item, "fixturenames", ())
    out: dict[str, list[str]] = {}
    for fixture in fixtures:
        marker = MARKER_OF_FIXTURE.get(fixture)
        if marker is not None and item.get_closest_marker(marker) is None:
            out.setdefault(marker, []).append(fixture)
    return out


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    # Slow tests (graphs, pools, builds: up to a minute or two each) first, the rest in file
    # order after them: the two xdist workers of `make test` then end together instead of one
    # finishing a late graph test alone.
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    # before any fixture is set up: an unmarked test fails without starting anything
    missing = missing_markers(item)
    if missing:
        pytest.fail(f"{item.nodeid} uses " + "; ".join(
            f"{', '.join(fixtures)} but is not marked `{marker}` (@pytest.mark.{marker})"
            for marker, fixtures in sorted(missing.items())), pytrace=False)


@pytest.fixture
def ros_domain() -> Iterator[int]:
    """A fresh ROS_DOMAIN_ID, also set in this process's environment for in-process rclpy."""
    d, f = allocate_domain()
    old = os.environ.get("ROS_DOMAIN_ID")
    os.environ["ROS_DOMAIN_ID"] = str(d)
    try:
        yield d
    finally:
        if old is None:
            os.environ.pop("ROS_DOMAIN_ID", None)
        else:
            os.environ["ROS_DOMAIN_ID"] = old
        f.close()


@pytest.fixture
def ros_env(ros_domain: int) -> dict[str, str]:
    return ros_environment(ros_domain)


@pytest.fixture(scope="module")
def module_graph(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[int, Processes]]:
    """A ROS domain of its own and processes started in it, shared by a module's tests (for a
    node that each test can put back into a known state)."""
    d, f = allocate_domain()
    procs = Processes(ros_environment(d), tmp_path_factory.mktemp("module_graph"))
    try:
        yield d, procs
    finally:
        procs.stop_all()
        f.close()


@pytest.fixture
def processes(ros_env: dict[str, str], tmp_path: Path) -> Iterator[Processes]:
    procs = Processes(ros_env, tmp_path)
    try:
        yield procs
    finally:
        procs.stop_all()
