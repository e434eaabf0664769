"""The keypoint term f3: the landmark map, the targets, and the kernels against the numpy oracle."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from swarmcap.fitness.host import Fitness, FitnessConfig
from swarmcap.fitness.oracle import oracle_terms, render_silhouettes
from swarmcap.lab.model_scenes import corner_cameras
from swarmcap.vision.keypoints import (KEYPOINTS, KeypointMap, joint_sphere, keypoint_targets, load_keypoint_map)
from swarmcap.vision.observation import Observation
from swarmcap.world.body import default_body
from swarmcap.world.kinematics import forward_kinematics, rest_pose
from swarmcap.world.pose import JOINT_INDEX, LAYOUT

BODY = default_body()
SIGMA = np.r_[[100.0, 100.0, 50.0], np.full(LAYOUT.size - 3, 0.15)]
J = len(KEYPOINTS)


def random_poses(center, n, seed, scale=1.0):
    rng = np.random.default_rng(seed)
    return LAYOUT.clip(center + rng.normal(size=(n, LAYOUT.size)) * SIGMA * scale)


def project_joints(cameras, joints: np.ndarray, names) -> np.ndarray:
    """Pixels ``(V, J, 2)`` of the named joints ``(15, 3)`` by cv2.projectPoints."""
    P = joints[[JOINT_INDEX[n] for n in names]]
    return np.stack([cv2.projectPoints(P, c.rvec, c.tvec, c.matrix, c.dist)[0].reshape(-1, 2) for c in cameras])


@pytest.fixture(scope="module")
def scene():
    """Cameras (640x360), a known pose, its silhouettes at 1/2 scale, and keypoint targets:
    the pose's joints projected, 0.5 px of noise, some weights below 1 and some 0."""
    cams = corner_cameras(640, 360)
    pose = rest_pose(BODY)
    pose[LAYOUT.index("shoulder_l_abd")] = 0.6
    pose[LAYOUT.index("elbow_r")] = 1.0
    pose[LAYOUT.index("hip_l_flex")] = 0.4
    scaled = cams.scaled(0.5)
    sil = render_silhouettes(scaled, pose, BODY)
    edt = np.stack([cv2.distanceTransform(255 - cv2.Canny(s * 255, 50, 150), cv2.DIST_L2, 3) for s in sil])
    rng = np.random.default_rng(4)
    joints = forward_kinematics(pose, BODY).joints[0]
    kp = project_joints(scaled, joints, KEYPOINTS.joints) + rng.normal(0, 0.5, (4, J, 2))
    w = rng.uniform(0.5, 1.0, (4, J))
    w[0, 3] = 0.0
    w[2, [1, 7]] = 0.0
    obs = Observation.from_arrays(sil, edt, scaled, 0.5, keypoints=kp, keypoint_weight=w)
    return cams, pose, obs


@pytest.fixture(scope="module")
def fit3(scene):
    return Fitness(scene[0], BODY, config=FitnessConfig(w3=1.0))


@pytest.fixture(scope="module")
def fit0(scene):
    return Fitness(scene[0], BODY)


# ---------------------------------------------------------------- the map

