"""Independent numpy oracle of the fitness (tests and benchmarks only; slow).

Same definitions as ``swarmcap.fitness`` (see its docstring), computed per pixel in
float64: cones from ``swarmcap.world.kinematics.forward_kinematics``, disc centres from
``cv2.projectPoints``, coverage by testing every pixel centre of a dense grid against
"inside disc 1, inside disc 2, or inside the convex quadrilateral of the four outer
tangent points" (a point-in-convex-polygon test by cross products), edge samples at
the same points with the same bilinear lookup. The keypoint term f3 from the named
joints of ``forward_kinematics`` (not the kernels' sphere indices), projected by
``cv2.projectPoints``, depths from the camera's own transform. With ``config.occlusion``
the unpacked care mask ``Observation.care`` ``(V, H, W)`` masks the model raster for the
model area, and edge samples on hidden pixels (nearest pixel centre) leave the edge mean.
"""
from __future__ import annotations

import numpy as np

from ..world.body import Body
from ..world.cameras import CameraGroup
from ..world.kinematics import forward_kinematics
from ..world.pose import JOINT_INDEX

#: One disc inside the other when |c1 c2| <= |r1 - r2| + CONTAINED_EPS (px).
CONTAINED_EPS = 1e-4


def project_discs(cameras: CameraGroup, cones: np.ndarray, radii: np.ndarray, near_mm: float):
    """Discs of the end spheres of cones ``(N, 11, 2, 3)`` mm (radii ``(11, 2)`` mm).

    Returns centres ``(N, V, 22, 2)`` px, radii ``(N, V, 22)`` px (f_mean * r / z) and
    in-front flags ``(N, V, 22)`` (z - r >= near_mm).
    """
    n = cones.shape[0]
    pts = cones.reshape(-1, 3)
    r_mm = np.broadcast_to(radii.reshape(1, 22), (n, 22)).reshape(-1)
    centres, rad, front = [], [], []
    for cam in cameras:
        img, _ = cv2_project(pts, cam)
        z = cam.to_camera(pts)[:, 2]
        f = 0.5 * (cam.matrix[0, 0] + cam.matrix[1, 1])
        ok = z - r_mm >= near_mm
        centres.append(img.reshape(n, 22, 2))
        rad.append(np.where(ok, f * r_mm / np.where(ok, z, 1.0), 0.0).reshape(n, 22))
        front.append(ok.reshape(n, 22))
    return np.stack(centres, 1), np.stack(rad, 1), np.stack(front, 1)


def cv2_project(pts: np.ndarray, cam):
    import cv2

    img, jac = cv2.projectPoints(pts.reshape(-1, 1, 3).astype(np.float64), cam.rvec, cam.tvec, cam.matrix, cam.dist)
    return img.reshape(-1, 2), jac


def tangent_points(c1, r1, c2, r2):
    """The four outer tangent points ``(4, 2)`` (p1+, p2+, p2-, p1-) of two discs, or
    None when one disc contains the other."""
    c1, c2 = np.asarray(c1, float), np.asarray(c2, float)
    d = c2 - c1
    L = float(np.hypot(*d))
    if L <= abs(r1 - r2) + CONTAINED_EPS:
        return None
    # a tangent line {p : m.p = m.c1 + r1} touching both discs on the same side
    base = np.arctan2(d[1], d[0])
    phi = np.arccos((r1 - r2) / L)          # angle between the axis and the contact normal
    out = []
    for sgn in (1.0, -1.0):
        m = np.array([np.cos(base + sgn * phi), np.sin(base + sgn * phi)])
        out.append((c1 + r1 * m, c2 + r2 * m))
    (p1a, p2a), (p1b, p2b) = out
    return np.array([p1a, p2a, p2b, p1b])


