"""Plain OSC: each frame's joints as one OSC bundle over UDP (TouchDesigner, Max, Blender
OSC add-ons, ...).

Messages of a frame's bundle (positions in metres, world frame of the calibration, Z up):

- ``/swarmcap/frame`` int frame, float seconds since the start, float latency ms
  (capture to send), float fitness f(x), int views used;
- ``/swarmcap/joint`` string name, float x, y, z: one per joint (``JOINT_NAMES``);
- ``/swarmcap/joints`` 45 floats: all joints, x y z each, in ``JOINT_NAMES`` order.
"""
from __future__ import annotations

import numpy as np
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder

from ..world.pose import JOINT_NAMES
from .udp import UdpSender

ADDRESS_FRAME = "/swarmcap/frame"
ADDRESS_JOINT = "/swarmcap/joint"
ADDRESS_JOINTS = "/swarmcap/joints"


def message(address: str, *args) -> bytes:
    """One OSC message; ints, floats and strings typed as such."""
    b = OscMessageBuilder(address=address)
    for a in args:
        if isinstance(a, (bool, np.bool_)):
            b.add_arg(bool(a))
        elif isinstance(a, (int, np.integer)):
            b.add_arg(int(a), OscMessageBuilder.ARG_TYPE_INT)
        elif isinstance(a, str):
            b.add_arg(a, OscMessageBuilder.ARG_TYPE_STRING)
        else:
            b.add_arg(float(a), OscMessageBuilder.ARG_TYPE_FLOAT)
    return b.build().dgram


def bundle(messages: list[bytes]) -> bytes:
    """An OSC bundle (time tag: immediately) of encoded messages."""
    from pythonosc.osc_message import OscMessage

    b = OscBundleBuilder(IMMEDIATELY)
    for m in messages:
        b.add_content(OscMessage(m))
    return b.build().dgram


def joints_bundle(frame: int, seconds: float, latency_ms: float, fitness: float, views: int,
                  joints: np.ndarray) -> bytes:
    """The bundle of one frame; joints ``(15, 3)`` mm (NaN rows are sent as NaN)."""
    j = np.asarray(joints, dtype=float).reshape(len(JOINT_NAMES), 3) / 1000.0
    msgs = [message(ADDRESS_FRAME, int(frame), seconds, latency_ms, fitness, int(views))]
    msgs += [message(ADDRESS_JOINT, name, *j[i]) for i, name in enumerate(JOINT_NAMES)]
    msgs.append(message(ADDRESS_JOINTS, *j.ravel()))
    return bundle(msgs)


class OscJoints:
    """Sends ``joints_bundle`` of each estimate to ``host:port``."""

    def __init__(self, host: str, port: int):
        self.udp = UdpSender(host, port)

    def send(self, frame: int, seconds: float, latency_ms: float, fitness: float, views: int,
             joints: np.ndarray, pose: np.ndarray | None = None, body=None) -> None:
        self.udp.send(joints_bundle(frame, seconds, latency_ms, fitness, views, joints))

    def close(self) -> None:
        self.udp.close()
