"""The ROS contract (docs/interfaces.md) as plain data, one place for each name: the nodes, their
topics with types and the QoS each publisher offers (with the reason), services, the parameters
the learner sets on the driver, the driver's diagnostics names, and the text of every Trigger
answer with its parser.

No rclpy here: the bag writer, the graph runner, the launch file and the tests read it too; the
nodes turn the QoS into rclpy profiles in :mod:`weightlift_ros.nodes.qos`.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from weightlift_ros.rosio.errors import ContractError

# --- nodes --------------------------------------------------------------------------------------
DRIVER_NODE = "arm_simulator"
CONTROLLER_NODE = "motor_program"
LEARNER_NODE = "learner"
REPLAY_NODE = "replay"
# executable (setup.py console script) -> the node it starts
# (both drivers start the one driver node: the rest of the graph finds either under its name;
# driver_adapter is the driver beside a bare arm)
EXECUTABLES = {"simulator": DRIVER_NODE, "mujoco_driver": DRIVER_NODE,
               "controller": CONTROLLER_NODE, "learner": LEARNER_NODE, "replay": REPLAY_NODE,
               "driver_adapter": DRIVER_NODE}

# --- names ----------------------------------------------------------------------------------------
# Every topic and service name below is written as it resolves in the root namespace
# ("/joint_states"): its canonical name, the one the docs, a trial bag and the tests use. A node
# creates each one relative to its namespace (``relative(name)``: "joint_states"), so that
# ``--ros-args -r __ns:=/arm1`` moves the whole graph; ``resolve(name, namespace)`` is the full
# name on the wire ("/arm1/joint_states"). /clock and /diagnostics move too (docs/interfaces.md).
ROOT = "/"
_NAMESPACE = re.compile(r"^(/[A-Za-z][A-Za-z0-9_]*)*$")


def node_name(node: str, name: str) -> str:
    """The canonical name of ``node``'s private topic or service ``name`` (``~/name`` in that
    node)."""
    return f"{ROOT}{node}/{name}"


def relative(name: str) -> str:
    """A canonical name as a node creates it: relative to the node's namespace."""
    if not name.startswith(ROOT):
        raise ContractError(f"{name!r} is not a canonical name (it starts with {ROOT!r})")
    return name[len(ROOT):]


def namespace(text: str) -> str:
    """A namespace as ROS writes it ("arm1", "/arm1/" -> "/arm1"; "" and "/" -> "/"), or a
    one-line ContractError naming the rule."""
    ns = "/" + text.strip("/") if text.strip("/") else ""
    if not _NAMESPACE.match(ns):
        raise ContractError(f"namespace {text!r}: expected names of letters, digits and _ "
                            f"separated by /, each starting with a letter (e.g. arm1 or /lab/arm1)")
    return ns or ROOT


def resolve(name: str, ns: str = ROOT) -> str:
    """The full name of canonical ``name`` in namespace ``ns`` (what ``ros2 topic list`` shows)."""
    ns = namespace(ns)
    return (ns.rstrip("/") + ROOT + relative(name)) if ns != ROOT else name


def full_node_name(node: str, ns: str = ROOT) -> str:
    """``/ns/node``: how a node is named in messages and by ``ros2 node list``."""
    ns = namespace(ns)
    return f"{ns.rstrip('/')}/{node}"


JOINT_STATES = f"{ROOT}joint_states"
COMMANDS = f"{ROOT}effort_controller/commands"
CLOCK = f"{ROOT}clock"
DIAGNOSTICS = f"{ROOT}diagnostics"
MARKERS = f"{ROOT}arm/markers"
ROBOT_DESCRIPTION = f"{ROOT}robot_description"
# tf2's topics; only the bags carry them (derived from the recorded joint states, docs/bags.md)
TF = f"{ROOT}tf"
TF_STATIC = f"{ROOT}tf_static"
TRIAL_START_TOPIC = "trial_start"             # the controller's ~/trial_start
TRIALS_TOPIC = "trials"                       # the learner's ~/trials
TRIAL_START = node_name(CONTROLLER_NODE, TRIAL_START_TOPIC)
TRIALS = node_name(LEARNER_NODE, TRIALS_TOPIC)
RECORDED_THROUGH = node_name(LEARNER_NODE, "recorded")
# Lockstep flow control (docs/ros_performance.md): the driver holds a command while the sample it
# would publish is more than this many steps ahead of what the learner's recorder acknowledged on
# RECORDED_THROUGH; the recorder acknowledges every RECORDED_EVERY steps. Below the writers' history
# (1000), so what the recorder has not taken is always still there to repair a loss from, and
# (a sample and a command per step) below the 512 messages a Fast DDS shared-memory port queues,
# so that the recorder's port never overflows: a dropped last message of a trial is repaired only
# at the writer's next periodic heartbeat, seconds later (measured: 500 steps let that happen).
FLOW_WINDOW = 200
RECORDED_EVERY = 50

