"""3D keypoints of other tools (Pose2Sim, OpenPose, Anipose, ...) as swarmcap's named joints.

``read_keypoints(path, cameras)`` reads a TRC of named keypoints (``LHip``, ``RKnee``, ...) or
a swarmcap joints CSV into a ``JointTrack`` of model joints, in mm and in the cameras'
world frame, frame 0 being the file's first row.

Names are matched lower-case without punctuation, from this table (model joint: names):

==========  ==============================================================
pelvis      pelvis, midhip, hip, chip, root (else the mean of both hips)
hip_l/r     lhip, lefthip, hipl, hipleft (r for the right side)
knee_l/r    lknee, leftknee, ...
ankle_l/r   lankle, leftankle, ...
neck        neck, thorax
head_top    head, headtop, top (OpenPose BODY_25B and HALPE call the top of the head "Head")
shoulder,   lshoulder, leftshoulder, ... ; lelbow, ...; lwrist, ...
elbow,
wrist
==========  ==============================================================

Other keypoints (nose, eyes, toes, heels) are ignored. The file's axes: a Y-up TRC is
either in Pose2Sim's convention (world ``(X, Y, Z) = (Z, X, Y)`` of the file, Pose2Sim's
``zup2yup`` undone) or rotated about X as OpenSim exports do (``(X, -Z, Y)``); with cameras
given, the axes are chosen as those that put the most keypoints in front of the cameras and
inside their images, and the choice is logged.
"""
from __future__ import annotations

import logging
import os
import re
from pathlib import Path

import numpy as np

from ..world.cameras import CameraGroup
from ..world.joints_csv import JointTrack, read_joints_csv
from ..world.pose import JOINT_NAMES
from .trc import read_trc

log = logging.getLogger(__name__)

_SIDES = {"l": ("l", "left"), "r": ("r", "right")}
_SIDED = ("hip", "knee", "ankle", "shoulder", "elbow", "wrist")
_CENTRAL = {"pelvis": ("pelvis", "midhip", "hip", "chip", "root"), "neck": ("neck", "thorax"),
            "head_top": ("head", "headtop", "top", "headtop")}


def _key(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", name.lower())


def _aliases() -> dict[str, str]:
    out = {}
    for joint, names in _CENTRAL.items():
        for n in names:
            out[n] = joint
    for part in _SIDED:
        for side, words in _SIDES.items():
            for w in words:
                out[w + part] = f"{part}_{side}"
                out[part + w] = f"{part}_{side}"
    for j in JOINT_NAMES:
        out[_key(j)] = j
    return out


ALIASES = _aliases()

#: Candidate file-to-world axis maps of a TRC: world = points @ M.T
AXES = {
    "z-up": np.eye(3),
    "pose2sim y-up": np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
    "opensim y-up": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
}


def model_names(names) -> dict[int, str]:
    """File column index -> model joint for the names that map (first match wins)."""
    out: dict[int, str] = {}
    taken = set()
    for i, n in enumerate(names):
        joint = ALIASES.get(_key(n))
        if joint is not None and joint not in taken:
            out[i] = joint
            taken.add(joint)
    return out


def visible_fraction(points: np.ndarray, cameras: CameraGroup) -> float:
    """Fraction of (point, camera) pairs in front of the camera and inside its image."""
    pts = points[np.all(np.isfinite(points), axis=1)]
    if len(pts) == 0:
        return 0.0
    hits = 0
    for cam in cameras:
        front = cam.to_camera(pts)[:, 2] > 0
        uv = cam.project(pts)
        w, h = cam.size
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        hits += int(np.sum(front & inside))
    return hits / (len(pts) * len(cameras))


def choose_axes(points: np.ndarray, cameras: CameraGroup | None, source: str) -> tuple[str, np.ndarray]:
    """The axis map (name, matrix) that puts ``points (N, 3)`` in view (see the module docstring)."""
    if cameras is None:
        log.info("%s: no cameras to check the axes against; taking Pose2Sim's Y-up convention", source)
        return "pose2sim y-up", AXES["pose2sim y-up"]
    scores = {name: visible_fraction(points @ M.T, cameras) for name, M in AXES.items()}
    best = max(scores, key=scores.get)
    if scores[best] < 0.5:
        raise ValueError(f"{source}: the keypoints fall outside the cameras' views in every axis convention "
                         f"tried ({', '.join(f'{k}: {v:.0%}' for k, v in scores.items())}); is this recording's "
                         "calibration the one they were made with?")
    log.info("%s: axes %s (%.0f%% of keypoints in view; %s)", source, best, 100 * scores[best],
             ", ".join(f"{k} {v:.0%}" for k, v in scores.items() if k != best))
    return best, AXES[best]


def read_keypoints(path: str | os.PathLike, cameras: CameraGroup | None = None) -> JointTrack:
    """Named 3D joints of a keypoint TRC or a joints CSV, as model joints (mm, world frame)."""
    path = Path(path)
    if path.suffix.lower() == ".csv":
        return read_joints_csv(path)
    if path.suffix.lower() != ".trc":
        raise ValueError(f"{path}: joints must be a .trc of keypoints or a frame,person,joint,x,y,z (or frame,joint,x,y,z) .csv")
    raw = read_trc(path)
    mapping = model_names(raw.names)
    if len(mapping) < 6:
        raise ValueError(f"{path}: only {len(mapping)} of its keypoints ({', '.join(raw.names)}) name model joints; "
                         f"need at least 6 of {', '.join(JOINT_NAMES)} (or OpenPose names LHip, RKnee, ...)")
    T = len(raw.positions)
    joints = np.full((T, len(JOINT_NAMES), 3), np.nan)
    for i, joint in mapping.items():
        joints[:, JOINT_NAMES.index(joint)] = raw.positions[:, i]
    ip, il, ir = (JOINT_NAMES.index(n) for n in ("pelvis", "hip_l", "hip_r"))
    if "pelvis" not in mapping.values():
        joints[:, ip] = 0.5 * (joints[:, il] + joints[:, ir])
    name, M = choose_axes(joints.reshape(-1, 3), cameras, str(path))
    joints = joints @ M.T
    log.info("%s: %d frames; model joints from %s", path, T,
             ", ".join(f"{raw.names[i]}->{j}" for i, j in sorted(mapping.items(), key=lambda kv: kv[1])))
    return JointTrack(frames=np.arange(T), names=JOINT_NAMES, joints=joints)
