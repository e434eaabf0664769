"""2D keypoints for the fitness: BlazePose landmarks mapped to points of the body model.

``KEYPOINTS`` (from ``data/keypoints.toml``, documented there) lists the J = 12 model
keypoints: shoulders, elbows, wrists, hips, knees and ankles, each with its BlazePose
landmark index (33-landmark GHUM order; odd = the person's left), the model joint it is
compared with, an optional offset along a segment and a tolerance in mm.

``keypoint_targets(landmarks (V, 33, 2), visibility (V, 33), scale)`` turns BlazePose's
output (pixels of the full-size images) into the ``Observation``'s ``keypoints (V, J, 2)``
(pixels at the observation's scale) and ``keypoint_weight (V, J)`` (>= 0, 0 = missing).
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ..world.kinematics import CAPPED_DISTAL, PART_JOINTS
from ..world.pose import JOINT_INDEX, PART_NAMES

#: BlazePose GHUM's landmark count.
BLAZEPOSE_LANDMARKS = 33
#: At most this many keypoints fit the kernels' 16 vector lanes.
MAX_KEYPOINTS = 16


def joint_sphere(joint: str) -> int:
    """Index (0..21) of the kernels' end sphere centred on ``joint``: sphere 2k is the
    proximal end of part k (``PART_NAMES`` order), 2k + 1 the distal end; capped distal
    ends (torso, head) are not joint centres and are skipped."""
    for k, part in enumerate(PART_NAMES):
        prox, dist = PART_JOINTS[part]
        if prox == joint:
            return 2 * k
        if dist == joint and part not in CAPPED_DISTAL:
            return 2 * k + 1
    raise ValueError(f"joint {joint!r} is not the centre of any end sphere of the model")


@dataclass(frozen=True)
class KeypointMap:
    """The model keypoints, all tuples of length J: ``names``; ``landmarks`` (BlazePose
    index); ``joints`` and ``toward`` (``JOINT_NAMES``); ``offset`` (fraction of the
    segment joint -> toward; the point is ``joint + offset * (toward - joint)``);
    ``tol_mm`` (mm, > 0)."""

    names: tuple[str, ...]
    landmarks: tuple[int, ...]
    joints: tuple[str, ...]
    toward: tuple[str, ...]
    offset: tuple[float, ...]
    tol_mm: tuple[float, ...]

    def __len__(self) -> int:
        return len(self.names)

    def spheres(self) -> np.ndarray:
        """``(J, 2)`` int: the end spheres of ``joints`` and of ``toward``."""
        return np.array([[joint_sphere(a), joint_sphere(b)] for a, b in zip(self.joints, self.toward)], dtype=np.int32)


def load_keypoint_map(path: str | Path | None = None) -> KeypointMap:
    """A ``KeypointMap`` from a TOML file (default: the bundled ``data/keypoints.toml``)."""
    if path is None:
        text, where = resources.files("swarmcap").joinpath("data/keypoints.toml").read_text(), "data/keypoints.toml"
    else:
        text, where = Path(path).read_text(), str(path)
    try:
        entries = tomllib.loads(text).get("keypoint")
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{where}: {exc}") from None
    if not isinstance(entries, list) or not entries:
        raise ValueError(f"{where}: no [[keypoint]] tables")
    if len(entries) > MAX_KEYPOINTS:
        raise ValueError(f"{where}: {len(entries)} keypoints, at most {MAX_KEYPOINTS}")
    cols: dict[str, list] = {k: [] for k in ("names", "landmarks", "joints", "toward", "offset", "tol_mm")}
    for i, e in enumerate(entries):
        what = f"{where}: keypoint {i + 1} ({e.get('name', '?')!r})"
        unknown = set(e) - {"name", "landmark", "joint", "toward", "offset", "tol_mm"}
        if unknown:
            raise ValueError(f"{what}: unknown keys {sorted(unknown)}")
        lm = e.get("landmark")
        if not (isinstance(lm, int) and 0 <= lm < BLAZEPOSE_LANDMARKS):
            raise ValueError(f"{what}: landmark must be an int in [0, {BLAZEPOSE_LANDMARKS}), got {lm!r}")
        joint, toward = e.get("joint"), e.get("toward", e.get("joint"))
        for key, name in (("joint", joint), ("toward", toward)):
            if name not in JOINT_INDEX:
                raise ValueError(f"{what}: {key} {name!r} is not a model joint ({', '.join(JOINT_INDEX)})")
            joint_sphere(name)
        off, tol = e.get("offset", 0.0), e.get("tol_mm")
        if not (isinstance(off, (int, float)) and math.isfinite(off)):
            raise ValueError(f"{what}: offset must be a finite number, got {off!r}")
        if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0):
            raise ValueError(f"{what}: tol_mm must be a number > 0 (mm), got {tol!r}")
        cols["names"].append(str(e.get("name", joint)))
        cols["landmarks"].append(lm)
        cols["joints"].append(joint)
        cols["toward"].append(toward)
        cols["offset"].append(float(off))
        cols["tol_mm"].append(float(tol))
    if len(set(cols["landmarks"])) != len(entries):
        raise ValueError(f"{where}: a landmark is mapped twice")
    return KeypointMap(**{k: tuple(v) for k, v in cols.items()})


KEYPOINTS = load_keypoint_map()


def keypoint_targets(landmarks: np.ndarray, visibility: np.ndarray, scale: float = 1.0,
                     min_visibility: float = 0.5, keypoint_map: KeypointMap = KEYPOINTS):
    """The fitness's keypoint targets from BlazePose landmarks.

    landmarks: ``(V, 33, 2)`` pixels of the full-size images (x, y; NaN = none);
    visibility: ``(V, 33)`` in [0, 1]; scale: the observation's scale (0.25 for 1/4).
    Returns ``keypoints (V, J, 2)`` float32 pixels at ``scale`` and ``keypoint_weight
    (V, J)`` float32: the visibility, 0 where it is below ``min_visibility`` or the
    landmark is not finite.
    """
    lm = np.asarray(landmarks, dtype=np.float64)
    vis = np.asarray(visibility, dtype=np.float64)
    if lm.ndim != 3 or lm.shape[1:] != (BLAZEPOSE_LANDMARKS, 2):
        raise ValueError(f"landmarks must be (V, {BLAZEPOSE_LANDMARKS}, 2) pixels, got {lm.shape}")
    if vis.shape != lm.shape[:2]:
        raise ValueError(f"visibility must be (V, {BLAZEPOSE_LANDMARKS}) = {lm.shape[:2]}, got {vis.shape}")
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be > 0, got {scale!r}")
    idx = np.asarray(keypoint_map.landmarks)
    pts = lm[:, idx] * scale
    w = np.clip(np.nan_to_num(vis[:, idx], nan=0.0), 0.0, 1.0)
    ok = np.isfinite(pts).all(axis=2) & (w >= min_visibility)
    w = np.where(ok, w, 0.0)
    pts = np.where(ok[..., None], pts, 0.0)
    return pts.astype(np.float32), w.astype(np.float32)
