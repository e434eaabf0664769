"""Pictures of the model: the cones over each camera's image, and images tiled into one (OpenCV).
Plots are in ``swarmcap.app.plots`` (matplotlib)."""
from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np

from ..world.body import Body
from ..world.cameras import CameraGroup
from ..world.kinematics import forward_kinematics
from ..world.pose import PART_NAMES

PART_COLOURS = {  # BGR
    "pelvis": (0, 200, 255), "torso": (0, 160, 255), "head": (0, 230, 230),
    "upper_arm_l": (255, 120, 0), "forearm_l": (255, 200, 0), "thigh_l": (255, 0, 120), "shin_l": (255, 0, 220),
    "upper_arm_r": (0, 120, 255), "forearm_r": (0, 60, 200), "thigh_r": (60, 220, 0), "shin_r": (0, 255, 120),
}


def _hull(c1, r1, c2, r2) -> np.ndarray:
    """Outline points of the convex hull of two discs (pixels)."""
    d = c2 - c1
    L = float(np.hypot(*d))
    angles = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    if L <= abs(r1 - r2) + 1e-6:
        c, r = (c1, r1) if r1 >= r2 else (c2, r2)
        return c + r * np.stack([np.cos(angles), np.sin(angles)], 1)
    pts = np.concatenate([c1 + r1 * np.stack([np.cos(angles), np.sin(angles)], 1),
                          c2 + r2 * np.stack([np.cos(angles), np.sin(angles)], 1)])
    return cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2)


def overlay(images: Sequence[np.ndarray], cameras: CameraGroup, body: Body, pose: np.ndarray,
            alpha: float = 0.45, colour: tuple[int, int, int] | None = None) -> list[np.ndarray]:
    """The cone model of ``pose`` drawn over each camera's image (same sizes as the cameras);
    parts in ``PART_COLOURS``, or all in ``colour`` (BGR) when given."""
    return overlay_models(images, cameras, [(body, pose, colour)], alpha)


def overlay_models(images: Sequence[np.ndarray], cameras: CameraGroup,
                   models: Sequence[tuple[Body, np.ndarray, tuple[int, int, int] | None]],
                   alpha: float = 0.45) -> list[np.ndarray]:
    """Several cone models drawn over each camera's image, the parts of all of them from far
    to near: ``models`` as ``(body, pose (27,), colour BGR or None for PART_COLOURS)``."""
    parts = []          # (ends (P, 2, 3) mm, radii (P, 2) mm, colours)
    for body, pose, colour in models:
        k = forward_kinematics(pose, body)
        cols = [PART_COLOURS[n] if colour is None else tuple(int(c) for c in colour) for n in PART_NAMES]
        parts.append((k.cones[0].reshape(-1, 3), k.radii, cols))
    out = []
    for cam, img in zip(cameras, images):
        canvas = img.copy() if img.ndim == 3 else cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        layer = canvas.copy()
        f = float(np.mean(np.diag(cam.matrix)[:2]))
        drawn = []
        for ends, radii, cols in parts:
            uv = cam.project(ends).reshape(-1, 2, 2)
            depth = cam.to_camera(ends)[:, 2].reshape(-1, 2)
            drawn += [(float(depth[p].mean()), uv[p], depth[p], radii[p], cols[p]) for p in range(len(cols))]
        for _, uv, depth, radii, colour in sorted(drawn, key=lambda d: -d[0]):   # far parts first
            if np.any(depth <= 1):
                continue
            r = f * radii / depth
            hull = _hull(uv[0], r[0], uv[1], r[1])
            cv2.fillConvexPoly(layer, np.round(hull * 16).astype(np.int32), colour, cv2.LINE_AA, shift=4)
            cv2.polylines(canvas, [np.round(hull * 16).astype(np.int32)], True, colour, 1, cv2.LINE_AA, shift=4)
        out.append(cv2.addWeighted(layer, alpha, canvas, 1 - alpha, 0))
    return out


def mosaic(images: Sequence[np.ndarray], columns: int = 2) -> np.ndarray:
    """Images of equal size tiled into a grid."""
    rows = [images[i:i + columns] for i in range(0, len(images), columns)]
    h, w = images[0].shape[:2]
    blank = np.zeros_like(images[0])
    return np.vstack([np.hstack(list(r) + [blank] * (columns - len(r))) for r in rows])
