"""Starting from the person's landmarks: placement, body and pose from one frame.

With learned evidence, a start needs no search over headings: BlazePose tells the
person's front from their back and their left from their right in every view.

1. **Where**: the visual hull of the frame's silhouettes (``auto_init.find_hull``); its
   box, projected into each view, gives an upright crop around the person.
2. **Landmarks**: BlazePose on those crops, then again on crops placed by the first
   landmarks' hips and shoulders (as MediaPipe tracks), in every view.
3. **3D**: the 12 limb landmarks triangulated from the views that see them
   (``swarmcap.world.triangulate``: the largest subset of views that agree), with the
   views whose left and right BlazePose swapped found and swapped back.
4. **Body and pose**: the default body scaled by the median ratio of the triangulated
   limbs (thigh, shin, upper arm, forearm) to its own, those limbs and the trunk fitted to
   the triangulated joints (the shoulder and hip widths are left to the silhouettes:
   BlazePose marks them on the body's outline), then inverse kinematics to them.

``None`` (with the reason) when the hull or too few joints are found: the caller falls
back to the search of ``swarmcap.start.auto_init``.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..vision.carving import VoxelGrid
from ..vision.crops import Crop
from ..vision.keypoints import keypoint_targets
from ..vision.person import MIRROR_INDEX
from ..world.body import Body, default_body, fit_body
from ..world.ik import inverse_kinematics
from ..world.pose import JOINT_INDEX, JOINT_NAMES
from ..world.triangulate import triangulate
from .auto_init import find_hull, scaled_body

log = logging.getLogger(__name__)

#: Body lengths not taken from the landmarks.
WIDTHS = ("hip_half_width", "shoulder_half_width")
#: Fewest of the 12 limb joints triangulated for a start.
MIN_JOINTS = 9
#: Reprojection error (px at the working scale) above which a view's landmark is left out.
MAX_ERROR_PX = 12.0
_HIPS, _SHOULDERS = (23, 24), (11, 12)


@dataclass(frozen=True)
class LandmarkStart:
    """``pose`` ``(D,)``, ``body``, the triangulated ``joints`` ``(15, 3)`` mm (NaN where not
    found) and the report for ``summary.json``."""

    pose: np.ndarray
    body: Body
    joints: np.ndarray
    report: dict


def hull_crops(cameras, hull) -> list[Crop | None]:
    """Upright crops around the hull's box projected into each camera (None where it is
    behind the camera)."""
    lo, hi = hull.points.min(axis=0) - hull.voxel, hull.points.max(axis=0) + hull.voxel
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    out: list[Crop | None] = []
    for cam in cameras:
        if np.any(cam.to_camera(corners)[:, 2] <= 1.0):
            out.append(None)
            continue
        px = cam.project(corners)
        (x0, y0), (x1, y1) = px.min(axis=0), px.max(axis=0)
        out.append(Crop.from_box(x0, y0, x1, y1))
    return out


def refined_crops(frame, previous: list[Crop | None]) -> list[Crop | None]:
    """Crops placed by each found view's hips and shoulders (else the previous crop)."""
    out = []
    for view, crop in zip(frame.views, previous):
        if view.ok:
            try:
                out.append(Crop.from_joints(view.landmarks[list(_HIPS)], view.landmarks[list(_SHOULDERS)]))
                continue
            except ValueError:
                pass
        out.append(crop)
    return out


def joints_from_keypoints(points: np.ndarray, keypoint_map) -> np.ndarray:
    """Model joints ``(15, 3)`` mm (NaN where unknown) from 3D keypoints ``(J, 3)``: a keypoint
    with an offset lies at ``P = A + t (T - A)`` on the segment from its joint ``A`` to
    ``T``, so ``A = (P - t T) / (1 - t)`` where ``T`` is known too."""
    joints = np.full((len(JOINT_NAMES), 3), np.nan)
    names = list(keypoint_map.joints)
    for j, name in enumerate(names):
        if keypoint_map.offset[j] == 0.0:
            joints[JOINT_INDEX[name]] = points[j]
    for j, name in enumerate(names):
        t = keypoint_map.offset[j]
        toward = keypoint_map.toward[j]
        if t != 0.0 and t != 1.0:
            T = joints[JOINT_INDEX[toward]]
            joints[JOINT_INDEX[name]] = (points[j] - t * T) / (1.0 - t)
    return joints


def _triangulate_flags(cameras, views, flags, keypoint_map):
    lm = np.stack([v.landmarks[MIRROR_INDEX] if f else v.landmarks for v, f in zip(views, flags)])
    vis = np.stack([v.visibility[MIRROR_INDEX] if f else v.visibility for v, f in zip(views, flags)])
    kp, w = keypoint_targets(lm, vis, scale=1.0, keypoint_map=keypoint_map)
    tri = triangulate(cameras, kp.astype(np.float64), w, max_error_px=MAX_ERROR_PX)
    nose = triangulate(cameras, lm[:, :1], vis[:, :1] * (vis[:, :1] >= 0.5), max_error_px=MAX_ERROR_PX)
    return tri, nose.points[0]


