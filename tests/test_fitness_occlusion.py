"""Occlusion in the fitness: care bits (pixels hidden by someone in front), kernels against the oracle."""
from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from swarmcap.fitness.host import Fitness, FitnessConfig
from swarmcap.fitness.oracle import oracle_terms, render_silhouettes
from swarmcap.lab.model_scenes import corner_cameras
from swarmcap.track.config import TrackerConfig
from swarmcap.vision.observation import Observation, pack_bits
from swarmcap.world.body import default_body
from swarmcap.world.kinematics import rest_pose
from swarmcap.world.pose import LAYOUT

BODY = default_body()
SIGMA = np.r_[[100.0, 100.0, 50.0], np.full(LAYOUT.size - 3, 0.15)]
OCCLUSION = FitnessConfig(occlusion=True)


def edge_distance(images: np.ndarray) -> np.ndarray:
    return np.stack([cv2.distanceTransform(255 - cv2.Canny(im, 50, 150), cv2.DIST_L2, 3) for im in images])


def random_poses(center: np.ndarray, n: int, seed: int, scale: float = 1.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return LAYOUT.clip(center + rng.normal(size=(n, LAYOUT.size)) * SIGMA * scale)


def blocky_hidden(shape, seed: int, block: int = 8, p: float = 0.35) -> np.ndarray:
    """Random ``(V, H, W)`` bool: blocks of ``block`` px hidden with probability p, plus a
    rectangle per view; view 0 wholly hidden, view 1 not at all."""
    V, H, W = shape
    rng = np.random.default_rng(seed)
    coarse = rng.random((V, -(-H // block), -(-W // block))) < p
    hid = np.repeat(np.repeat(coarse, block, axis=1), block, axis=2)[:, :H, :W]
    for v in range(V):
        y, x = rng.integers(0, H // 2), rng.integers(0, W // 2)
        hid[v, y:y + H // 3, x:x + W // 4] = True
    hid[0] = True
    hid[1] = False
    return hid


@pytest.fixture(scope="module")
def scene():
    """Cameras (640x360), a pose and an observation at 1/2 scale: the rendered silhouette
    dilated by 3x3, Canny edge distances."""
    cams = corner_cameras(640, 360)
    pose = rest_pose(BODY)
    pose[LAYOUT.index("shoulder_l_abd")] = 0.6
    scaled = cams.scaled(0.5)
    sil = np.stack([cv2.dilate(s, np.ones((3, 3), np.uint8)) for s in render_silhouettes(scaled, pose, BODY)])
    return cams, pose, Observation.from_arrays(sil, edge_distance(sil * 255), scaled, 0.5)


@pytest.fixture(scope="module")
def fit_plain(scene):
    return Fitness(scene[0], BODY)


@pytest.fixture(scope="module")
def fit_occ(scene):
    return Fitness(scene[0], BODY, config=OCCLUSION)


def test_occlusion_off_scores_are_those_of_the_fitness_without_occlusion(scene, fit_plain):
    """Scores of the kernel as it was before occlusion existed (same scene, same poses):
    without the option the occlusion code is compiled out."""
    cams, pose, obs = scene
    poses = random_poses(pose, 64, seed=7, scale=1.5)[:6]
    assert "-DSC_OCCLUSION" not in fit_plain.build_options
    before = [0.6129214174519537, 0.5605331111530335, 0.6373107995630867, 0.5523049028540052,
              0.6353900143850829, 0.7892731423540582]
    np.testing.assert_allclose(fit_plain.evaluate(obs, poses), before, rtol=0, atol=1e-6)
    fit3 = Fitness(cams, BODY, config=FitnessConfig(samples=3, d_max=6.0))
    before3 = [0.7817664788735711, 0.7154374856734733, 0.7829086114470263, 0.7239573608918864,
               0.7747477492034796, 0.8788886723721699]
    np.testing.assert_allclose(fit3.evaluate(obs, poses), before3, rtol=0, atol=1e-6)


def test_no_hidden_pixels_scores_as_occlusion_off(scene, fit_plain, fit_occ):
    cams, pose, obs = scene
    assert "-DSC_OCCLUSION" in fit_occ.build_options
    poses = random_poses(pose, 40, seed=8, scale=1.5)
    want, wt = fit_plain.evaluate(obs, poses, terms=True)
    ones = replace(obs, care_bits=pack_bits(np.ones(obs.silhouette.shape, np.uint8)))
    for o in (obs, obs.with_hidden(np.zeros(obs.silhouette.shape, bool)), ones):
        got, gt = fit_occ.evaluate(o, poses, terms=True)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(gt.model_area, wt.model_area)
        np.testing.assert_array_equal(gt.edge, wt.edge)
    # and the same Fitness does see hidden pixels when there are some
    hid = blocky_hidden(obs.silhouette.shape, seed=1)
    got, gt = fit_occ.evaluate(obs.with_hidden(hid), poses, terms=True)
    assert (gt.model_area[:, 2:] < wt.model_area[:, 2:]).any()
    assert not np.allclose(got, want)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_terms_match_oracle_with_hidden_pixels(scene, fit_occ, seed):
    cams, pose, obs = scene
    hid = blocky_hidden(obs.silhouette.shape, seed=seed)
    occ = obs.with_hidden(hid)
    poses = random_poses(pose, 16, seed=20 + seed, scale=1.5)
    scores, terms = fit_occ.evaluate(occ, poses, terms=True)
    ref = oracle_terms(occ, occ.cameras, poses, BODY, fit_occ.config)
    A, I = ref["model_area"], ref["intersection"]
    bound = 2 + 2e-3 * A                 # pixel centres within float32 rounding of an outline
    assert np.all(np.abs(terms.model_area - A) <= bound), np.abs(terms.model_area - A).max()
    assert np.all(np.abs(terms.intersection - I) <= bound), np.abs(terms.intersection - I).max()
    np.testing.assert_allclose(terms.edge, ref["edge"], atol=1e-4)
    np.testing.assert_array_equal(terms.valid, ref["valid"])
    np.testing.assert_allclose(scores, ref["scores"], atol=1e-4)
    np.testing.assert_allclose(terms.silhouette_area[0], occ.silhouette_area)
    # view 0 wholly hidden: nothing counts there; view 1 untouched: as without occlusion
    assert (terms.model_area[:, 0] == 0).all() and (terms.edge[:, 0] == 0).all() and (ref["edge"][:, 0] == 0).all()
    plain = oracle_terms(obs, obs.cameras, poses, BODY, FitnessConfig())
    np.testing.assert_allclose(ref["model_area"][:, 1], plain["model_area"][:, 1])
    np.testing.assert_allclose(ref["edge"][:, 1], plain["edge"][:, 1])
    # the hidden pixels took area away and moved edge terms in the partly hidden views
    assert (A[:, 2:] < plain["model_area"][:, 2:]).all()
    assert np.abs(ref["edge"][:, 2:] - plain["edge"][:, 2:]).max() > 0.01


def test_hidden_pixels_count_neither_for_nor_against(scene, fit_plain, fit_occ):
    """The true pose half behind an occluder: with occlusion its model pixels over the
    occluder do not lower o_v and edge samples there (where the occluder hides the
    person's edges) do not lower e_v; occlusion off, both drop."""
    cams, pose, obs = scene
    sil = render_silhouettes(obs.cameras, pose, BODY)          # the model itself: o_v = 1 in every view
    hid = np.zeros(sil.shape, bool)
    edt = np.zeros(sil.shape, np.float32)                       # edges everywhere but behind the occluder
    for v in range(len(sil)):                                   # the columns of the left half of the person
        cut = np.searchsorted(np.cumsum(sil[v].sum(axis=0)), sil[v].sum() // 2)
        hid[v, :, :cut] = True
        edt[v, :, :cut - 1] = 100.0         # a visible sample (x >= cut - 1/2) interpolates columns >= cut - 1
    base = Observation.from_arrays(sil, edt, obs.cameras, 0.5)
    occ = base.with_hidden(hid)
    poses = np.stack([pose, random_poses(pose, 1, seed=3, scale=0.5)[0]])
    _, on = fit_occ.evaluate(occ, poses, terms=True)
    _, off = fit_plain.evaluate(replace(occ, care_bits=None), poses, terms=True)
    assert (on.overlap[0] > 0.99).all(), on.overlap[0]
    assert (off.overlap[0] < 0.6).all(), off.overlap[0]
    np.testing.assert_array_equal(on.intersection, off.intersection)
    np.testing.assert_array_equal(on.coverage, off.coverage)
    assert (on.model_area < off.model_area).all()
    np.testing.assert_allclose(on.edge[0], 1.0)
    assert (off.edge[0] < 0.8).all(), off.edge[0]
    assert (on.f1 > off.f1).all() and (on.f2 > off.f2).all()


def test_with_hidden_builds_the_person_observation(scene):
    cams, pose, obs = scene
    hid = blocky_hidden(obs.silhouette.shape, seed=4)
    occ = obs.with_hidden(hid)
    sil = (obs.silhouette != 0) & ~hid
    np.testing.assert_array_equal(occ.silhouette, sil)
    np.testing.assert_array_equal(occ.silhouette_bits, pack_bits(sil))
    np.testing.assert_array_equal(occ.silhouette_area, sil.reshape(4, -1).sum(1))
    np.testing.assert_array_equal(occ.care_bits, pack_bits(~hid))
    np.testing.assert_array_equal(occ.care, (~hid).astype(np.uint8))
    assert occ.edge_distance is obs.edge_distance and obs.care_bits is None and obs.care is None
    # hidden pixels stay hidden: a second call and-s the care bits
    more = np.zeros_like(hid)
    more[:, :10] = True
    np.testing.assert_array_equal(occ.with_hidden(more).care, (~hid & ~more).astype(np.uint8))
    # 0/1 integers are taken as bool
    np.testing.assert_array_equal(obs.with_hidden(hid.astype(np.uint8)).care_bits, occ.care_bits)
    # nothing hidden: an equal observation without care bits
    for none in (None, np.zeros_like(hid)):
        same = obs.with_hidden(none)
        assert same is not obs and same.care_bits is None and same.silhouette is obs.silhouette
    assert occ.with_hidden(None).care_bits is occ.care_bits


def test_hidden_and_care_bits_are_validated(scene, fit_plain):
    cams, pose, obs = scene
    V, H, W = obs.silhouette.shape
    with pytest.raises(ValueError, match=rf"\(4, {H}, {W}\).*got \(4, {W}, {H}\)"):
        obs.with_hidden(np.zeros((V, W, H), bool))
    with pytest.raises(ValueError, match=r"got \(180, 320\)"):
        obs.with_hidden(np.zeros((H, W), bool))
    with pytest.raises(ValueError, match="dtype float64"):
        obs.with_hidden(np.full((V, H, W), 0.5))
    with pytest.raises(ValueError, match=r"care_bits must be \(V, W32, H\) = \(4, 10, 180\).*got \(4, 180, 10\)"):
        replace(obs, care_bits=np.zeros((V, H, 10), np.uint32))
    with pytest.raises(ValueError, match="uint32"):
        replace(obs, care_bits=np.ones((V, 10, H), np.int64))
    with pytest.raises(ValueError, match="silhouette includes pixels whose care bit is 0"):
        replace(obs, care_bits=np.zeros((V, 10, H), np.uint32))
    hid = blocky_hidden(obs.silhouette.shape, seed=5)
    with pytest.raises(ValueError, match="built without occlusion"):
        fit_plain.evaluate(obs.with_hidden(hid), pose)
    with pytest.raises(ValueError, match="occlusion must be true or false"):
        FitnessConfig(occlusion="yes")
    with pytest.raises(ValueError, match=r"my\.toml: \[fitness\] occlusion is not a setting"):
        TrackerConfig.from_tables({"fitness": {"occlusion": True}}, "my.toml")
    assert TrackerConfig.load().fitness.occlusion is False
