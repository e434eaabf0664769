"""Several people's poses in one launch (JointFitness): each scored as its own Fitness scores it, and against the oracle."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from swarmcap.fitness.host import Fitness, FitnessConfig
from swarmcap.fitness.joint import JointFitness
from swarmcap.fitness.oracle import oracle_terms, render_silhouettes
from swarmcap.lab.model_scenes import corner_cameras
from swarmcap.vision.keypoints import KEYPOINTS
from swarmcap.vision.observation import Observation
from swarmcap.world.body import default_body
from swarmcap.world.kinematics import forward_kinematics, rest_pose
from swarmcap.world.pose import JOINT_INDEX, LAYOUT

SIGMA = np.r_[[100.0, 100.0, 50.0], np.full(LAYOUT.size - 3, 0.15)]
OCC = FitnessConfig(occlusion=True)
J = len(KEYPOINTS)


def edge_distance(images: np.ndarray) -> np.ndarray:
    return np.stack([cv2.distanceTransform(255 - cv2.Canny(im, 50, 150), cv2.DIST_L2, 3) for im in images])


def random_poses(center, n, seed, scale=1.0):
    rng = np.random.default_rng(seed)
    return LAYOUT.clip(center + rng.normal(size=(n, LAYOUT.size)) * SIGMA * scale)


@pytest.fixture(scope="module")
def scene():
    """Cameras (640x360) at 1/2 scale; three people (bodies of three sizes, poses side by
    side) and an observation each: 0 the frame's silhouettes, 1 the same with hidden
    pixels (sharing 0's edge distances), 2 other silhouettes with edge distances of its own;
    keypoint targets per person (their joints projected)."""
    cams = corner_cameras(640, 360)
    scaled = cams.scaled(0.5)
    base = default_body()
    bodies = [base, base.with_lengths(thigh=base.lengths["thigh"] * 1.1, torso=base.lengths["torso"] * 0.9),
              base.with_lengths(upper_arm=base.lengths["upper_arm"] * 1.15)]
    poses = []
    for k, body in enumerate(bodies):
        p = rest_pose(body)
        p[0] += 300.0 * (k - 1)
        p[LAYOUT.index("shoulder_l_abd")] = 0.3 * (k + 1)
        poses.append(p)
    sil = np.any([render_silhouettes(scaled, p, b) for p, b in zip(poses, bodies)], axis=0).astype(np.uint8)
    sil = np.stack([cv2.dilate(s, np.ones((3, 3), np.uint8)) for s in sil])
    edt = edge_distance(sil * 255)
    rng = np.random.default_rng(5)
    obs = []
    for k, (p, b) in enumerate(zip(poses, bodies)):
        joints = forward_kinematics(p, b).joints[0]
        P = joints[[JOINT_INDEX[n] for n in KEYPOINTS.joints]]
        kp = np.stack([cv2.projectPoints(P, c.rvec, c.tvec, c.matrix, c.dist)[0].reshape(-1, 2) for c in scaled])
        kp += rng.normal(0, 0.5, kp.shape)
        w = rng.uniform(0.5, 1.0, (len(scaled), J))
        if k == 2:
            own = render_silhouettes(scaled, p, b)
            o = Observation.from_arrays(own, edge_distance(own * 255), scaled, 0.5, keypoints=kp, keypoint_weight=w)
        else:
            o = Observation.from_arrays(sil, edt, scaled, 0.5, keypoints=kp, keypoint_weight=w)
        obs.append(o)
    hid = np.zeros(sil.shape, bool)
    hid[:, :, : sil.shape[2] // 2] = True
    hid[1] = False
    obs[1] = obs[1].with_hidden(hid)
    assert obs[1].edge_distance is obs[0].edge_distance and obs[2].edge_distance is not obs[0].edge_distance
    return cams, bodies, poses, obs


@pytest.mark.parametrize("config", [OCC, FitnessConfig(), FitnessConfig(occlusion=True, w3=1.0)],
                         ids=["occlusion", "plain", "keypoints"])
def test_each_group_scores_as_its_own_fitness(scene, config):
    cams, bodies, poses, obs = scene
    if not config.occlusion:
        obs, bodies, poses = [obs[0], obs[2]], [bodies[0], bodies[2]], [poses[0], poses[2]]
    joint = JointFitness(cams, config=config)
    assert "-DSC_GROUPS" in joint.build_options
    joint.set_observations(obs, bodies)
    assert joint.groups == len(obs)
    sets = [random_poses(p, n, seed=10 + k, scale=1.5) for k, (p, n) in enumerate(zip(poses, (37, 5, 64)))]
    got, terms = joint.evaluate_groups(sets, terms=True)
    fast = joint.evaluate_groups(sets)
    for g, (o, b, P) in enumerate(zip(obs, bodies, sets)):
        single = Fitness(cams, b, config=config)
        want, wt = single.evaluate(o, P, terms=True)
        np.testing.assert_array_equal(got[g], want)
        np.testing.assert_array_equal(fast[g], want)
        np.testing.assert_array_equal(terms[g].model_area, wt.model_area)
        np.testing.assert_array_equal(terms[g].edge, wt.edge)
        if config.w3 > 0:
            np.testing.assert_array_equal(terms[g].keypoint, wt.keypoint)
    # the groups differ: group 1's poses scored as group 0's person give other scores
    swapped = joint.evaluate_groups([sets[1], sets[0], *sets[2:]])
    assert not np.allclose(swapped[0], got[1])


def test_terms_match_the_oracle_per_group(scene):
    cams, bodies, poses, obs = scene
    joint = JointFitness(cams, config=OCC)
    joint.set_observations(obs, bodies)
    sets = [random_poses(p, 12, seed=30 + k, scale=1.2) for k, p in enumerate(poses)]
    scores, terms = joint.evaluate_groups(sets, terms=True)
    for g, (o, b, P) in enumerate(zip(obs, bodies, sets)):
        ref = oracle_terms(o, o.cameras, P, b, OCC)
        A, I = ref["model_area"], ref["intersection"]
        bound = 2 + 2e-3 * A
        assert np.all(np.abs(terms[g].model_area - A) <= bound)
        assert np.all(np.abs(terms[g].intersection - I) <= bound)
        np.testing.assert_allclose(terms[g].edge, ref["edge"], atol=1e-4)
        np.testing.assert_array_equal(terms[g].valid, ref["valid"])
        np.testing.assert_allclose(scores[g], ref["scores"], atol=1e-4)


def test_groups_change_from_call_to_call(scene):
    """Other observations, bodies and group sizes each frame; empty groups; one observation
    and ``evaluate`` score as group 0."""
    cams, bodies, poses, obs = scene
    joint = JointFitness(cams, config=OCC)
    P = random_poses(poses[0], 20, seed=2)
    Q = random_poses(poses[2], 300, seed=3)          # more poses than the first capacity
    joint.set_observations(obs[:2], bodies[:2])
    a = joint.evaluate_groups([P, np.zeros((0, LAYOUT.size))])
    assert a[1].shape == (0,)
    joint.set_observations([obs[2], obs[0]], [bodies[2], bodies[0]])
    b = joint.evaluate_groups([Q, P])
    np.testing.assert_array_equal(b[1], a[0])
    np.testing.assert_array_equal(b[0], Fitness(cams, bodies[2], config=OCC).evaluate(obs[2], Q))
    np.testing.assert_array_equal(joint.evaluate(obs[2], Q), b[0])        # group 0: obs[2] with bodies[2]
    single = JointFitness(cams, config=OCC, body=bodies[1])
    np.testing.assert_array_equal(single.evaluate(obs[1], P), Fitness(cams, bodies[1], config=OCC).evaluate(obs[1], P))


def test_groups_are_validated(scene):
    cams, bodies, poses, obs = scene
    joint = JointFitness(cams, config=OCC)
    with pytest.raises(ValueError, match="one body per observation"):
        joint.set_observations(obs, bodies[:2])
    with pytest.raises(ValueError, match="one body per observation"):
        joint.set_observations([], [])
    small = Observation.from_arrays(obs[0].silhouette[:, ::2, ::2], obs[0].edge_distance[:, ::2, ::2],
                                    cams.scaled(0.25), 0.25)
    with pytest.raises(ValueError, match="one size and scale"):
        joint.set_observations([obs[0], small], bodies[:2])
    joint.set_observations(obs, bodies)
    with pytest.raises(ValueError, match="each of the 3 groups"):
        joint.evaluate_groups([poses[0][None]])
    plain = JointFitness(cams)
    with pytest.raises(ValueError, match="built without occlusion"):
        plain.set_observations(obs, bodies)