def cone_mask(c1, r1, c2, r2, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Pixel centres ``(X, Y)`` (same shape) inside the convex hull of the two discs."""
    inside = (X - c1[0]) ** 2 + (Y - c1[1]) ** 2 <= r1 * r1
    inside |= (X - c2[0]) ** 2 + (Y - c2[1]) ** 2 <= r2 * r2
    quad = tangent_points(c1, r1, c2, r2)
    if quad is not None:
        u, w = quad[1] - quad[0], quad[2] - quad[0]
        orient = np.sign(u[0] * w[1] - u[1] * w[0])
        q = np.ones_like(inside)
        for i in range(4):
            a, b = quad[i], quad[(i + 1) % 4]
            q &= orient * ((b[0] - a[0]) * (Y - a[1]) - (b[1] - a[1]) * (X - a[0])) >= 0
        inside |= q
    return inside


def model_mask(centres: np.ndarray, radii: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Union ``(H, W)`` bool of the 11 cones; centres ``(22, 2)`` px, radii ``(22,)`` px."""
    H, W = shape
    mask = np.zeros((H, W), dtype=bool)
    for k in range(11):
        c1, c2 = centres[2 * k], centres[2 * k + 1]
        r1, r2 = radii[2 * k], radii[2 * k + 1]
        x0 = max(int(np.floor(min(c1[0] - r1, c2[0] - r2))), 0)
        x1 = min(int(np.floor(max(c1[0] + r1, c2[0] + r2))), W - 1)
        y0 = max(int(np.floor(min(c1[1] - r1, c2[1] - r2))), 0)
        y1 = min(int(np.floor(max(c1[1] + r1, c2[1] + r2))), H - 1)
        if x0 > x1 or y0 > y1:
            continue
        Y, X = np.mgrid[y0:y1 + 1, x0:x1 + 1].astype(np.float64)
        mask[y0:y1 + 1, x0:x1 + 1] |= cone_mask(c1, r1, c2, r2, X, Y)
    return mask


def edge_points(c1, r1, c2, r2, samples: int) -> np.ndarray:
    """The ``2 * samples`` edge sample points ``(2S, 2)`` of one projected cone."""
    quad = tangent_points(c1, r1, c2, r2)
    if quad is None:
        c, r = (np.asarray(c2, float), r2) if r2 > r1 else (np.asarray(c1, float), r1)
        ang = np.arange(2 * samples) * np.pi / samples
        return c + r * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    t = ((np.arange(samples) + 0.5) / samples)[:, None]
    a = quad[0] + (quad[1] - quad[0]) * t
    b = quad[3] + (quad[2] - quad[3]) * t
    return np.concatenate([a, b])


def edge_contribution(dt: np.ndarray, pts: np.ndarray, d_max: float) -> np.ndarray:
    """``max(0, 1 - d / d_max)`` at points ``(M, 2)`` of a distance map ``(H, W)``,
    bilinear; 0 for points off the image."""
    H, W = dt.shape
    x, y = pts[:, 0], pts[:, 1]
    on = (x >= 0) & (y >= 0) & (x <= W - 1) & (y <= H - 1)
    xs, ys = np.where(on, x, 0.0), np.where(on, y, 0.0)
    x0, y0 = np.floor(xs).astype(int), np.floor(ys).astype(int)
    x1, y1 = np.minimum(x0 + 1, W - 1), np.minimum(y0 + 1, H - 1)
    fx, fy = xs - x0, ys - y0
    d = ((dt[y0, x0] * (1 - fx) + dt[y0, x1] * fx) * (1 - fy) + (dt[y1, x0] * (1 - fx) + dt[y1, x1] * fx) * fy)
    return np.where(on, np.maximum(0.0, 1.0 - d / d_max), 0.0)


def visible_points(care: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """``(M,)`` bool: points ``(M, 2)`` off the image or nearest to a pixel centre whose
    care ``(H, W)`` is non-zero (ties at half pixels go to the higher index)."""
    H, W = care.shape
    x, y = pts[:, 0], pts[:, 1]
    on = (x >= 0) & (y >= 0) & (x <= W - 1) & (y <= H - 1)
    xi = np.clip(np.floor(np.where(on, x, 0.0) + 0.5), 0, W - 1).astype(int)
    yi = np.clip(np.floor(np.where(on, y, 0.0) + 0.5), 0, H - 1).astype(int)
    return ~on | (care[yi, xi] != 0)


def keypoint_points(joints: np.ndarray, keypoint_map) -> np.ndarray:
    """Model keypoints ``(N, J, 3)`` mm from named joints ``(N, 15, 3)``: joint + offset (toward - joint)."""
    a = joints[:, [JOINT_INDEX[j] for j in keypoint_map.joints]]
    b = joints[:, [JOINT_INDEX[j] for j in keypoint_map.toward]]
    return a + np.asarray(keypoint_map.offset)[None, :, None] * (b - a)


def oracle_keypoints(observation, cameras: CameraGroup, joints: np.ndarray, valid: np.ndarray, keypoint_map,
                     tol_mm, near_mm: float):
    """``(sum_j w_vj g_vj (N, V), W_v (V,), k_v (N, V), f3 (N,))`` of named joints ``(N, 15, 3)``
    (the definitions of ``swarmcap.fitness.host``); ``valid (N, V)`` the views' flags."""
    n, V = joints.shape[0], len(cameras)
    kp, w = observation.keypoints, observation.keypoint_weight
    J = len(keypoint_map)
    if kp is None:
        kp, w = np.zeros((V, J, 2)), np.zeros((V, J))
    pts = keypoint_points(joints, keypoint_map).reshape(-1, 3)
    tol = np.broadcast_to(np.asarray(tol_mm, float), (n, J)).reshape(-1)
    S = np.zeros((n, V))
    for v, cam in enumerate(cameras):
        img, _ = cv2_project(pts, cam)
        z = cam.to_camera(pts)[:, 2]
        f = 0.5 * (cam.matrix[0, 0] + cam.matrix[1, 1])
        sigma = f * tol / np.where(z > 0, z, 1.0)
        d2 = ((img.reshape(n, J, 2) - np.asarray(kp[v], float)[None]) ** 2).sum(axis=2)
        g = np.where((z - tol >= near_mm).reshape(n, J), 1.0 / (1.0 + d2 / sigma.reshape(n, J) ** 2), 0.0)
        S[:, v] = np.where(valid[:, v], (g * np.asarray(w[v], float)[None]).sum(axis=1), 0.0)
    Wv = np.asarray(w, float).sum(axis=1)
    has = Wv > 0
    k = np.full((n, V), np.nan)
    k[:, has] = S[:, has] / Wv[has]
    f3 = k[:, has].mean(axis=1) if has.any() else np.ones(n)
    return S, Wv, k, f3


def oracle_terms(observation, cameras: CameraGroup, poses: np.ndarray, body: Body, config, keypoint_map=None):
    """Per-view terms and scores of poses ``(N, D)``; ``cameras`` already at the
    observation's size. Returns a dict of ``(N, V)`` arrays (model_area, intersection,
    silhouette_area, edge, valid, keypoint_sum, keypoint), ``keypoint_weight_sum (V,)``,
    ``f1, f2, f3, scores (N,)``. ``keypoint_map`` None: the bundled one."""
    from ..vision.keypoints import KEYPOINTS

    keypoint_map = KEYPOINTS if keypoint_map is None else keypoint_map
    kin = forward_kinematics(poses, body)
    centres, radii, front = project_discs(cameras, kin.cones, kin.radii, config.near_mm)
    n, V = centres.shape[:2]
    H, W = observation.shape
    A = np.zeros((n, V)); I = np.zeros((n, V)); E = np.zeros((n, V))
    valid = front.all(axis=2)
    sil = observation.silhouette != 0
    occlusion = bool(getattr(config, "occlusion", False))
    care = observation.care if occlusion else None
    care = np.ones((V, H, W), bool) if care is None else care != 0
    for i in range(n):
        for v in range(V):
            if not valid[i, v]:
                continue
            m = model_mask(centres[i, v], radii[i, v], (H, W))
            A[i, v] = (m & care[v]).sum()
            I[i, v] = (m & sil[v]).sum()
            pts = np.concatenate([edge_points(centres[i, v, 2 * k], radii[i, v, 2 * k], centres[i, v, 2 * k + 1],
                                              radii[i, v, 2 * k + 1], config.samples) for k in range(11)])
            e = edge_contribution(observation.edge_distance[v].astype(np.float64), pts, config.d_max)
            seen = visible_points(care[v], pts)
            E[i, v] = e[seen].sum() / seen.sum() if seen.any() else 0.0
    As = np.broadcast_to(np.asarray(observation.silhouette_area, float), (n, V))
    o = np.where(valid, I / np.maximum(A, 1), 0.0)
    c = np.where(valid, I / np.maximum(As, 1), 0.0)
    f1 = np.mean((o + c) / 2, axis=1)
    f2 = np.mean(E, axis=1)
    tol = config.keypoint_tol_mm if config.keypoint_tol_mm is not None else keypoint_map.tol_mm
    S, Wv, k, f3 = oracle_keypoints(observation, cameras, kin.joints, valid, keypoint_map, tol, config.near_mm)
    scores = 1 - f1 ** config.w1 * f2 ** config.w2 * (f3 ** config.w3 if config.w3 > 0 else 1.0)
    return {"model_area": A, "intersection": I, "silhouette_area": As, "edge": E, "valid": valid,
            "keypoint_sum": S, "keypoint_weight_sum": Wv, "keypoint": k,
            "f1": f1, "f2": f2, "f3": f3, "scores": scores, "centres": centres, "radii": radii}


def render_silhouettes(cameras: CameraGroup, pose: np.ndarray, body: Body, near_mm: float = 100.0) -> np.ndarray:
    """Silhouettes ``(V, H, W)`` uint8 of one pose ``(D,)`` (cameras all the same size)."""
    kin = forward_kinematics(pose, body)
    centres, radii, _ = project_discs(cameras, kin.cones, kin.radii, near_mm)
    W, H = cameras[0].size
    return np.stack([model_mask(centres[0, v], radii[0, v], (H, W)) for v in range(len(cameras))]).astype(np.uint8)