# --- frames (REP-103; the mapping from the core's plane: rosio/frames.py) -------------------------
WORLD_FRAME = "world"
ROBOT_NAME = "weightlifter"
LINK_FRAMES = ("link1", "link2", "link3")     # link i turns about joint i (arm.joint_names)
PAYLOAD_FRAME = "payload"                     # at the tip of link 3
PAYLOAD_JOINT = "payload_joint"

# --- topics: types and the QoS their publishers offer --------------------------------------------


@dataclass(frozen=True)
class TopicSpec:
    """A topic's type and the QoS its publisher offers (KEEP_LAST ``depth``), and why."""

    name: str
    msgtype: str
    depth: int
    reliable: bool
    transient_local: bool
    why: str
    # The liveliness lease (s) the publisher offers (AUTOMATIC), so that a subscriber learns within
    # about this long that its writer's process is gone (a SIGKILL sends no goodbye; DDS itself
    # notices a vanished participant only after its 5 s lease, config/fastdds.xml); None: no
    # lease.
    lease: float | None = None


# s after a process joins a domain before its node list shows a graph already running there:
# every process of the graph announces itself every 250 ms (config/fastdds.xml), and all nodes of
# a running graph were seen within 0.71 s of joining (34 joins, idle and beside a two-process CPU
# hog; with Fast DDS's defaults 1.6-3.4 s in 18 of 40). The learner's first look for another
# graph and `weightlift graph`'s domain probe wait this long.
DISCOVERY_WINDOW = 1.0

# 2 s: Fast DDS asserts an AUTOMATIC writer's liveliness every 2/3 of its lease, so a process
# stalled for less than ~0.7 s (a loaded 2-core machine stalls for 100s of ms) is not taken for
# gone, and a vanished driver or controller is named within about 2 s.
LIVELINESS_LEASE = 2.0

TOPICS: dict[str, TopicSpec] = {t.name: t for t in (
    TopicSpec(JOINT_STATES, "sensor_msgs/msg/JointState", 1000, True, False,
              "every sample is judged and recorded, and lockstep needs each one delivered; "
              "keep-last (not keep-all) so that a stalled reader can never block the driver (in "
              "lockstep it waits, bounded, for the learner's recorder only: RECORDED_THROUGH), "
              "1000 deep (1 s) so that a sample not yet acknowledged is still there to repair"),
    TopicSpec(COMMANDS, "std_msgs/msg/Float64MultiArray", 1000, True, False,
              "ros2_control's forward command controller convention; lockstep counts commands; "
              "the writer keeps 1000 so that a second reader (the learner's recorder) that stalls "
              "is repaired from the history - a reliable writer repairs only from what it holds; "
              "in lockstep the driver keeps the graph within FLOW_WINDOW steps of the recorder"),
    TopicSpec(CLOCK, "rosgraph_msgs/msg/Clock", 1, False, False,
              "like ros2 bag play and Gazebo: only the newest time matters"),
    TopicSpec(DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", 100, True, False,
              "an event (contact, joint limit) must not be dropped"),
    TopicSpec(MARKERS, "visualization_msgs/msg/MarkerArray", 1, True, True,
              "a late viewer still gets the arena"),
    TopicSpec(ROBOT_DESCRIPTION, "std_msgs/msg/String", 1, True, True,
              "robot_state_publisher's and gz_ros2_control's convention: published once and again "
              "only when the payload changes (at ~/reset), so a viewer or a recorder that joins "
              "late must still get the newest one; its lease tells the learner that the driver "
              "vanished", LIVELINESS_LEASE),
    TopicSpec(TF, "tf2_msgs/msg/TFMessage", 100, True, False,
              "tf2's convention (robot_state_publisher offers reliable, volatile, keep last 100)"),
    TopicSpec(TF_STATIC, "tf2_msgs/msg/TFMessage", 1, True, True,
              "tf2's static convention: published once, so a late listener (or ros2 bag play's) "
              "must still get it"),
    TopicSpec(TRIAL_START, "std_msgs/msg/Header", 1, True, True,
              "tells the judge which sample is t = 0, also to a subscriber that joins late; its "
              "lease tells the learner that the controller vanished", LIVELINESS_LEASE),
    TopicSpec(TRIALS, "diagnostic_msgs/msg/DiagnosticStatus", 10, True, True,
              "one record per finished trial; a late subscriber gets the last ten"),
    TopicSpec(RECORDED_THROUGH, "std_msgs/msg/Header", 1, True, False,
              "lockstep flow control: the stamp through which the recorder has taken every sample "
              "and command of the trial; only the newest matters, and it must arrive"),
)}
# What a trial bag holds by default, and what judging a trial needs of it. The scene (the robot
# description, TF and the markers) shows the arm when a bag is opened in a viewer.
SCENE = (ROBOT_DESCRIPTION, TF_STATIC, TF, MARKERS)
RECORDED = (JOINT_STATES, COMMANDS, DIAGNOSTICS, TRIAL_START, TRIALS, *SCENE)
JUDGED = (JOINT_STATES, DIAGNOSTICS, TRIAL_START)