def test_map_landmarks_are_blazepose_sides_and_spheres_are_the_joints(fit0):
    want = {11: "shoulder_l", 12: "shoulder_r", 13: "elbow_l", 14: "elbow_r", 15: "wrist_l", 16: "wrist_r",
            23: "hip_l", 24: "hip_r", 25: "knee_l", 26: "knee_r", 27: "ankle_l", 28: "ankle_r"}
    assert dict(zip(KEYPOINTS.landmarks, KEYPOINTS.joints)) == want
    # the hips' landmarks lie below the joint (0.15 of the thigh toward the knee); the others on it
    hips = {j for j, n in enumerate(KEYPOINTS.joints) if n.startswith("hip_")}
    assert all(KEYPOINTS.offset[j] == (0.15 if j in hips else 0.0) for j in range(J))
    assert all(KEYPOINTS.toward[j] == KEYPOINTS.joints[j].replace("hip", "knee") for j in hips)
    assert all(t > 0 for t in KEYPOINTS.tol_mm)
    # the sphere the kernels use for each joint lies on that joint (kinematics kernel vs numpy)
    poses = random_poses(rest_pose(BODY), 20, seed=1, scale=2.0)
    spheres = fit0.kinematics(poses).reshape(20, 22, 3)
    joints = forward_kinematics(poses, BODY).joints
    for name in KEYPOINTS.joints:
        np.testing.assert_allclose(spheres[:, joint_sphere(name)], joints[:, JOINT_INDEX[name]], atol=0.05)
    # which end is which: wrists are forearm distal ends, shoulders upper-arm proximal ones
    assert (joint_sphere("wrist_l"), joint_sphere("shoulder_l"), joint_sphere("hip_r"), joint_sphere("ankle_r")) \
        == (11, 6, 16, 21)
    with pytest.raises(ValueError, match="head_top"):
        joint_sphere("head_top")


def test_map_file_errors_name_the_entry(tmp_path):
    bad = tmp_path / "k.toml"
    bad.write_text('[[keypoint]]\nname = "x"\nlandmark = 40\njoint = "knee_l"\ntol_mm = 40.0\n')
    with pytest.raises(ValueError, match=r"k.toml: keypoint 1 \('x'\): landmark"):
        load_keypoint_map(bad)
    bad.write_text('[[keypoint]]\nname = "x"\nlandmark = 4\njoint = "nose"\ntol_mm = 40.0\n')
    with pytest.raises(ValueError, match="joint 'nose'"):
        load_keypoint_map(bad)
    bad.write_text('[[keypoint]]\nname = "x"\nlandmark = 4\njoint = "knee_l"\ntol_mm = 0\n')
    with pytest.raises(ValueError, match="tol_mm"):
        load_keypoint_map(bad)


def test_keypoint_targets_scale_pick_and_drop():
    rng = np.random.default_rng(0)
    lm = rng.uniform(0, 1000, (3, 33, 2))
    vis = rng.uniform(0.6, 1.0, (3, 33))
    vis[1, 15] = 0.2                      # left wrist, not visible in view 1
    lm[2, 26] = np.nan                    # right knee, no landmark in view 2
    kp, w = keypoint_targets(lm, vis, scale=0.25)
    assert kp.shape == (3, J, 2) and w.shape == (3, J) and kp.dtype == w.dtype == np.float32
    i_wl, i_kr = KEYPOINTS.names.index("wrist_l"), KEYPOINTS.names.index("knee_r")
    np.testing.assert_allclose(kp[0, i_wl], lm[0, 15] * 0.25, rtol=1e-6)
    np.testing.assert_allclose(w[0], vis[0, list(KEYPOINTS.landmarks)], rtol=1e-6)
    assert w[1, i_wl] == 0 and w[2, i_kr] == 0 and np.isfinite(kp).all()
    with pytest.raises(ValueError, match=r"\(3, 17, 2\)"):
        keypoint_targets(lm[:, :17], vis)
    with pytest.raises(ValueError, match=r"visibility must be \(V, 33\) = \(3, 33\), got \(3, 32\)"):
        keypoint_targets(lm, vis[:, :32])


def test_observation_keypoints_are_validated(scene):
    cams, pose, obs = scene
    kp, w = obs.keypoints, obs.keypoint_weight
    with pytest.raises(ValueError, match=r"\(V, J, 2\) with V = 4, got \(3, 12, 2\)"):
        obs.with_keypoints(kp[:3], w[:3])
    with pytest.raises(ValueError, match=r"keypoint_weight must be \(V, J\) = \(4, 12\), got \(4, 11\)"):
        obs.with_keypoints(kp, w[:, :11])
    with pytest.raises(ValueError, match="both or neither"):
        obs.with_keypoints(kp, None)
    with pytest.raises(ValueError, match=">= 0"):
        obs.with_keypoints(kp, -w)
    nan = kp.copy()
    nan[0, 0] = np.nan
    with pytest.raises(ValueError, match="finite where"):
        obs.with_keypoints(nan, w)
    w0 = w.copy()
    w0[0, 0] = 0
    assert obs.with_keypoints(nan, w0).keypoints[0, 0, 0] == 0.0     # a missing target may be NaN
    assert obs.with_keypoints(None, None).keypoints is None


