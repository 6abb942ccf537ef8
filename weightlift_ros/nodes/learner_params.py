"""The learner's parameters: their ranges and meanings, which ones it reads again while it runs
(and when a new value takes effect), and their declaration."""

from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from weightlift_ros.model.errors import ConfigError
from weightlift_ros.model.units import NOISE_STD_RANGE, SEED_RANGE
from weightlift_ros.nodes import descriptors
from weightlift_ros.nodes.defaults import NODE_DEFAULTS, Defaults
from weightlift_ros.rosio import contract
from weightlift_ros.search.schedule import PAPER_SCHEDULE, SCHEDULE_PARAMETERS

# name: (type, lowest, highest, meaning); strings and flags: name: meaning. The values
# are config/nodes.yaml's and, for the schedule and the seed, config/learning.yaml's.
NUMBERS: dict[str, tuple[type, float, float, str]] = {
    **SCHEDULE_PARAMETERS,
    "noise_q_std": (float, *NOISE_STD_RANGE, "sensor noise std on measured q, rad (sent to the driver)"),
    "noise_qd_std": (float, *NOISE_STD_RANGE,
                     "sensor noise std on measured qd, rad/s (sent to the driver)"),
    "service_timeout": (float, 0.1, 600.0, "s to wait for one service answer"),
    "startup_timeout": (float, 0.1, 3600.0, "s to wait for the driver and controller services"),
    "trial_timeout": (float, 0.1, 3600.0, "wall-clock s a trial may take before it is retried"),
    "vanished_wait": (float, 0.0, 3600.0, "s to wait for a vanished driver or controller to come "
                      "back (its trial is then run again); 0: the run stops at once (exit code 3)"),
    "settle_time": (float, 0.0, 5.0, "s of quiet (lockstep) or s (realtime) to record after stop"),
    "seed": (int, *SEED_RANGE, "seed of the search"),
    "run": (int, 0, 999, "run index: output_dir/run_NNN"),
    "noise_seed": (int, *SEED_RANGE, "trial k's driver noise seed is noise_seed + k"),
    "trial_retries": (int, 0, 100, "retries of a trial that timed out or lost its services"),
    "max_trials": (int, 0, 10**9, "stop after this many trials in this process (0: no limit)"),
}
TEXTS = {
    "optimizer": "the optimizer of both phases",
    "output_dir": "output folder (run_NNN/ below it); reused to resume",
    "arm_file": "arm/task parameter file of the judge and the imitation trial",
    "imitation": "where the imitation trial runs: graph (a trial over the driver) or in_process "
                 "(on the core model)",
    "arena_file": "arena parameter file of the imitation trial",
}
FLAGS = {
    "verbose": "log every trial",
    "retry_lost_samples": "lockstep: run a trial again if the transport lost samples",
}


# The parameters the learner reads again while it runs, and when a new value takes effect. Every
# other one is read once, at start (the schedule, the seeds, the output folder, ...): declared
# read-only, so `ros2 param set` refuses it with a reason instead of answering "successful" and
# changing nothing.
LIVE = {
    "trial_timeout": "at the next trial",
    "trial_retries": "at the next trial",
    "settle_time": "at the next trial's stop",
    "retry_lost_samples": "at the next trial",
    "verbose": "at the next trial",
    "vanished_wait": "the next time a driver or controller vanishes",
    "startup_timeout": "the next time the learner waits for the graph (after a vanished node)",
}
STARTUP_ONLY = "read once at start (read-only: restart the learner to change it)"


def described(name: str, text: str) -> tuple[str, bool]:
    """A learner parameter's description, saying when a new value takes effect, and whether it is
    read-only."""
    if name in LIVE:
        return f"{text}; a new value takes effect {LIVE[name]}", False
    return f"{text}; {STARTUP_ONLY}", True


def record_topics(value: Any) -> tuple[str, ...]:
    """``record``: true (every recorded topic), false (no bags) or a list of topic names."""
    if isinstance(value, bool):
        return contract.RECORDED if value else ()
    if isinstance(value, (list, tuple)) and all(isinstance(t, str) for t in value):
        bad = [t for t in value if t not in contract.RECORDED]
        if bad:
            raise ConfigError(f"record: unknown topic(s) {bad}; allowed: true, false or a list "
                              f"from {list(contract.RECORDED)}")
        return tuple(t for t in contract.RECORDED if t in value)
    raise ConfigError(f"record: expected true, false or a list of topics from "
                      f"{list(contract.RECORDED)}, got {value!r}")


def declare(node: Node) -> None:
    """Every learner parameter, with the value of config/nodes.yaml (and config/learning.yaml)."""
    d = Defaults(contract.LEARNER_NODE, (NODE_DEFAULTS, PAPER_SCHEDULE))
    for name, (kind, lo, hi, text) in NUMBERS.items():
        desc, ro = described(name, text)
        if kind is int:
            node.declare_parameter(name, int(d[name]),
                                   descriptors.int_descriptor(desc, int(lo), int(hi), ro))
        else:
            node.declare_parameter(name, float(d[name]),
                                   descriptors.float_descriptor(desc, lo, hi, ro))
    for name, text in TEXTS.items():
        desc, ro = described(name, text)
        node.declare_parameter(name, str(d[name]), descriptors.string_descriptor(desc, ro))
    for name, text in FLAGS.items():
        desc, ro = described(name, text)
        node.declare_parameter(name, bool(d[name]), descriptors.bool_descriptor(desc, ro))
    desc, ro = described("record", "true, false or a list of topics to record")
    node.declare_parameter("record", d["record"], ParameterDescriptor(
        dynamic_typing=True, description=desc, read_only=ro))