# --- services (std_srvs/Trigger) and parameters ---------------------------------------------------
# Each as the node offers it (``~/<name>``) and as its clients call it.
RESET_SERVICE = "reset"
START_TRIAL_SERVICE = "start_trial"
START_IMITATION_SERVICE = "start_imitation"
STOP_SERVICE = "stop"
RESET = node_name(DRIVER_NODE, RESET_SERVICE)
START_TRIAL = node_name(CONTROLLER_NODE, START_TRIAL_SERVICE)
START_IMITATION = node_name(CONTROLLER_NODE, START_IMITATION_SERVICE)
STOP = node_name(CONTROLLER_NODE, STOP_SERVICE)


def private(name: str) -> str:
    """``name`` as a node's own service or topic (``~/name``)."""
    return f"~/{name}"


def parameter_service(node: str, service: str) -> str:
    """A node's standard parameter service (``set_parameters``, ``get_parameters``, ...), relative
    to the caller's namespace (the caller is in the graph's namespace)."""
    return relative(node_name(node, service))


# What the learner sets on the driver before each reset (a real arm may accept and ignore them).
PAYLOAD_MASS = "payload_mass"
NOISE_Q_STD = "noise_q_std"
NOISE_QD_STD = "noise_qd_std"
NOISE_SEED = "noise_seed"
# The simulator's mode; a driver without one is "unknown".
MODE = "mode"
MODES = ("realtime", "lockstep")
# The drivers' lifecycle (configure + activate at start-up) and their ros2_control-only form.
AUTOSTART = "autostart"
BARE = "bare"
BARE_ARM_NODE = "bare_arm"      # the bare simulator's node name beside its adapter
# A bare simulator's one service, the stand-in for an operator's hands (nodes/stand_in.py), and
# the adapter's parameter naming the node that offers it
PLACE_AT_START_SERVICE = "place_at_start"
OPERATOR_NODE = "operator_node"
# the adapter's warning at each placement ends so: weightlift graph counts them in its summary
PLACED = "put the arm at the start"
UNKNOWN_MODE = "unknown"

# --- /diagnostics ---------------------------------------------------------------------------------
# Every status the driver publishes has one of these stable names, "<driver node>: <part>", and is
# published once a second (diagnostic_aggregator groups them by the prefix and would show a name
# that stops coming as stale); each also goes out at once when its part changes (an event), with
# the level the part now has. A name's level means one thing: ERROR on "protective stop" exactly
# while a stop is latched, WARN on "watchdog" exactly while zero torque is held.
DIAGNOSTICS_PREFIX = f"{DRIVER_NODE}: "
DRIVER_STATUS = f"{DIAGNOSTICS_PREFIX}driver"
PROTECTIVE_STOP_STATUS = f"{DIAGNOSTICS_PREFIX}protective stop"
WATCHDOG_STATUS = f"{DIAGNOSTICS_PREFIX}watchdog"
RESET_STATUS = f"{DIAGNOSTICS_PREFIX}reset"
DRIVER_STATUSES = (DRIVER_STATUS, PROTECTIVE_STOP_STATUS, WATCHDOG_STATUS, RESET_STATUS)
EVENT = "event"
EVENT_STAMP = "stamp_ns"