def test_fitness_rejects_a_keypoint_count_it_does_not_have(scene, fit3):
    cams, pose, obs = scene
    five = obs.with_keypoints(obs.keypoints[:, :5], obs.keypoint_weight[:, :5])
    with pytest.raises(ValueError, match=r"5 keypoints per view \(shape \(4, 5, 2\)\) but the fitness has 12"):
        fit3.evaluate(five, pose)
    with pytest.raises(ValueError, match="3 tolerances for 12 keypoints"):
        Fitness(cams, BODY, config=FitnessConfig(w3=1.0, keypoint_tol_mm=(40.0, 40.0, 40.0)))
    with pytest.raises(ValueError, match="keypoint_tol_mm"):
        FitnessConfig(keypoint_tol_mm=(40.0, -1.0))
    with pytest.raises(ValueError, match="w3"):
        FitnessConfig(w3=-0.5)
    assert FitnessConfig(keypoint_tol_mm=[40] * J).keypoint_tol_mm == (40.0,) * J   # TOML lists


# ---------------------------------------------------------------- kernels vs oracle

def _compare(fit, obs, poses, keypoint_map=None):
    scores, terms = fit.evaluate(obs, poses, terms=True)
    ref = oracle_terms(obs, obs.cameras, poses, BODY, fit.config, keypoint_map)
    np.testing.assert_allclose(terms.f3, ref["f3"], atol=1e-4)
    np.testing.assert_allclose(terms.keypoint, ref["keypoint"], atol=1e-4)
    np.testing.assert_allclose(scores, ref["scores"], atol=1e-3)
    np.testing.assert_allclose(fit.evaluate(obs, poses), scores, atol=1e-12)    # the optimiser's path
    return scores, terms, ref


def test_f3_matches_oracle(scene, fit3):
    cams, pose, obs = scene
    poses = random_poses(pose, 24, seed=2, scale=1.5)
    scores, terms, ref = _compare(fit3, obs, poses)
    assert terms.f3.shape == (24,) and terms.keypoint.shape == (24, 4)
    assert 0.05 < ref["f3"].min() and ref["f3"].max() < 1.0 and ref["f3"].std() > 0.02
    # the formula, recomputed from the returned terms
    np.testing.assert_allclose(scores, 1 - terms.f1 * terms.f2 * terms.f3, atol=1e-12)
    np.testing.assert_allclose(terms.f3, np.nanmean(terms.keypoint, axis=1), atol=1e-12)


def test_f3_with_offsets_and_other_tolerances(scene):
    """Keypoints between two joints (offsets along segments, both signs) and tolerances from
    the config, against the oracle."""
    cams, pose, obs = scene
    kmap = KeypointMap(names=KEYPOINTS.names, landmarks=KEYPOINTS.landmarks, joints=KEYPOINTS.joints,
                       toward=("elbow_l", "elbow_r", "shoulder_l", "shoulder_r", "elbow_l", "elbow_r",
                               "knee_l", "knee_r", "hip_l", "hip_r", "knee_l", "knee_r"),
                       offset=(0.1, 0.1, 0.3, -0.2, 0.0, 0.5, -0.15, -0.15, 0.2, 0.2, 0.05, -0.3),
                       tol_mm=KEYPOINTS.tol_mm)
    config = FitnessConfig(w3=0.7, keypoint_tol_mm=tuple(np.linspace(20, 90, J)))
    fit = Fitness(cams, BODY, config=config, keypoint_map=kmap)
    _compare(fit, obs, random_poses(pose, 12, seed=3), kmap)


