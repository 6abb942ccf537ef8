"""The Fast DDS profile file of a process of the graph, set before its first participant is made
(Fast DDS reads ``$FASTRTPS_DEFAULT_PROFILES_FILE`` then): ``config/fastdds.xml`` for every
process - participants announced every 250 ms and dropped 5 s after the last announcement, so
that a process joining a running graph sees its nodes within a second - and
``config/fastdds_adapter.xml`` for driver_adapter, which adds its writers' 10 ms heartbeat.

A profile file the user gave is kept, and nothing is set on another middleware: the
announcement and lease are then the middleware's own (discovery may take seconds longer). The
graph's own file, inherited from a parent process, is no user's choice: the adapter's replaces
it (it holds the same participant profile)."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping, MutableMapping

from weightlift_ros.model import config

PROFILES_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
GRAPH_PROFILE = "fastdds.xml"
ADAPTER_PROFILE = "fastdds_adapter.xml"
FAST_DDS = ("", "rmw_fastrtps_cpp")    # RMW_IMPLEMENTATION values that mean Fast DDS (unset: default)
FAST_DDS_LEASE = 20.0                   # s: Fast DDS's participant lease when a profile sets none
PROFILES_NS = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"   # the XML tags' namespace


def use_profile(name: str = GRAPH_PROFILE,
                env: MutableMapping[str, str] | None = None) -> str | None:
    """Set ``name`` (a file in config/) as the process's Fast DDS profile file in ``env``
    (default: this process's environment), unless another file is given or the middleware is not
    Fast DDS; returns the file in use (None: the middleware's defaults)."""
    env = os.environ if env is None else env
    if env.get("RMW_IMPLEMENTATION", "") not in FAST_DDS:
        return None
    if env.get(PROFILES_ENV, "") in ("", str(config.resolve(GRAPH_PROFILE))):
        env[PROFILES_ENV] = str(config.resolve(name))
    return env[PROFILES_ENV]


def in_use(name: str, env: Mapping[str, str] | None = None) -> bool:
    """Whether ``name`` (a file in config/) is the Fast DDS profile file in ``env`` (default:
    this process's environment)."""
    env = os.environ if env is None else env
    return (env.get("RMW_IMPLEMENTATION", "") in FAST_DDS
            and env.get(PROFILES_ENV, "") == str(config.resolve(name)))


def participant_lease(env: Mapping[str, str] | None = None) -> float:
    """The participant lease (s) of the profile in use in ``env`` (default: this process's
    environment): how long a killed process's nodes stay in another's node list. Fast DDS's
    default (20 s) when no file is given, when the file sets no lease in its default participant
    profile, or when the middleware is another (whose lease is not known here)."""
    env = os.environ if env is None else env
    path = env.get(PROFILES_ENV, "")
    if env.get("RMW_IMPLEMENTATION", "") not in FAST_DDS or not path:
        return FAST_DDS_LEASE
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError):
        return FAST_DDS_LEASE       # Fast DDS itself refuses such a file at its first participant
    for p in root.iter(f"{PROFILES_NS}participant"):
        if p.get("is_default_profile") != "true":
            continue
        ns = PROFILES_NS
        lease = p.find(f"{ns}rtps/{ns}builtin/{ns}discovery_config/{ns}leaseDuration")
        if lease is not None:
            return (float(lease.findtext(f"{ns}sec", "0"))
                    + 1e-9 * float(lease.findtext(f"{ns}nanosec", "0")))
    return FAST_DDS_LEASE
