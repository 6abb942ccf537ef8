"""Where ``weightlift graph`` runs: its nodes' environment (ROS traffic on this machine only) and
its ROS domain - ``$ROS_DOMAIN_ID`` if set, refused if a node of the graph already runs there in
the namespace, else the first domain from one derived from the process id on where no node at all
is seen (docs/running.md)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Mapping, Sequence

from weightlift_ros.app.args import fail
from weightlift_ros.rosio import contract

PROBE_MODULE = "weightlift_ros.nodes.presence"
PROBE_DOMAINS = 5   # domains looked at together when picking one
PROBE_WAIT = contract.DISCOVERY_WINDOW    # s of discovery a look, longer while the list grows
# FastDDS maps domain d to UDP ports 7400 + 250 d + ...: 232 is the highest that fits
DOMAIN_RANGE = (0, 232)
# the ROS names of the graph's nodes: one of them in a domain and namespace means another graph
NODE_NAMES = tuple(contract.EXECUTABLES[exe] for exe in ("simulator", "controller", "learner"))


def ros_env(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """The nodes' environment; ``ROS_DOMAIN_ID`` as given (empty: not yet chosen)."""
    env = dict(os.environ if base is None else base)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("ROS_DOMAIN_ID", "")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def seen_nodes(env: Mapping[str, str], domains: Sequence[int]) -> dict[int, list[tuple[str, str]]]:
    """(namespace, name) of the nodes seen in each domain, by the presence probe (a process of
    the node layer: this one has no rclpy)."""
    r = subprocess.run([sys.executable, "-m", PROBE_MODULE, *map(str, domains),
                        "--wait", str(PROBE_WAIT)], env=dict(env), capture_output=True,
                       text=True, timeout=60)
    if r.returncode != 0:
        fail(f"could not look at ROS domains {list(domains)}: {r.stderr.strip()[-300:]}")
    return {int(d): [(s, n) for s, n in v] for d, v in json.loads(r.stdout).items()}


def domain_for(env: Mapping[str, str], ns: str) -> int:
    """The domain to run in: ``ROS_DOMAIN_ID`` if given and no node of the graph runs there in
    ``ns``; else the first of ``10 + pid % 90`` on where no node at all is seen."""
    given = env.get("ROS_DOMAIN_ID", "")
    if given:
        try:
            d = int(given)
        except ValueError:
            fail(f"ROS_DOMAIN_ID: {given!r} is not an integer in [{DOMAIN_RANGE[0]}, "
                 f"{DOMAIN_RANGE[1]}]")
        if not DOMAIN_RANGE[0] <= d <= DOMAIN_RANGE[1]:
            fail(f"ROS_DOMAIN_ID: {d} is outside [{DOMAIN_RANGE[0]}, {DOMAIN_RANGE[1]}]")
        ours = [f"{s.rstrip('/')}/{n}" for s, n in seen_nodes(env, [d])[d]
                if s == ns and n in NODE_NAMES]
        if ours:
            fail(f"ROS_DOMAIN_ID={d}, namespace {ns} already has {', '.join(ours)} (another "
                 f"graph): pick another domain (ROS_DOMAIN_ID=N, or unset it to pick a free one) "
                 f"or another --namespace")
        return d
    start = 10 + os.getpid() % 90
    for first in range(start, DOMAIN_RANGE[1] - PROBE_DOMAINS, PROBE_DOMAINS):
        seen = seen_nodes(env, range(first, first + PROBE_DOMAINS))
        free = [d for d in sorted(seen) if not seen[d]]
        if free:
            return free[0]
    fail(f"no free ROS domain in [{start}, {DOMAIN_RANGE[1]}]: set ROS_DOMAIN_ID and --namespace")
