"""The fitness on observations of a lab take: kernels against the oracle, and the landscape."""
import numpy as np
import pytest

from swarmcap import load_take
from swarmcap.fitness.host import Fitness
from swarmcap.fitness.oracle import oracle_terms
from swarmcap.world.ik import inverse_kinematics
from swarmcap.lab import make_take
from swarmcap.mocap import bundled
from swarmcap.world.pose import LAYOUT
from swarmcap.vision.preprocess import Preprocessor
from swarmcap.track.whole_take import take_body

SIGMA = np.r_[[60.0, 60.0, 30.0], np.full(LAYOUT.size - 3, 0.12)]


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """Frame 1 of a lab take (480x270, background subtraction at full take scale), the
    subject's body fitted to init.csv, and the cone pose fitted to the true joints."""
    out = tmp_path_factory.mktemp("fitlab") / "walk"
    make_take(bundled("cmu_02_01/02_01.amc"), out, frames=2, path="diagonal", scale=0.25, seed=5, progress=False)
    take = load_take(out)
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
