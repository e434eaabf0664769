"""The body model's silhouettes drawn into images, for the per-frame path.

Each of the 11 parts is the convex hull of its two end spheres' projected discs (the
shape the kernels score, ``swarmcap.fitness``): two filled discs and the tangent
trapezoid between them, drawn with OpenCV's filled circles and convex polygons at 1/16
pixel precision. Used where a whole body's pixels are needed once per frame (the other
people's bodies when several are tracked, the person cut out of the plates); the
per-pixel numpy reference is ``swarmcap.fitness.oracle.render_silhouettes`` (tests only),
which it agrees with up to the pixels its outline crosses.
"""
from __future__ import annotations

import cv2
import numpy as np

from ..world.body import Body
from ..world.cameras import CameraGroup
from ..world.kinematics import forward_kinematics

#: OpenCV's fixed-point drawing: coordinates times 2**SHIFT
SHIFT = 4
_ONE = 1 << SHIFT


def _tangent_quads(c1: np.ndarray, r1: np.ndarray, c2: np.ndarray, r2: np.ndarray):
    """The outer tangent points ``(K, 4, 2)`` px of K disc pairs (centres ``(K, 2)``, radii
    ``(K,)``) and which pairs have them ``(K,)`` (not where one disc contains the other)."""
    d = c2 - c1
    L = np.hypot(d[:, 0], d[:, 1])
    ok = L > np.abs(r1 - r2) + 1e-4
    base = np.arctan2(d[:, 1], d[:, 0])
    phi = np.arccos(np.clip((r1 - r2) / np.where(ok, L, 1.0), -1.0, 1.0))
    quads = np.empty((len(c1), 4, 2))
    for k, sgn in ((0, 1.0), (1, -1.0)):
        m = np.stack([np.cos(base + sgn * phi), np.sin(base + sgn * phi)], axis=1)
        quads[:, 0 if k == 0 else 3] = c1 + r1[:, None] * m
        quads[:, 1 if k == 0 else 2] = c2 + r2[:, None] * m
    return quads, ok


def model_silhouettes(cameras: CameraGroup, pose: np.ndarray, body: Body, near_mm: float = 100.0,
                      kinematics=None) -> np.ndarray:
    """Silhouettes ``(V, H, W)`` bool of one pose ``(D,)`` (mm, radians) in ``cameras`` (all
    of one size, the working scale). Parts whose end spheres come nearer a camera than
    ``near_mm`` are left out of that view, as in the kernels. ``kinematics``: the pose's
    ``forward_kinematics`` when the caller has it already."""
    kin = kinematics if kinematics is not None else forward_kinematics(np.asarray(pose, float), body)
    ends = kin.cones[0].reshape(-1, 3)                  # (22, 3) mm: part k's ends are 2k, 2k+1
    r_mm = np.asarray(kin.radii, float).reshape(-1)     # (22,)
    W, H = cameras[0].size
    out = np.zeros((len(cameras), H, W), np.uint8)
    for v, cam in enumerate(cameras):
        z = cam.to_camera(ends)[:, 2]
        front = z - r_mm >= near_mm
        centres = np.clip(cam.project(ends), -1e5, 1e5)      # in range of OpenCV's fixed point
        f = 0.5 * (cam.matrix[0, 0] + cam.matrix[1, 1])
        radii = np.where(front, f * r_mm / np.where(front, z, 1.0), 0.0)
        # OpenCV fills every pixel its outline touches; half a pixel less radius makes that
        # the pixels whose centres lie inside, as the kernels and the reference count them
        radii = np.maximum(radii - 0.5, 0.0)
        c1, c2, r1, r2 = centres[0::2], centres[1::2], radii[0::2], radii[1::2]
        quads, has_quad = _tangent_quads(c1, r1, c2, r2)
        seen = front[0::2] & front[1::2]
        # fixed point for OpenCV, rounded half to even as Python's round()
        fc = np.round(centres * _ONE).astype(np.int64).tolist()
        fr = np.round(radii * _ONE).astype(np.int64).tolist()
        fq = np.round(quads * _ONE).astype(np.int32)
        view = out[v]
        for k in np.flatnonzero(seen).tolist():
            for s in (2 * k, 2 * k + 1):
                cv2.circle(view, fc[s], fr[s], 1, -1, cv2.LINE_8, SHIFT)
            if has_quad[k]:
                cv2.fillConvexPoly(view, fq[k], 1, cv2.LINE_8, SHIFT)
    return out.astype(bool)
