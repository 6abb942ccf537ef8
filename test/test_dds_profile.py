"""The Fast DDS profile of the graph's processes (nodes/dds_profile.py, config/fastdds.xml): which
file a process gets, that the adapter's holds the same participant profile, and that a node
process runs with it - a SIGKILLed node leaves another process's node list after the profile's
lease, not Fast DDS's 20 s."""

from __future__ import annotations

import signal
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from test.support.graph import node_cmd
from test.support.procs import Processes
from weightlift_ros.model import config
from weightlift_ros.nodes.dds_profile import (
    ADAPTER_PROFILE,
    FAST_DDS_LEASE,
    GRAPH_PROFILE,
    PROFILES_ENV,
    PROFILES_NS,
    in_use,
    participant_lease,
    use_profile,
)
from weightlift_ros.nodes.presence import JOINED_BEFORE, STARTUP_LOOK, STARTUP_LOOKS, StartupLooks


def participant(name: str) -> bytes:
    root = ET.parse(config.resolve(name)).getroot()
    (p,) = root.findall(f"{PROFILES_NS}participant")
    p.tail = None                               # the layout after it is no part of it
    return ET.tostring(p)


def lease_s(name: str) -> float:
    return participant_lease({PROFILES_ENV: str(config.resolve(name))})


def test_the_participant_lease_is_the_profiles_or_fast_ddss(tmp_path: Path) -> None:
    assert lease_s(GRAPH_PROFILE) == lease_s(ADAPTER_PROFILE) == 5.0
    assert participant_lease({}) == FAST_DDS_LEASE == 20.0
    assert participant_lease({PROFILES_ENV: str(config.resolve(GRAPH_PROFILE)),
                              "RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}) == FAST_DDS_LEASE
    bad = tmp_path / "bad.xml"
    bad.write_text("<profiles")
    assert participant_lease({PROFILES_ENV: str(bad)}) == FAST_DDS_LEASE
    assert participant_lease({PROFILES_ENV: str(tmp_path / "missing.xml")}) == FAST_DDS_LEASE
    # a lease in a participant profile that is not the default one is not what a node gets
    other = tmp_path / "other.xml"
    other.write_text(config.resolve(GRAPH_PROFILE).read_text().replace(
        'is_default_profile="true"', 'is_default_profile="false"'))
    assert participant_lease({PROFILES_ENV: str(other)}) == FAST_DDS_LEASE


def test_a_startup_look_refuses_a_lasting_or_live_driver_not_a_killed_one() -> None:
    """The driver's startup looks (nodes/presence.py ``StartupLooks``), every STARTUP_LOOK s:
    a driver counted alive is refused at once; one in the node list but not in the count (this
    driver's own writer out of the count) once it outlasts the lease; a killed one, which leaves
    the node list within the lease, never; nor a joint state publisher that is no driver; nor a
    driver that came after this one."""
    lease = lease_s(GRAPH_PROFILE)
    lasting = lease + 2 * STARTUP_LOOK

    def looks(seen: list[tuple[int, int]], publisher: bool = False) -> int | None:
        """The look (0-based; look i at (i + 1) STARTUP_LOOK s after the start) that refuses,
        or None, from each look's (nodes with the driver's name, live writers counted);
        ``publisher``: a second joint state publisher throughout."""
        rule = StartupLooks(0.0, lasting)
        for i, (named, alive) in enumerate(seen):
            if rule.another((i + 1) * STARTUP_LOOK, named > 1 or publisher, named, alive):
                return i
        return None

    n = STARTUP_LOOKS
    assert looks([(2, 2)] + [(2, 1)] * (n - 1)) == 0
    # alive but out of the count: refused on the first look past the lease and two looks
    first = next(i for i in range(n) if i * STARTUP_LOOK > lasting)
    assert looks([(2, 1)] * n) == first == 5
    # killed just before this one started: in the list for the lease, counted by nobody
    gone = int(lease // STARTUP_LOOK) + 1
    assert looks([(2, 1)] * gone + [(1, 1)] * (n - gone)) is None
    assert looks([(2, 0)] * gone + [(1, 0)] * (n - gone)) is None
    # a clash the node list lost for one look starts its time again
    assert looks([(2, 1)] * 2 + [(1, 1)] + [(2, 1)] * (n - 3)) == 3 + first
    assert looks([(1, 1)] * n) is None and looks([(1, 2)] * n) is None
    # a test's or a played bag's /joint_states beside this driver: refused only beside another
    # live driver (a second live /robot_description writer), not for lasting
    assert looks([(1, 1)] * n, publisher=True) is None
    assert looks([(1, 1)] * 2 + [(1, 2)] * (n - 2), publisher=True) == 2
    # another driver first seen later than JOINED_BEFORE came after this one: this one goes on,
    # live or lasting; one seen by then was there first (discovery took a look or two)
    late = int(JOINED_BEFORE // STARTUP_LOOK)
    assert looks([(1, 1)] * late + [(2, 2)] * (n - late)) is None
    assert looks([(1, 1)] * late + [(2, 1)] * (n - late)) is None
    assert looks([(1, 1)] * (late - 1) + [(2, 2)] * (n - late + 1)) == late - 1
    assert looks([(1, 1)] * (late - 1) + [(2, 1)] * (n - late + 1)) == late - 1 + first


def test_every_process_gets_the_graph_profile_and_the_adapter_its_own() -> None:
    env: dict[str, str] = {}
    assert use_profile(env=env) == str(config.resolve(GRAPH_PROFILE)) == env[PROFILES_ENV]
    # inherited from a parent of the graph: the adapter's replaces it, a node keeps it
    assert use_profile(env=env) == str(config.resolve(GRAPH_PROFILE))
    assert use_profile(ADAPTER_PROFILE, env=env) == str(config.resolve(ADAPTER_PROFILE))
    assert in_use(ADAPTER_PROFILE, env) and not in_use(GRAPH_PROFILE, env)
    assert not in_use(ADAPTER_PROFILE, {**env, "RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"})


def test_a_users_profile_and_another_middleware_are_left_alone() -> None:
    env = {PROFILES_ENV: "/etc/mine.xml"}
    assert use_profile(ADAPTER_PROFILE, env=env) == "/etc/mine.xml" == env[PROFILES_ENV]
    # the adapter then serves its samples through the wait set (nodes/driver_adapter.py)
    assert not in_use(ADAPTER_PROFILE, env)
    env = {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}
    assert use_profile(env=env) is None and PROFILES_ENV not in env
    env = {"RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}
    assert use_profile(env=env) == str(config.resolve(GRAPH_PROFILE))


def test_the_adapters_file_holds_the_graphs_participant_profile() -> None:
    assert participant(ADAPTER_PROFILE) == participant(GRAPH_PROFILE)


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_a_killed_node_leaves_the_node_list_after_the_profiles_lease(
        processes: Processes, ros_env: dict[str, str]) -> None:
    import rclpy
    from rclpy.context import Context

    lease = lease_s(GRAPH_PROFILE)
    assert lease < 20.0                         # Fast DDS's default, which this test tells apart
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    try:
        node = rclpy.create_node("watcher", context=ctx)

        def seen() -> bool:
            return ("motor_program", "/") in node.get_node_names_and_namespaces()

        ctrl = processes.start("controller", node_cmd("weightlift_ros.nodes.controller"))
        deadline = time.monotonic() + 60
        while not seen():
            assert ctrl.poll() is None and time.monotonic() < deadline, processes.log("controller")
            time.sleep(0.05)
        ctrl.send_signal(signal.SIGKILL)        # no goodbye on the wire: only the lease ends it
        ctrl.wait(10)
        killed = time.monotonic()
        while seen() and time.monotonic() - killed < 20.0:
            time.sleep(0.05)
        gone_after = time.monotonic() - killed
        # the lease, with room for a loaded machine; the default 20 s lease would fail this
        assert gone_after < lease + 5.0, gone_after
    finally:
        rclpy.try_shutdown(context=ctx)
