"""The fitness on observations of a lab take: kernels against the oracle, and the landscape."""
import numpy as np
import pytest

from swarmcap import load_take
from swarmcap.fitness.host import Fitness
from swarmcap.fitness.oracle import oracle_terms
from swarmcap.world.ik import inverse_kinematics
from swarmcap.world.pose import LAYOUT
from swarmcap.vision.preprocess import Preprocessor
from swarmcap.runs.whole_take import take_body

SIGMA = np.r_[[60.0, 60.0, 30.0], np.full(LAYOUT.size - 3, 0.12)]


@pytest.fixture(scope="module")
def lab(diagonal_walk_dir):
    """Frame 1 of a lab take (480x270, background subtraction at full take scale), the
    subject's body fitted to init.csv, and the cone pose fitted to the true joints."""
    take = load_take(diagonal_walk_dir)
    body = take_body(take)
    obs = Preprocessor(take.cameras, scale=1.0, backgrounds=take.backgrounds()).observe(take.images(1))
    truth = inverse_kinematics(take.ground_truth.as_model_joints()[1], body)
    return take, body, obs, truth


def test_kernels_match_the_oracle_on_a_lab_observation(lab):
    take, body, obs, truth = lab
    fit = Fitness(take.cameras, body)
    poses = LAYOUT.clip(truth + np.random.default_rng(1).normal(size=(16, LAYOUT.size)) * SIGMA)
    scores, terms = fit.evaluate(obs, poses, terms=True)
    ref = oracle_terms(obs, obs.cameras, poses, body, fit.config)
    bound = 2 + 2e-3 * ref["model_area"]
    assert np.all(np.abs(terms.model_area - ref["model_area"]) <= bound)
    assert np.all(np.abs(terms.intersection - ref["intersection"]) <= bound)
    np.testing.assert_allclose(terms.edge, ref["edge"], atol=2e-4)
    np.testing.assert_allclose(scores, ref["scores"], atol=1e-3)


def test_true_pose_beats_perturbed_poses_and_score_grows_with_the_perturbation(lab):
    take, body, obs, truth = lab
    fit = Fitness(take.cameras, body)
    s_true = fit.evaluate(obs, truth)[0]
    rng = np.random.default_rng(2)
    means = []
    for size in (0.25, 0.5, 1.0, 2.0):
        poses = LAYOUT.clip(truth + rng.normal(size=(300, LAYOUT.size)) * SIGMA * size)
        s = fit.evaluate(obs, poses)
        assert np.mean(s > s_true) > 0.9, (size, np.mean(s > s_true))
        means.append(s.mean())
    assert np.all(np.diff(means) > 0), means
    assert 0.0 < s_true < 0.5


def test_keypoint_term_on_a_lab_take_matches_the_oracle_and_prefers_the_truth(lab):
    """f3 with targets from the take's true joints (mocap, projected by cv2): kernels against
    the oracle to 1e-4, and the fitted true pose ahead of perturbed ones."""
    import cv2

    from swarmcap.fitness.host import FitnessConfig
    from swarmcap.vision.keypoints import KEYPOINTS
    from swarmcap.world.pose import JOINT_INDEX

    take, body, obs, truth = lab
    joints = take.ground_truth.as_model_joints()[1][[JOINT_INDEX[j] for j in KEYPOINTS.joints]]
    kp = np.stack([cv2.projectPoints(joints, c.rvec, c.tvec, c.matrix, c.dist)[0].reshape(-1, 2)
                   for c in obs.cameras])
    obs_k = obs.with_keypoints(kp, np.ones(kp.shape[:2]))
    fit = Fitness(take.cameras, body, config=FitnessConfig(w3=1.0))
    poses = np.vstack([truth[None], LAYOUT.clip(truth + np.random.default_rng(3).normal(size=(15, LAYOUT.size)) * SIGMA)])
    scores, terms = fit.evaluate(obs_k, poses, terms=True)
    ref = oracle_terms(obs_k, obs_k.cameras, poses, body, fit.config)
    np.testing.assert_allclose(terms.f3, ref["f3"], atol=1e-4)
    np.testing.assert_allclose(scores, ref["scores"], atol=1e-3)
    assert terms.f3[0] > terms.f3[1:].max()
    assert scores[0] < np.median(scores[1:])
