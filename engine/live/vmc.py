"""The VMC protocol (Virtual Motion Capture, OSC over UDP): what VSeeFace, EVMC4U in Unity,
VMC add-ons for Blender and other VTuber tools receive.

Each frame is one bundle: ``/VMC/Ext/OK`` 1 (loaded), ``/VMC/Ext/T`` time (s),
``/VMC/Ext/Root/Pos`` "root" and the hips' position and rotation in the world, and one
``/VMC/Ext/Bone/Pos`` per humanoid bone with its local position and rotation.

Coordinates: Unity's (left-handed, Y up, metres): x stays x, the calibration's Z (up)
becomes y, its Y becomes z; quaternions are (x, y, z, w). Rotations are relative to a
T-pose (the Unity humanoid rest): the body model's rest has the arms down, so the arms'
bones carry the rotation from the T-pose's arm to the model's rest. The model faces +Y at
yaw 0, which becomes Unity's forward (+z). Bones of the avatar that the model lacks
(chest, neck, shoulders, hands, feet) are sent with the identity rotation.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ..world.kinematics import forward_kinematics
from ..world.pose import PART_NAMES
from .osc import bundle, message
from .udp import UdpSender

ADDRESS_OK = "/VMC/Ext/OK"
ADDRESS_TIME = "/VMC/Ext/T"
ADDRESS_ROOT = "/VMC/Ext/Root/Pos"
ADDRESS_BONE = "/VMC/Ext/Bone/Pos"
DEFAULT_PORT = 39539

#: Unity humanoid bone -> (the model's part, its parent part); None: the world
BONES = {
    "Hips": ("pelvis", None),
    "Spine": ("torso", "pelvis"),
    "Head": ("head", "torso"),
    "LeftUpperArm": ("upper_arm_l", "torso"),
    "LeftLowerArm": ("forearm_l", "upper_arm_l"),
    "RightUpperArm": ("upper_arm_r", "torso"),
    "RightLowerArm": ("forearm_r", "upper_arm_r"),
    "LeftUpperLeg": ("thigh_l", "pelvis"),
    "LeftLowerLeg": ("shin_l", "thigh_l"),
    "RightUpperLeg": ("thigh_r", "pelvis"),
    "RightLowerLeg": ("shin_r", "thigh_r"),
}
#: bones sent at rest so that receivers see a whole humanoid
REST_BONES = ("Chest", "Neck", "LeftShoulder", "RightShoulder", "LeftHand", "RightHand", "LeftFoot", "RightFoot")

#: calibration axes (x right, y forward at yaw 0, z up) -> Unity's (x, y up, z forward)
TO_UNITY = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, 1.0, 0]])
#: part frame -> T-pose frame of the bone: the model's arm hangs along -z, a T-pose's left
#: arm points along -x (the person's left at yaw 0), its right arm along +x
_ARM_L = Rotation.from_euler("y", -90, degrees=True).as_matrix()
_ARM_R = Rotation.from_euler("y", 90, degrees=True).as_matrix()
T_POSE = {"upper_arm_l": _ARM_L, "forearm_l": _ARM_L, "upper_arm_r": _ARM_R, "forearm_r": _ARM_R}


def _unity_rotation(R: np.ndarray) -> np.ndarray:
    """A rotation in calibration axes as a Unity quaternion (x, y, z, w)."""
    return Rotation.from_matrix(TO_UNITY @ R @ TO_UNITY.T).as_quat()


def bone_transforms(pose: np.ndarray, body) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per bone of ``BONES``: local position (m, Unity axes) and rotation (quaternion x y z w)
    against the T-pose; "Hips" in the world. pose ``(D,)``."""
    kin = forward_kinematics(np.asarray(pose, float)[None], body)
    index = {p: k for k, p in enumerate(PART_NAMES)}
    eye = np.eye(3)
    out = {}
    for bone, (part, parent) in BONES.items():
        k = index[part]
        R = kin.rotations[0, k] @ T_POSE.get(part, eye)
        origin = kin.cones[0, k, 0]
        if parent is None:
            local_R, local_p = R, origin
        else:
            Rp = kin.rotations[0, index[parent]] @ T_POSE.get(parent, eye)
            local_R = Rp.T @ R
            local_p = Rp.T @ (origin - kin.cones[0, index[parent], 0])
        out[bone] = (TO_UNITY @ local_p / 1000.0, _unity_rotation(local_R))
    return out


def vmc_bundle(seconds: float, pose: np.ndarray, body) -> bytes:
    """The bundle of one frame (see the module docstring)."""
    bones = bone_transforms(pose, body)
    hips_p, hips_q = bones["Hips"]
    msgs = [message(ADDRESS_OK, 1), message(ADDRESS_TIME, seconds),
            message(ADDRESS_ROOT, "root", *hips_p, *hips_q)]
    for name, (p, q) in bones.items():
        msgs.append(message(ADDRESS_BONE, name, *(p if name != "Hips" else np.zeros(3)), *q))
    for name in REST_BONES:
        msgs.append(message(ADDRESS_BONE, name, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0))
    return bundle(msgs)


class VmcSender:
    """Sends ``vmc_bundle`` of each estimate to ``host:port`` (VMC's default port 39539)."""

    def __init__(self, host: str, port: int = DEFAULT_PORT):
        self.udp = UdpSender(host, port)

    def send(self, frame: int, seconds: float, latency_ms: float, fitness: float, views: int,
             joints: np.ndarray, pose: np.ndarray | None = None, body=None) -> None:
        if pose is not None and body is not None:
            self.udp.send(vmc_bundle(seconds, pose, body))

    def close(self) -> None:
        self.udp.close()
