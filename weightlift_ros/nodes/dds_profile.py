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
from collections.abc import MutableMapping

from weightlift_ros.model import config

PROFILES_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
GRAPH_PROFILE = "fastdds.xml"
ADAPTER_PROFILE = "fastdds_adapter.xml"
FAST_DDS = ("", "rmw_fastrtps_cpp")    # RMW_IMPLEMENTATION values that mean Fast DDS (unset: default)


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
