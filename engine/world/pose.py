"""The pose vector: layout, units and joint limits of the 11-cone body model.

The layout is data (``data/pose_layout.toml``); this module turns it into arrays.
A pose is a float vector ``(D,)`` with ``D = 27``: root position (mm), root
orientation (yaw, pitch, roll; radians) and 21 joint angles (radians).
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources

import numpy as np

#: Named 3D joints produced by forward kinematics, in this order.
JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "hip_l", "hip_r", "knee_l", "knee_r", "ankle_l", "ankle_r",
    "neck", "head_top", "shoulder_l", "shoulder_r", "elbow_l", "elbow_r",
    "wrist_l", "wrist_r",
)
JOINT_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}

#: The 11 truncated cones and the joints at their two ends (proximal, distal).
#: The pelvis and torso run through the waist, which is not a named joint (-1).
PART_NAMES: tuple[str, ...] = (
    "pelvis", "torso", "head", "upper_arm_l", "upper_arm_r", "forearm_l",
    "forearm_r", "thigh_l", "thigh_r", "shin_l", "shin_r",
)
PART_INDEX = {name: i for i, name in enumerate(PART_NAMES)}


@dataclass(frozen=True)
class PoseLayout:
    """Degrees of freedom of the pose vector, read from ``pose_layout.toml``.

    Attributes are arrays of length D: ``names``, ``parts``, ``axes`` ("tx",
    "ty", "tz", "x", "y", "z"), ``signs`` (+1/-1 mirror), ``lower``/``upper``
    limits and ``rest`` values (mm or radians).
    """

    names: tuple[str, ...]
    parts: tuple[str, ...]
    axes: tuple[str, ...]
    signs: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    rest: np.ndarray

    @property
    def size(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no degree of freedom named {name!r}; known: {', '.join(self.names)}") from None

    @property
    def periodic(self) -> np.ndarray:
        """``(D,)`` bool: the dimensions the swarm neither clips nor wraps (the root yaw)."""
        return np.array([n == "root_yaw" for n in self.names])

    def clip(self, poses: np.ndarray) -> np.ndarray:
        """Poses ``(..., D)`` clipped to the joint limits (a new array)."""
        return np.clip(poses, self.lower, self.upper)

    def within(self, poses: np.ndarray) -> np.ndarray:
        """Which poses ``(..., D)`` lie inside the joint limits (``(...)`` bool; NaN is outside)."""
        p = np.asarray(poses, dtype=np.float64)
        return np.all((p >= self.lower) & (p <= self.upper), axis=-1)

    def check(self, poses: np.ndarray, what: str = "poses") -> np.ndarray:
        """Validate ``(N, D)`` or ``(D,)`` poses; returns a float64 ``(N, D)`` array."""
        arr = np.asarray(poses, dtype=np.float64)
        if arr.ndim == 1:
            arr = arr[None]
        if arr.ndim != 2 or arr.shape[1] != self.size:
            raise ValueError(f"{what} must have shape (N, {self.size}) or ({self.size},), got {np.shape(poses)}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{what} contain non-finite values")
        return arr


def load_layout() -> PoseLayout:
    text = resources.files("swarmcap").joinpath("data/pose_layout.toml").read_text()
    rows = tomllib.loads(text)["dofs"]
    return PoseLayout(
        names=tuple(r[0] for r in rows),
        parts=tuple(r[1] for r in rows),
        axes=tuple(r[2] for r in rows),
        signs=np.array([r[3] for r in rows], dtype=np.float64),
        lower=np.array([r[4] for r in rows], dtype=np.float64),
        upper=np.array([r[5] for r in rows], dtype=np.float64),
        rest=np.array([r[6] for r in rows], dtype=np.float64),
    )


LAYOUT = load_layout()
POSE_SIZE = LAYOUT.size