def event_values(event: str, stamp_ns: int) -> dict[str, str]:
    """The key/values of a protective-stop event status: what a judge reads. Only the status sent
    at the event carries them; the once-a-second one names the latched stop under another key, so
    that an event is read once, at its own stamp."""
    return {EVENT: event, EVENT_STAMP: str(stamp_ns)}


def events_in(statuses: Iterable[object]) -> list[tuple[int, str]]:
    """(stamp_ns, event) of every status with a non-empty ``event`` key (and a ``stamp_ns``), from
    DiagnosticStatus objects of rclpy or rosbags alike."""
    out = []
    for status in statuses:
        kv = {v.key: v.value for v in status.values}  # type: ignore[attr-defined]
        if kv.get(EVENT) and EVENT_STAMP in kv:
            out.append((int(kv[EVENT_STAMP]), str(kv[EVENT])))
    return out


# --- Trigger answers ------------------------------------------------------------------------------
def reset_answer(t0_ns: int) -> str:
    """The driver's ``~/reset`` answer: the stamp of sample 0 after the reset."""
    return f"t0_ns={t0_ns}"


def parse_reset_answer(message: str) -> int:
    m = re.search(r"\bt0_ns=(\d+)", message)
    if m is None:
        raise ContractError(f"reset: expected 't0_ns=<stamp>' in the answer, got {message!r}")
    return int(m.group(1))


def start_answer(imitation: bool) -> str:
    return "armed: the next /joint_states sample is t = 0" + (" (imitation trial)" if imitation else "")


@dataclass(frozen=True)
class StopAnswer:
    """The controller's ``~/stop`` answer: samples answered since t0, and after an imitation trial
    the times since t = 0 at which its controllers converged."""

    answered: int
    t0_ns: int | None
    switch_times: list[float] | None = None


def stop_answer(a: StopAnswer) -> str:
    text = f"stopped: answered {a.answered} samples" + (
        f" since t0_ns={a.t0_ns}" if a.t0_ns is not None else " (no sample since start_trial)")
    if a.switch_times is not None:
        # JSON writes floats as repr: the learner gets the very times
        text += f"; switch_times={json.dumps(a.switch_times)}"
    return text


def parse_stop_answer(message: str) -> StopAnswer:
    m = re.search(r"answered (\d+) samples", message)
    if m is None:
        raise ContractError(f"stop: expected 'answered <n> samples' in the answer, got {message!r}")
    t0 = re.search(r"since t0_ns=(\d+)", message)
    st = re.search(r"switch_times=(\[[^\]]*\])", message)
    times = None
    if st is not None:
        try:
            times = [float(t) for t in json.loads(st.group(1))]
        except (ValueError, TypeError):
            raise ContractError(f"stop: switch_times is not a JSON list of numbers in "
                                f"{message!r}") from None
    return StopAnswer(int(m.group(1)), int(t0.group(1)) if t0 else None, times)


# --- a trial bag's custom data (docs/bags.md) -----------------------------------------------------
CUSTOM_PREFIX = "weightlift_ros."


@dataclass(frozen=True)
class BagInfo:
    """What a trial bag says of itself in ``metadata.yaml``'s ``custom_data`` (each value a JSON
    value in a string); read by ``weightlift evaluate`` and ``replay``. A field the bag does not
    carry (a bag written by something else) is None."""

    run: int | None = None
    trial: int | str | None = None      # the trial number, or "imitation"
    payload: float | None = None
    phase: str | None = None
    mode: str | None = None
    noise_q_std: float | None = None
    noise_qd_std: float | None = None
    noise_seed: int | None = None
    not_before_ns: int | None = None    # the stamp the driver's reset named
    t0_ns: int | None = None
    namespace: str | None = None        # the graph's; the bag's topic names are canonical

    def custom_data(self) -> dict[str, str]:
        return {f"{CUSTOM_PREFIX}{k}": json.dumps(v) for k, v in self.__dict__.items()}

    @classmethod
    def from_custom_data(cls, data: Mapping[str, str]) -> BagInfo:
        values: dict[str, object] = {}
        for key in cls.__dataclass_fields__:
            text = data.get(CUSTOM_PREFIX + key)
            if text is None:
                continue
            try:
                values[key] = json.loads(text)
            except ValueError:
                raise ContractError(f"custom_data {CUSTOM_PREFIX}{key}: not a JSON value: "
                                    f"{text!r}") from None
        return cls(**values)  # type: ignore[arg-type]
