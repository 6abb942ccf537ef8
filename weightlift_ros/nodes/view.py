"""The live view of a running graph (node ``view``): subscribes the contract's topics and serves
them to Foxglove over its WebSocket protocol (:mod:`weightlift_ros.rosio.foxglove_scene`, which
does the translation without rclpy) on 127.0.0.1:``port``.

- ``/joint_states``, raw, best effort with a shallow queue: the view may drop samples (it sends
  ``rate_hz`` of them a second anyway) but must never make the driver repair or wait for it;
- ``/diagnostics``: the driver status's ``payload_mass``, for the payload drawn at the tip;
- ``/learner/trials``, reliable and transient local: every trial record, the last ten also when
  the view starts after the learner;
- ``/robot_description``, transient local with no liveliness lease (a replayed bag's writer
  counts too): the driver's description, served when it is of the payload the driver reports,
  else the one made from the World - the choice a bag's recorder makes
  (:meth:`weightlift_ros.nodes.recorder.BagScene.description`), so the live ``/robot_description``,
  ``/tf_static``, ``/tf`` and ``/arm/markers`` are what a bag of the same samples holds (``/tf``
  with every sample sent, ``/arm/markers`` every ``recorder.MARKER_PERIOD_NS``, both drawn here
  from the samples as the recorder draws them).

``weightlift view`` starts it (``--port``, ``--rate``); ``python -m weightlift_ros.nodes.view
--ros-args -p port:=8765`` too.
"""

from __future__ import annotations

import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from weightlift_ros.model.errors import ConfigError
from weightlift_ros.model.units import VIEW_PORT_RANGE, VIEW_RATE_RANGE
from weightlift_ros.nodes import descriptors, qos, recorder, runner
from weightlift_ros.nodes.defaults import Defaults, graph_world
from weightlift_ros.nodes.errors import StartupError
from weightlift_ros.rosio import contract
from weightlift_ros.rosio.foxglove_scene import View, layout_hint
from weightlift_ros.rosio.typestore import stamp_ns

NODE = "view"
SAMPLE_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)


class ViewNode(Node):
    def __init__(self) -> None:
        super().__init__(NODE)
        d = Defaults(NODE)         # config/nodes.yaml
        self.declare_parameter("port", int(d["port"]), descriptors.int_descriptor(
            "Foxglove WebSocket port on 127.0.0.1 (0: any free port)", *VIEW_PORT_RANGE, read_only=True))
        self.declare_parameter("rate_hz", float(d["rate_hz"]), descriptors.float_descriptor(
            "joint states and scene updates per second of sample time", *VIEW_RATE_RANGE,
            read_only=True))
        for name in ("arm_file", "arena_file"):
            self.declare_parameter(name, str(d[name]), descriptors.string_descriptor(
                "the world drawn", read_only=True))
        p = self.get_parameter
        try:
            world = graph_world(p("arm_file").value, p("arena_file").value)
            self.bag_scene = recorder.BagScene(world)
            self.view = View(world, p("port").value, p("rate_hz").value,
                             markers=(self.bag_scene.markers.serialized, recorder.MARKER_PERIOD_NS))
        except (ConfigError, RuntimeError) as e:
            # RuntimeError: the SDK could not bind the port (taken)
            raise StartupError(f"view: {e}") from None
        self.create_subscription(JointState, contract.relative(contract.JOINT_STATES),
                                 self._sample, SAMPLE_QOS,
                                 raw=True)
        self.create_subscription(DiagnosticArray, contract.relative(contract.DIAGNOSTICS),
                                 self._diagnostics,
                                 qos.DIAGNOSTICS_QOS)
        self.create_subscription(DiagnosticStatus, contract.relative(contract.TRIALS), self._trial,
                                 qos.TRIALS_QOS)
        self._description: bytes | None = None      # the driver's, as it sent it
        self.create_subscription(String, contract.relative(contract.ROBOT_DESCRIPTION),
                                 self._described, qos.profile(contract.ROBOT_DESCRIPTION), raw=True)
        self._describe()
        # the tests and the user read this line: where to point Foxglove
        print(f"view: serving {self.view.url} (open Foxglove, connect to "
              f"ws://localhost:{self.view.port})", flush=True)
        print(f"view: {layout_hint()}", flush=True)

    def _sample(self, data: bytes) -> None:
        self.view.joint_state(data)

    def _diagnostics(self, msg: DiagnosticArray) -> None:
        for s in msg.status:
            if s.name == contract.DRIVER_STATUS:
                kv = {v.key: v.value for v in s.values}
                if contract.PAYLOAD_MASS in kv:
                    self.view.payload = float(kv[contract.PAYLOAD_MASS])
                    self._describe()

    def _described(self, data: bytes) -> None:
        self._description = data
        self._describe()

    def _describe(self) -> None:
        text, _ = self.bag_scene.description(self._description, self.view.payload)
        self.view.describe(text, self.view.decimator.last)     # before the first sample: with it

    def _trial(self, msg: DiagnosticStatus) -> None:
        stamp = self.view.decimator.last or stamp_ns(self.get_clock().now().to_msg())
        self.view.trial_status({v.key: v.value for v in msg.values}, stamp)

    def close(self) -> None:
        self.view.close()


def main(args: list[str] | None = None) -> int:
    return runner.run_node(ViewNode, args)


if __name__ == "__main__":
    sys.exit(main())