def _facing_forward(points: np.ndarray, nose: np.ndarray, keypoint_map) -> bool | None:
    """Whether the nose lies in front of the shoulders for the left/right labels given
    (None when the shoulders or nose are missing): a skeleton with every side swapped is the
    person's mirror image, and its nose falls behind."""
    names = list(keypoint_map.names)
    if "shoulder_l" not in names or "shoulder_r" not in names or not np.all(np.isfinite(nose)):
        return None
    sl, sr = points[names.index("shoulder_l")], points[names.index("shoulder_r")]
    if not (np.all(np.isfinite(sl)) and np.all(np.isfinite(sr))):
        return None
    forward = np.cross(sl - sr, [0.0, 0.0, 1.0])
    return bool((nose - (sl + sr) / 2) @ forward > 0)


def triangulated_joints(cameras, frame, keypoint_map) -> tuple[np.ndarray, np.ndarray, list[bool]]:
    """Model joints ``(15, 3)`` mm (NaN where not triangulated) from a ``PersonFrame`` whose
    landmarks are in the pixels of ``cameras``, the views used ``(V, J)`` and which views'
    left and right were swapped. BlazePose now and then swaps every side of a person in one
    view: the swaps kept are those under which the most landmarks agree across views, and
    the nose (in front of the shoulders) settles left against right."""
    from itertools import product

    views = frame.views
    best = None
    for rest in product((False, True), repeat=len(views) - 1):
        flags = (False, *rest)
        tri, nose = _triangulate_flags(cameras, views, flags, keypoint_map)
        agree = int(tri.used.sum())
        err = float(np.nansum(tri.error))
        if best is None or (agree, -err) > (best[0], -best[1]):
            best = (agree, err, flags, tri, nose)
    _, _, flags, tri, nose = best
    if _facing_forward(tri.points, nose, keypoint_map) is False:
        flags = tuple(not f for f in flags)
        tri, nose = _triangulate_flags(cameras, views, flags, keypoint_map)
    return joints_from_keypoints(tri.points, keypoint_map), tri.used, list(flags)


def _neck(named: dict, base: Body) -> np.ndarray | None:
    """The model's neck joint from triangulated hips and shoulders: the shoulders hang
    ``shoulder_drop`` below it, along the mid-hip to mid-shoulder line (BlazePose marks no
    neck; without it the trunk would keep the default body's length)."""
    need = ("hip_l", "hip_r", "shoulder_l", "shoulder_r")
    if not all(k in named for k in need):
        return None
    hip = (named["hip_l"] + named["hip_r"]) / 2
    mid = (named["shoulder_l"] + named["shoulder_r"]) / 2
    up = mid - hip
    length = float(np.linalg.norm(up))
    if length < 1.0:
        return None
    return mid + up / length * base.lengths["shoulder_drop"]


def landmark_start(tracker, images, observation, body: Body | None = None) -> LandmarkStart | str:
    """A start from one frame's ``images`` (working scale) and ``observation`` (for the
    hull), with the tracker's person models; the reason as a string when there is none."""
    init = tracker.config.init
    cams = observation.cameras
    grid = VoxelGrid.around_cameras(cams, voxel=max(init.voxel, 60.0))
    hull = find_hull(grid, observation, init.min_volume)
    if hull is None:
        return "no person-sized blob in the visual hull"
    person = tracker.person
    crops = hull_crops(cams, hull)
    first = person.observe_crops(images, crops)
    if first.found.sum() < 2:
        return f"the person found in {int(first.found.sum())} of {len(cams)} views"
    frame = person.observe_crops(images, refined_crops(first, crops))
    joints, used, swapped = triangulated_joints(cams, frame, person.keypoint_map)
    found = int(np.isfinite(joints[:, 0]).sum())
    if found < MIN_JOINTS:
        return f"{found} of {len(person.keypoint_map)} limb joints triangulated (at least {MIN_JOINTS} needed)"
    source = "given"
    if body is None:
        named = {n: joints[i] for i, n in enumerate(JOINT_NAMES) if np.isfinite(joints[i, 0])}
        limbs = fit_body(named)
        base = default_body()
        ratios = [limbs.lengths[k] / base.lengths[k] for k in ("thigh", "shin", "upper_arm", "forearm")]
        scale = float(np.median(ratios))
        base = scaled_body(base.height * scale)
        neck = _neck(named, base)
        if neck is not None:       # the trunk's length from the hips and shoulders
            named["neck"] = neck
        fitted = fit_body(named, base=base)
        # BlazePose's hips and shoulders lie outside the joints: the widths stay the scaled
        # default's (the silhouettes fit them later, swarmcap.start.shape)
        body = fitted.with_lengths(**{k: base.lengths[k] for k in WIDTHS}).rounded()
        source = (f"limbs and trunk fitted to the triangulated landmarks, the default body scaled by their median "
                  f"ratio to its limbs ({scale:.3f})")
    pose = inverse_kinematics(joints, body)
    report = {"method": "landmarks", "hull_height_mm": float(hull.height), "joints_found": found,
              "views_found": [bool(v) for v in frame.found],
              "views_swapped": swapped,
              "views_per_joint": {n: int(used[:, j].sum()) for j, n in enumerate(person.keypoint_map.names)},
              "presence": [float(v.presence) for v in frame.views], "body": source}
    log.info("started from the landmarks: %d joints in %d views", found, int(frame.found.sum()))
    return LandmarkStart(pose=pose, body=body, joints=joints, report=report)
