"""Small synthetic scenes for tests and benchmarks: a corner rig, and observations
rendered from the cone model itself (so that the true pose scores best by construction).

``corner_cameras(width, height)``: four cameras at the corners of a room;
``model_observation(cameras, scale, pose, body)``: an ``Observation`` of the model's own
silhouettes; ``perturbed_poses(pose, n)``: noisy copies of a pose.
"""
from __future__ import annotations

import cv2
import numpy as np

from ..world.cameras import Camera, CameraGroup
from ..world.pose import LAYOUT


def corner_cameras(width: int = 1920, height: int = 1080, distance: float = 3500.0, height_mm: float = 2500.0,
                   target=(0.0, 0.0, 950.0), distortion: bool = True) -> CameraGroup:
    """Four cameras ``height_mm`` high at the corners of a room, ``distance`` mm from the
    centre horizontally, looking at ``target`` (mm); mild, slightly different lens
    distortion; a 60 degree horizontal field of view."""
    focal = width / 2 / np.tan(np.radians(30.0))
    cams = []
    for i, ang in enumerate((45.0, 135.0, 225.0, 315.0)):
        a = np.radians(ang)
        eye = (distance * np.cos(a), distance * np.sin(a), height_mm)
        dist = (-0.08 + 0.01 * i, 0.02, 0.0005 * (i - 1.5), -0.0003 * i, 0.0) if distortion else (0, 0, 0, 0, 0)
        cams.append(Camera.looking_at(f"cam{i + 1}", (width, height), eye, target, focal, dist))
    return CameraGroup(cams)


def model_observation(cameras_full: CameraGroup, scale: float, pose: np.ndarray, body, dilate: int = 3):
    """An ``Observation`` at ``scale``: the pose's own cone silhouettes (numpy oracle
    renderer), dilated by ``dilate`` px, and the distance transform of their Canny edges."""
    from ..fitness.oracle import render_silhouettes
    from ..vision.observation import Observation

    cams = cameras_full.scaled(scale)
    sil = render_silhouettes(cams, pose, body)
    if dilate:
        kernel = np.ones((dilate, dilate), np.uint8)
        sil = np.stack([cv2.dilate(s, kernel) for s in sil])
    edt = np.stack([cv2.distanceTransform(255 - cv2.Canny(s * 255, 50, 150), cv2.DIST_L2, 3) for s in sil])
    return Observation.from_arrays(sil, edt, cams, scale)


def perturbed_poses(pose: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """``n`` poses ``(n, D)``: ``pose`` plus Gaussian noise (100 mm, 0.15 rad), clipped."""
    rng = np.random.default_rng(seed)
    sigma = np.r_[[100.0, 100.0, 50.0], np.full(LAYOUT.size - 3, 0.15)]
    return LAYOUT.clip(pose + rng.normal(size=(n, LAYOUT.size)) * sigma)
