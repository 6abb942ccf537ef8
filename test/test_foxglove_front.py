"""The live view's front (rosio/foxglove_front.py): a client offering only the protocol's old name
``foxglove.websocket.v1`` gets the same server as one offering ``foxglove.sdk.v1`` - the SDK's own
handshake with the name swapped, then the SDK's frames. Checked with the ``websockets`` library
as the client (test/foxglove_client.py), offering exactly one name, against a real view (the
foxglove-sdk server behind the front) fed real samples in this process: no ROS."""

from __future__ import annotations

import threading
from collections.abc import Iterator

import numpy as np
import pytest
import websockets
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from test.foxglove_client import CURRENT, LEGACY, Received, collect
from weightlift_ros.model.world import World
from weightlift_ros.rosio import contract, foxglove_front
from weightlift_ros.rosio.foxglove_scene import SCENE, View
from weightlift_ros.rosio.urdf import robot_description

WORLD = World.load()
JS = contract.JOINT_STATES


def head(*lines: str) -> bytes:
    return "\r\n".join(["GET / HTTP/1.1", "Host: 127.0.0.1", *lines]).encode()


def test_only_a_client_offering_the_old_name_alone_is_rewritten() -> None:
    old = head("Upgrade: websocket", "sec-websocket-protocol:  foxglove.websocket.v1 ")
    new = foxglove_front.legacy_request(old)
    assert new is not None
    assert foxglove_front.offered(new) == [foxglove_front.CURRENT]
    assert b"Upgrade: websocket" in new and new.startswith(b"GET / HTTP/1.1\r\n")
    # names split over lines and commas, in any case
    assert foxglove_front.legacy_request(head("Sec-WebSocket-Protocol: x, foxglove.websocket.v1",
                                              "SEC-WEBSOCKET-PROTOCOL: y")) is not None
    for kept in (head("Sec-WebSocket-Protocol: foxglove.sdk.v1, foxglove.websocket.v1"),
                 head("Sec-WebSocket-Protocol: foxglove.websocket.v1", "Sec-WebSocket-Protocol: "
                      "foxglove.sdk.v1"),
                 head("Sec-WebSocket-Protocol: something.else"), head("Upgrade: websocket")):
        assert foxglove_front.legacy_request(kept) is None
    answer = b"HTTP/1.1 101 Switching Protocols\r\nsec-websocket-protocol: foxglove.sdk.v1"
    assert foxglove_front.offered(foxglove_front.legacy_response(answer)) == [LEGACY]
    refusal = b"HTTP/1.1 400 Bad Request\r\ncontent-length: 5"
    assert foxglove_front.legacy_response(refusal) == refusal


@pytest.fixture(scope="module")
def view() -> Iterator[View]:
    v = View(WORLD, 0, 50.0)
    v.describe(robot_description(WORLD, 0.5))
    stop = threading.Event()

    def feed() -> None:     # a slow swing, 50 samples a second of a clock starting at 1 s
        k = 0
        while not stop.wait(0.02):
            q = np.array([0.5 * np.sin(0.05 * k), 0.1, -0.2])
            v.sample(1_000_000_000 + k * 20_000_000, q, np.zeros(3), np.array([1.0, 2.0, 3.0]))
            k += 1

    t = threading.Thread(target=feed, daemon=True)
    t.start()
    yield v
    stop.set()
    t.join()
    v.close()


def enough(got: Received) -> bool:
    return all(len(got.messages.get(t, [])) >= 3 for t in (JS, SCENE, contract.TF)) and \
        bool(got.messages.get(contract.ROBOT_DESCRIPTION))


@pytest.mark.parametrize("subprotocol", [LEGACY, CURRENT])
def test_a_client_offering_one_name_gets_the_view(view: View, subprotocol: Subprotocol) -> None:
    got = collect(view.url, enough, within=30, subprotocols=[subprotocol])
    assert got.subprotocol == subprotocol
    assert got.server_info is not None and got.server_info["name"] == "weightlift_ros"
    # read-only: no capability (client publish, services, parameters) is offered
    assert got.server_info.get("capabilities", []) == []
    assert set(got.channels) == {SCENE, JS, contract.TRIALS, *contract.SCENE}
    assert enough(got), {t: len(m) for t, m in got.messages.items()}
    for _, msg in got.messages[JS]:
        assert msg["name"] == list(WORLD.arm.joint_names) and msg["effort"] == [1.0, 2.0, 3.0]
    (_, description), *_ = got.messages[contract.ROBOT_DESCRIPTION]
    assert description.data == robot_description(WORLD, 0.5)
    frames = {t.child_frame_id for _, m in got.messages[contract.TF] for t in m.transforms}
    assert frames == set(contract.LINK_FRAMES)


def test_a_client_offering_neither_name_is_refused_as_the_sdk_refuses(view: View) -> None:
    with pytest.raises(websockets.InvalidStatus) as e:
        connect(view.url, subprotocols=[Subprotocol("something.else")]).close()
    assert e.value.response.status_code == 400
    sdk = f"ws://127.0.0.1:{view.server.port}"     # the SDK itself, behind the front
    with pytest.raises(websockets.InvalidStatus) as e2:
        connect(sdk, subprotocols=[LEGACY]).close()
    assert e2.value.response.status_code == 400


def test_a_taken_port_is_refused_with_its_number(view: View) -> None:
    with pytest.raises(RuntimeError, match=f"127.0.0.1:{view.port}"):
        View(WORLD, view.port, 50.0)
