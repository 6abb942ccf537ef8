"""The Fast DDS profile of the graph's processes (nodes/dds_profile.py, config/fastdds.xml): which
file a process gets, that the adapter's holds the same participant profile, and that a node
process runs with it - a SIGKILLed node leaves another process's node list after the profile's
lease, not Fast DDS's 20 s."""

from __future__ import annotations

import signal
import time
import xml.etree.ElementTree as ET

import pytest

from test.support.graph import node_cmd
from test.support.procs import Processes
from weightlift_ros.model import config
from weightlift_ros.nodes.dds_profile import (
    ADAPTER_PROFILE,
    GRAPH_PROFILE,
    PROFILES_ENV,
    use_profile,
)

NS = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"


def participant(name: str) -> bytes:
    root = ET.parse(config.resolve(name)).getroot()
    (p,) = root.findall(f"{NS}participant")
    p.tail = None                               # the layout after it is no part of it
    return ET.tostring(p)


def lease_s(name: str) -> float:
    root = ET.parse(config.resolve(name)).getroot()
    lease = root.find(f"{NS}participant/{NS}rtps/{NS}builtin/{NS}discovery_config/"
                      f"{NS}leaseDuration")
    assert lease is not None
    return float(lease.findtext(f"{NS}sec", "0")) + 1e-9 * float(lease.findtext(f"{NS}nanosec", "0"))


def test_every_process_gets_the_graph_profile_and_the_adapter_its_own() -> None:
    env: dict[str, str] = {}
    assert use_profile(env=env) == str(config.resolve(GRAPH_PROFILE)) == env[PROFILES_ENV]
    # inherited from a parent of the graph: the adapter's replaces it, a node keeps it
    assert use_profile(env=env) == str(config.resolve(GRAPH_PROFILE))
    assert use_profile(ADAPTER_PROFILE, env=env) == str(config.resolve(ADAPTER_PROFILE))


def test_a_users_profile_and_another_middleware_are_left_alone() -> None:
    env = {PROFILES_ENV: "/etc/mine.xml"}
    assert use_profile(ADAPTER_PROFILE, env=env) == "/etc/mine.xml" == env[PROFILES_ENV]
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