def test_true_pose_beats_perturbed_and_swapped_sides(scene, fit3):
    cams, pose, obs = scene
    _, t_true = fit3.evaluate(obs, pose, terms=True)
    assert t_true.f3[0] > 0.7
    for k, scale in enumerate((0.25, 0.5, 1.0)):
        _, t = fit3.evaluate(obs, random_poses(pose, 100, seed=20 + k, scale=scale), terms=True)
        assert t_true.f3[0] > t.f3.max() if scale >= 0.5 else t_true.f3[0] > t.f3.mean()
    # targets with left and right swapped (each _l keypoint given its _r twin's target)
    swap = [KEYPOINTS.names.index(n[:-1] + ("r" if n.endswith("l") else "l")) for n in KEYPOINTS.names]
    swapped = obs.with_keypoints(obs.keypoints[:, swap], obs.keypoint_weight[:, swap])
    s_swapped, t_swapped = fit3.evaluate(swapped, pose, terms=True)
    assert t_swapped.f3[0] < 0.6 * t_true.f3[0]
    assert s_swapped[0] > fit3.evaluate(obs, pose)[0]


def test_w3_zero_is_the_fitness_without_keypoints(scene, fit0, fit3):
    cams, pose, obs = scene
    poses = random_poses(pose, 64, seed=5, scale=1.5)
    bare = obs.with_keypoints(None, None)
    s0 = fit0.evaluate(obs, poses)
    np.testing.assert_array_equal(s0, fit0.evaluate(bare, poses))
    assert not any(o.startswith("-DSC_KEYPOINTS") for o in fit0.build_options)
    assert fit0._terms_host.shape[2] == 4
    # with keypoints compiled in, f1 and f2 are untouched and no keypoints at all means f3 = 1
    _, t0 = fit0.evaluate(obs, poses, terms=True)
    s3, t3 = fit3.evaluate(bare, poses, terms=True)
    np.testing.assert_array_equal(t3.f1, t0.f1)
    np.testing.assert_array_equal(t3.f2, t0.f2)
    assert (t3.f3 == 1.0).all() and np.isnan(t3.keypoint).all()
    np.testing.assert_array_equal(s3, s0)
    np.testing.assert_array_equal(fit3.evaluate(bare, poses), s0)


def test_missing_keypoints_are_ignored(scene, fit3):
    cams, pose, obs = scene
    poses = random_poses(pose, 16, seed=6)
    w = obs.keypoint_weight.copy()
    kp = obs.keypoints.copy()
    w[1, 4] = 0.0
    far = kp.copy()
    far[1, 4] = (1e5, -1e5)               # a missing target anywhere changes nothing
    a = fit3.evaluate(obs.with_keypoints(kp, w), poses)
    b = fit3.evaluate(obs.with_keypoints(far, w), poses)
    np.testing.assert_array_equal(a, b)
    # a view with no keypoints at all leaves the mean to the others
    w3 = obs.keypoint_weight.copy()
    w3[3] = 0.0
    sc, t = fit3.evaluate(obs.with_keypoints(kp, w3), poses, terms=True)
    assert np.isnan(t.keypoint[:, 3]).all()
    np.testing.assert_allclose(t.f3, t.keypoint[:, :3].mean(axis=1), atol=1e-12)
    _compare(fit3, obs.with_keypoints(kp, w3), poses)


def test_view_behind_the_camera_counts_zero(scene, fit3):
    cams, pose, obs = scene
    cam = obs.cameras[0]
    ahead = cam.rotation.T @ np.array([0.0, 0.0, 1.0])
    poses = np.repeat(pose[None], 2, axis=0)
    poses[1, :3] = cam.center - 800 * ahead
    scores, terms = fit3.evaluate(obs, poses, terms=True)
    assert not terms.valid[1, 0] and terms.keypoint[1, 0] == 0.0
    _compare(fit3, obs, poses)
