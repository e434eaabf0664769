"""Accuracy measures: mean 3D joint error in mm, as the paper reports it."""
from __future__ import annotations

import numpy as np


def joint_errors(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Per-joint Euclidean errors ``(T, J)`` mm; NaN where either side lacks the joint.

    estimate, truth: ``(T, J, 3)`` mm (NaN marks a missing joint).
    """
    est, gt = np.asarray(estimate, float), np.asarray(truth, float)
    if est.shape != gt.shape or est.ndim != 3 or est.shape[-1] != 3:
        raise ValueError(f"estimate and truth must both be (T, J, 3), got {est.shape} and {gt.shape}")
    return np.linalg.norm(est - gt, axis=-1)


def frame_errors(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Mean error per frame ``(T,)`` mm over the joints present in both (NaN if none)."""
    e = joint_errors(estimate, truth)
    counts = np.sum(np.isfinite(e), axis=1)
    with np.errstate(invalid="ignore"):
        return np.where(counts > 0, np.nansum(e, axis=1) / np.maximum(counts, 1), np.nan)


#: The 12 limb joints a recording's reference is scored on (its landmarks sit on these;
#: the pelvis, neck and head top are placed differently by each keypoint layout).
LIMB_JOINTS: tuple[str, ...] = ("hip_l", "hip_r", "knee_l", "knee_r", "ankle_l", "ankle_r", "shoulder_l",
                                "shoulder_r", "elbow_l", "elbow_r", "wrist_l", "wrist_r")


def limb_errors(estimate: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Per-limb-joint errors ``(T, 12)`` mm, in ``LIMB_JOINTS`` order, over the first
    ``T = min`` frames of both. estimate, reference: ``(T, 15, 3)`` mm in ``JOINT_NAMES`` order."""
    from ..world.pose import JOINT_INDEX

    est, ref = np.asarray(estimate, float), np.asarray(reference, float)
    if est.ndim != 3 or ref.ndim != 3 or est.shape[1:] != (len(JOINT_INDEX), 3) or ref.shape[1:] != est.shape[1:]:
        raise ValueError(f"estimate and reference must both be (T, {len(JOINT_INDEX)}, 3), got {est.shape} "
                         f"and {ref.shape}")
    n = min(len(est), len(ref))
    idx = [JOINT_INDEX[name] for name in LIMB_JOINTS]
    return np.linalg.norm(est[:n][:, idx] - ref[:n][:, idx], axis=-1)


def summarize(errors: np.ndarray) -> dict:
    """Mean, std, max of per-frame errors (mm), ignoring NaN frames."""
    e = np.asarray(errors, float)
    e = e[np.isfinite(e)]
    if e.size == 0:
        return {"mean_mm": None, "std_mm": None, "max_mm": None, "frames": 0}
    return {"mean_mm": float(e.mean()), "std_mm": float(e.std()), "max_mm": float(e.max()), "frames": int(e.size)}


#: The skeleton's segments (joint name pairs) whose axis points must lie on the person's
#: silhouette: trunk, head, upper and lower arms and legs (bodytrack's 10 cones).
LIMB_SEGMENTS: tuple[tuple[str, str], ...] = (
    ("pelvis", "neck"), ("neck", "head_top"),
    ("shoulder_l", "elbow_l"), ("elbow_l", "wrist_l"), ("shoulder_r", "elbow_r"), ("elbow_r", "wrist_r"),
    ("hip_l", "knee_l"), ("knee_l", "ankle_l"), ("hip_r", "knee_r"), ("knee_r", "ankle_r"),
)


def limb_points_inside(cameras, masks, joints: np.ndarray, segments=LIMB_SEGMENTS, samples: int = 10) -> np.ndarray:
    """Fraction of each segment's axis points that project onto each view's mask, ``(V, S)``.

    cameras: a ``CameraGroup`` of the masks' size; masks: ``V`` arrays ``(H, W)``, non-zero
    on the person; joints: ``(15, 3)`` mm in ``JOINT_NAMES`` order. Each segment is sampled
    at ``samples`` points at the centres of equal steps between its two joints (the end
    joints themselves, e.g. the head top on the outline, are not sampled). A point behind
    the camera or outside the image counts as outside. NaN for a segment with a missing joint.
    """
    from ..world.pose import JOINT_INDEX

    J = np.asarray(joints, dtype=np.float64)
    if J.shape != (len(JOINT_INDEX), 3):
        raise ValueError(f"joints must have shape ({len(JOINT_INDEX)}, 3), got {J.shape}")
    if len(masks) != len(cameras):
        raise ValueError(f"{len(masks)} masks for {len(cameras)} cameras")
    t = (np.arange(samples) + 0.5) / samples
    a = np.array([J[JOINT_INDEX[p]] for p, _ in segments])
    b = np.array([J[JOINT_INDEX[q]] for _, q in segments])
    points = a[:, None] * (1 - t[None, :, None]) + b[:, None] * t[None, :, None]   # (S, n, 3)
    missing = ~np.all(np.isfinite(points.reshape(len(segments), -1)), axis=1)
    flat = np.where(np.isfinite(points), points, 0.0).reshape(-1, 3)
    out = np.empty((len(cameras), len(segments)))
    for v, (cam, mask) in enumerate(zip(cameras, masks)):
        m = np.asarray(mask)
        if (m.shape[1], m.shape[0]) != cam.size:
            raise ValueError(f"mask of camera {cam.name!r} is {m.shape[1]}x{m.shape[0]}, camera is {cam.size[0]}x{cam.size[1]}")
        proj = cam.project(flat)
        proj = np.where(np.isfinite(proj), np.clip(proj, -1.0, 1e6), -1.0)
        uv = np.round(proj).astype(np.int64)
        ok = (cam.to_camera(flat)[:, 2] > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < m.shape[1]) & (uv[:, 1] >= 0) & (uv[:, 1] < m.shape[0])
        inside = np.zeros(len(flat), dtype=bool)
        inside[ok] = m[uv[ok, 1], uv[ok, 0]] > 0
        out[v] = inside.reshape(len(segments), samples).mean(axis=1)
    out[:, missing] = np.nan
    return out
