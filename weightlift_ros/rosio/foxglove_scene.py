"""The live view (``weightlift view``): the arm, the arena, the joint states and the learner's trial
records served over the Foxglove WebSocket protocol (the PyPI ``foxglove-sdk``), so that Foxglove
or Lichtblick shows a run with no ROS install. No rclpy here: the feed is either the live graph
(:mod:`weightlift_ros.nodes.view`, an rclpy node that hands this module the raw messages) or a
trial bag played back (:func:`play_bags`).

Channels (Foxglove topics):

- ``/arm/scene`` (``foxglove.SceneUpdate``, protobuf): entities ``arm`` (a line through shoulder,
  elbow, wrist and tip, 2 · ``arena.link_radius`` thick, and the payload's sphere at the tip),
  ``goal`` (the goal posture) and ``arena`` (one cube per obstacle rectangle, with its name), in the
  REP-103 ``world`` frame through the one mapping of :mod:`weightlift_ros.rosio.frames` and the
  geometry the contact check uses (:func:`weightlift_ros.sim.geometry.joint_points`) - the picture
  of ``/arm/markers``. Every update carries the whole scene, so a viewer that connects late
  gets the arena with the next sample.
- ``/joint_states`` (JSON): stamp, names, position, velocity, effort of the samples, **decimated
  by sample time** to at most ``rate_hz`` (default 50): a sample goes out when it is at least
  1/rate_hz newer than the last one sent, so a 1 kHz stream sends 50 a second in real time (a
  lockstep graph at 5× real time 250 a wall second), and a bag gives the same messages at any
  playback speed.
- ``/learner/trials`` (JSON): every trial record, decoded with
  :meth:`weightlift_ros.search.trial_record.TrialRecord.from_key_values` (its ``to_json`` fields).
- what a trial bag shows besides its streams (docs/bags.md, "Scene"), in the bag's own ROS types
  and CDR bytes (``cdr`` with ``ros2msg`` schemas, as foxglove_bridge serves ROS topics), so that
  one layout (config/foxglove_layout.json) serves a bag and the live view alike:
  ``/robot_description`` (std_msgs/String, the URDF) and ``/tf_static`` (the fixed joints), sent
  again to every new subscriber - the protocol has no latching; ``/tf`` (tf2_msgs/TFMessage) with
  each joint-state sample sent, from the description's own chain (:class:`weightlift_ros.rosio.tf.Chain`,
  as a bag's ``/tf``); ``/arm/markers`` (visualization_msgs/MarkerArray) every ``marker_period_ns``
  of sample time when a marker drawer is given (the ROS shell's, :mod:`weightlift_ros.nodes.view`).
  A bag that recorded them plays its own (:func:`play_bags`); one that did not gets the
  description and TF made from the World.

Each message's log time is the sample's stamp (sim time in the simulator), the time Foxglove's
timeline shows. The server binds 127.0.0.1 only and takes no client publish, services or
parameters (no capability is advertised). It sits behind :class:`weightlift_ros.rosio.foxglove_front.Front`,
which also lets in clients that offer only the protocol's old name ``foxglove.websocket.v1``.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import foxglove
import numpy as np
from foxglove.channels import SceneUpdateChannel
from foxglove.messages import (
    Color,
    CubePrimitive,
    LinePrimitive,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)
from foxglove.websocket import ChannelView, Client, ServerListener

from weightlift_ros.model.config import config_dir
from weightlift_ros.model.errors import ConfigError
from weightlift_ros.model.units import FloatArray
from weightlift_ros.model.world import World
from weightlift_ros.rosio import contract, tf
from weightlift_ros.rosio.bag_reader import Bag
from weightlift_ros.rosio.cdr import JointStateReader, read_header_stamp
from weightlift_ros.rosio.foxglove_front import Front
from weightlift_ros.rosio.frames import to_world
from weightlift_ros.rosio.typestore import decode, encode, message_definition, typestore
from weightlift_ros.rosio.urdf import (
    ARENA_DEPTH,
    ARENA_RGBA,
    GOAL_RGBA,
    GOAL_WIDTH,
    LINK_RGBA,
    PAYLOAD_RGBA,
    payload_diameter,
    robot_description,
)
from weightlift_ros.search.trial_record import TrialRecord
from weightlift_ros.sim.geometry import joint_points

HOST = "127.0.0.1"          # loopback only: the view is for this machine's browser
SCENE = "/arm/scene"
SERVER_NAME = "weightlift_ros"
LAYOUT = "foxglove_layout.json"     # in the config folder: one layout for bags and the live view
# sent again to each new subscriber: a bag has them once, at its start
LATCHED = (contract.ROBOT_DESCRIPTION, contract.TF_STATIC)
MarkerDrawer = Callable[[FloatArray, float, int], bytes]     # (q, payload, stamp) -> MarkerArray CDR


def absolute(name: str) -> str:
    """A ROS name as a Foxglove topic (a relative name is shown from the root)."""
    return "/" + name.lstrip("/")


def _number_array(what: str) -> dict[str, Any]:
    return {"type": "array", "items": {"type": "number"}, "description": what}


TIME_SCHEMA = {"type": "object", "properties": {"sec": {"type": "integer"},
                                                "nsec": {"type": "integer"}}}
# The fields of sensor_msgs/JointState that a plot wants; Foxglove reads "timestamp" as the time.
JOINT_STATE_SCHEMA: dict[str, Any] = {
    "type": "object", "title": "weightlift_ros.JointState",
    "properties": {"timestamp": TIME_SCHEMA, "name": {"type": "array", "items": {"type": "string"}},
                   "position": _number_array("rad"), "velocity": _number_array("rad/s"),
                   "effort": _number_array("Nm, applied over the step that ended here")}}
TRIAL_SCHEMA: dict[str, Any] = {
    "type": "object", "title": "weightlift_ros.TrialRecord",
    "properties": {"timestamp": TIME_SCHEMA, "run": {"type": "integer"},
                   "trial": {"type": "integer"}, "payload": {"type": "number"},
                   "phase": {"type": "string"}, "outcome": {"type": "string"},
                   "cost": {"type": "number"}, "best_cost": {"type": "number"}}}


def _time(stamp_ns: int) -> dict[str, int]:
    return {"sec": stamp_ns // 1_000_000_000, "nsec": stamp_ns % 1_000_000_000}


def _color(rgba: tuple[float, float, float, float]) -> Color:
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _point(p: tuple[float, float, float]) -> Point3:
    return Point3(x=p[0], y=p[1], z=p[2])


class Decimator:
    """Lets a sample through when it is at least ``period_ns`` newer than the last one let through
    (by its stamp, so the same stream decimates the same way at any speed)."""

    def __init__(self, rate_hz: float) -> None:
        self.period_ns = round(1e9 / rate_hz)
        self.last: int | None = None

    def due(self, stamp_ns: int) -> bool:
        """Whether a sample stamped ``stamp_ns`` would be let through."""
        last = self.last
        # a stamp that went back is a new stream (a bag played again): start over
        return last is None or not last <= stamp_ns < last + self.period_ns

    def take(self, stamp_ns: int) -> bool:
        if not self.due(stamp_ns):
            return False
        self.last = stamp_ns
        return True


class ArmScene:
    """The scene of ``world`` at a configuration: the arm, the payload, the goal and the arena."""

    def __init__(self, world: World) -> None:
        self._packed = world.arm.packed()
        self._radius = world.arena.link_radius
        self.frame = contract.WORLD_FRAME
        self._goal = LinePrimitive(thickness=GOAL_WIDTH, color=_color(GOAL_RGBA),
                                   points=self.points(world.task.goal))
        cubes, texts = [], []
        for name, (x0, x1, y0, y1) in zip(world.arena.names, world.arena.rects, strict=True):
            sx, sy, sz = (s or ARENA_DEPTH for s in to_world(x1 - x0, y1 - y0))
            cx, cy, cz = to_world((x0 + x1) / 2, (y0 + y1) / 2)
            centre = Pose(position=Vector3(x=cx, y=cy, z=cz), orientation=Quaternion(w=1.0))
            cubes.append(CubePrimitive(pose=centre, size=Vector3(x=sx, y=sy, z=sz),
                                       color=_color(ARENA_RGBA)))
            texts.append(TextPrimitive(pose=centre, billboard=True, font_size=14.0,
                                       scale_invariant=True, color=_color((1, 1, 1, 1)), text=name))
        self._cubes, self._texts = cubes, texts

    def world_points(self, q: Sequence[float] | FloatArray) -> list[tuple[float, float, float]]:
        """Shoulder, elbow, wrist and tip at ``q`` in ``world``."""
        x1, y1, x2, y2, x3, y3 = joint_points(self._packed, np.asarray(q, dtype=np.float64))
        return [to_world(x, y) for x, y in ((0.0, 0.0), (x1, y1), (x2, y2), (x3, y3))]

    def points(self, q: Sequence[float] | FloatArray) -> list[Point3]:
        return [_point(p) for p in self.world_points(q)]

    def update(self, q: Sequence[float] | FloatArray, payload: float, stamp_ns: int) -> SceneUpdate:
        t = Timestamp(sec=stamp_ns // 1_000_000_000, nsec=stamp_ns % 1_000_000_000)
        pts = self.world_points(q)
        tip = pts[3]
        d = payload_diameter(payload)
        # an empty hand is drawn faintly, as in /arm/markers
        ball = SpherePrimitive(pose=Pose(position=Vector3(x=tip[0], y=tip[1], z=tip[2]),
                                         orientation=Quaternion(w=1.0)),
                               size=Vector3(x=d, y=d, z=d),
                               color=_color((*PAYLOAD_RGBA[:3], 1.0 if payload > 0 else 0.25)))
        arm = LinePrimitive(thickness=2 * self._radius, color=_color(LINK_RGBA),
                            points=[_point(p) for p in pts])
        return SceneUpdate(entities=[
            SceneEntity(timestamp=t, frame_id=self.frame, id="arm", lines=[arm], spheres=[ball]),
            SceneEntity(timestamp=t, frame_id=self.frame, id="goal", lines=[self._goal]),
            SceneEntity(timestamp=t, frame_id=self.frame, id="arena", cubes=self._cubes,
                        texts=self._texts)])


def layout_hint() -> str:
    """Where the layout is and how to open it (printed by ``weightlift view`` and ``replay``)."""
    try:
        path = str(config_dir() / LAYOUT)
    except ConfigError:
        path = f"config/{LAYOUT} of weightlift_ros"
    return (f"layout: {path} (3D arm, q and tau, trial records; Foxglove or Lichtblick: "
            f"Layouts menu, Import from file)")


def ros_channel(topic: str, context: foxglove.Context) -> foxglove.Channel:
    """A channel of the contract's ``topic`` carrying its ROS type's CDR, with the schema a bag
    gives it (the same ros2msg text, :func:`weightlift_ros.rosio.typestore.message_definition`)."""
    msgtype = contract.TOPICS[topic].msgtype
    text, _ = message_definition(msgtype)
    return foxglove.Channel(absolute(topic), message_encoding="cdr", context=context,
                            schema=foxglove.Schema(name=msgtype, encoding="ros2msg",
                                                   data=text.encode()))


class _Subscriptions(ServerListener):
    """Sets ``subscribed`` when a client subscribes to a channel (a bag plays from then on), and
    ``relatch`` when to a latched one (sent again with the next message: from inside this
    callback the new subscription may not be in place yet)."""

    def __init__(self) -> None:
        self.subscribed = threading.Event()
        self.relatch = threading.Event()

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self.subscribed.set()
        if channel.topic in LATCHED:
            self.relatch.set()


class View:
    """The Foxglove server and its three channels; feed it samples, the payload and records."""

    def __init__(self, world: World, port: int, rate_hz: float,
                 markers: tuple[MarkerDrawer, int] | None = None) -> None:
        """``markers``: how to draw ``/arm/markers`` and every how many ns of sample time."""
        self.world = world
        self.scene = ArmScene(world)
        self.joint_names = tuple(world.arm.joint_names)
        self._reader = JointStateReader(self.joint_names)
        self.decimator = Decimator(rate_hz)
        self.payload = 0.0
        self.sent = 0                       # samples sent (after decimation)
        self._listener = _Subscriptions()
        self.subscribed = self._listener.subscribed     # a client subscribed to something
        self.context = foxglove.Context()   # channels of this view only, not the SDK's global ones
        ctx = self.context
        self.scene_channel = SceneUpdateChannel(SCENE, context=ctx)
        self.joint_channel = foxglove.Channel(absolute(contract.JOINT_STATES),
                                              schema=JOINT_STATE_SCHEMA, context=ctx)
        self.trial_channel = foxglove.Channel(absolute(contract.TRIALS), schema=TRIAL_SCHEMA,
                                              context=ctx)
        self.ros = {t: ros_channel(t, ctx) for t in contract.SCENE}
        self._latched: dict[str, tuple[bytes, int]] = {}
        self.chain: tf.Chain | None = None      # of the description /tf is drawn from, if any
        self._pending: str | None = None        # a description to serve with the next sample
        self._markers = markers
        self._marker_decimator = Decimator(1e9 / markers[1]) if markers else None
        # the SDK on a loopback port of its own; the view's port is the front's
        self.server = foxglove.start_server(name=SERVER_NAME, host=HOST, port=0, context=ctx,
                                            server_listener=self._listener)
        try:
            self.front = Front(HOST, port, self.server.port)
        except OSError as e:
            self.server.stop()
            raise RuntimeError(f"cannot listen on {HOST}:{port}: {e.strerror or e}") from None
        self.port = self.front.port

    @property
    def url(self) -> str:
        return f"ws://{HOST}:{self.port}"

    def sample(self, stamp_ns: int, q: FloatArray, qd: FloatArray, effort: FloatArray) -> bool:
        """One joint-state sample (joint order of ``arm.joint_names``); True if it was sent."""
        if not self.decimator.take(stamp_ns):
            return False
        self.joint_channel.log({"timestamp": _time(stamp_ns), "name": list(self.joint_names),
                                "position": q.tolist(), "velocity": qd.tolist(),
                                "effort": effort.tolist()}, log_time=stamp_ns)
        self.scene_channel.log(self.scene.update(q, self.payload, stamp_ns), log_time=stamp_ns)
        if self._pending is not None:
            self.describe(self._pending, stamp_ns)
        if self.chain is not None:
            positions = dict(zip(self.joint_names, q.tolist(), strict=True))
            self.forward(contract.TF, tf.tf_cdr(self.chain.transforms(positions), stamp_ns),
                         stamp_ns)
        if self._markers and self._marker_decimator and self._marker_decimator.take(stamp_ns):
            self.forward(contract.MARKERS, self._markers[0](q, self.payload, stamp_ns), stamp_ns)
        self.sent += 1
        return True

    def describe(self, urdf: str | None, stamp_ns: int | None = None) -> None:
        """Serve ``urdf`` as ``/robot_description`` and its fixed joints as ``/tf_static``, and draw
        ``/tf`` from its chain with each sample from now on; stamped ``stamp_ns``, or when None with
        the next sample (the sample's clock, sim time in lockstep). The one served already is not
        sent again. None: draw no ``/tf`` (a bag's own plays)."""
        if urdf is None or stamp_ns is None:
            self._pending = urdf
            if urdf is None:
                self.chain = None
            return
        self._pending = None
        data = _string_cdr(urdf)
        if self.chain is not None and self._latched.get(contract.ROBOT_DESCRIPTION,
                                                        (b"", 0))[0] == data:
            return
        self.chain = tf.Chain.from_urdf(urdf)
        self.forward(contract.ROBOT_DESCRIPTION, data, stamp_ns)
        self.forward(contract.TF_STATIC, tf.tf_cdr(self.chain.static(), stamp_ns), stamp_ns)

    def forward(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """One message of a scene topic (``contract.SCENE``) as its CDR - a bag's own, or made here."""
        if topic in LATCHED:
            self._latched[topic] = (data, log_time_ns)
        if self._listener.relatch.is_set():
            self._listener.relatch.clear()
            for t, (d, at) in self._latched.items():
                if t != topic:
                    self.ros[t].log(d, log_time=at)
        self.ros[topic].log(data, log_time=log_time_ns)

    def joint_state(self, data: bytes) -> bool:
        """A serialized sensor_msgs/JointState (the names may come in any order); only the stamp
        is read of a sample the decimation drops (49 of 50 at 1 kHz)."""
        if not self.decimator.due(read_header_stamp(data)):
            return False
        stamp, q, qd, effort = self._reader.sample(data)
        return self.sample(stamp, q, qd, effort)

    def trial(self, record: TrialRecord, stamp_ns: int) -> None:
        self.trial_channel.log({"timestamp": _time(stamp_ns), **record.to_json()},
                               log_time=stamp_ns)

    def trial_status(self, key_values: Mapping[str, str], stamp_ns: int) -> None:
        """A ``/learner/trials`` DiagnosticStatus's key/values."""
        self.trial(TrialRecord.from_key_values(key_values), stamp_ns)

    def close(self) -> None:
        self.front.close()
        self.server.stop()


def _string_cdr(text: str) -> bytes:
    msgtype = contract.TOPICS[contract.ROBOT_DESCRIPTION].msgtype
    return encode(msgtype, typestore().types[msgtype](data=text))


class BagFeed:
    """A trial bag's messages into ``view``: the payload from its ``custom_data``; its recorded scene
    as it is (:meth:`View.forward`), or - a bag recorded without one - the description made from
    the view's World (``/tf`` drawn from it with each sample). ``topics``: what to feed it."""

    def __init__(self, view: View, bag: Bag) -> None:
        self.view = view
        info = contract.BagInfo.from_custom_data(bag.custom_data)
        self.payload = info.payload
        view.payload = info.payload if info.payload is not None else 0.0
        recorded = [t for t in contract.SCENE if bag.counts.get(t, 0) > 0]
        own = contract.ROBOT_DESCRIPTION in recorded and contract.TF in recorded
        if not own:
            recorded = [t for t in recorded if t not in (*LATCHED, contract.TF)]
        view.describe(None if own else robot_description(view.world, view.payload))
        self.topics = tuple(t for t in (contract.JOINT_STATES, contract.TRIALS, *recorded)
                            if t in bag.topics)

    def __call__(self, topic: str, data: bytes, log_time_ns: int) -> None:
        if topic == contract.JOINT_STATES:
            self.view.joint_state(data)
        elif topic == contract.TRIALS:
            status = decode(contract.TOPICS[contract.TRIALS].msgtype, data)
            self.view.trial_status({v.key: v.value for v in status.values}, log_time_ns)
        else:
            self.view.forward(topic, data, log_time_ns)


def play_bags(view: View, paths: Sequence[str | os.PathLike[str]], speed: float = 1.0,
              stop: threading.Event | None = None,
              say: Callable[[str], object] = print) -> int:
    """Play trial bags into ``view`` at ``speed`` × their recorded pace (log times), each through
    a :class:`BagFeed`. Returns the samples sent."""
    stop = stop or threading.Event()
    sent0 = view.sent
    for path in paths:
        bag = Bag.open(path)
        feed = BagFeed(view, bag)
        say(f"view: playing {bag.path} ({feed.payload if feed.payload is not None else '?'} kg)")
        first: int | None = None
        start = time.monotonic()
        for m in sorted(bag.messages(feed.topics), key=lambda m: m.log_time_ns):
            if stop.is_set():
                return view.sent - sent0
            if first is None:
                first = m.log_time_ns
            wait = (m.log_time_ns - first) * 1e-9 / speed - (time.monotonic() - start)
            if wait > 0 and stop.wait(wait):
                return view.sent - sent0
            feed(m.topic, bytes(m.data), m.log_time_ns)
    return view.sent - sent0
