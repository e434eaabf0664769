"""Learned evidence in the tracker: mask fusion, settings, crop poses, left/right swaps,
the observation's keypoints and a start from the landmarks of the real trial."""
import threading

import cv2
import numpy as np
import pytest

from swarmcap.mocap.keypoints import read_keypoints
from swarmcap.track.config import TrackerConfig
from swarmcap.track.crop_poses import CropPoses
from swarmcap.vision.evidence import EvidenceConfig, fuse, grow_kernel
from swarmcap.vision.person_evidence import PersonEvidence, PersonFrame, crops_from_joints
from swarmcap.world.body import default_body
from swarmcap.world.kinematics import forward_kinematics, rest_pose
from swarmcap.world.pose import JOINT_NAMES
from swarmcap.world.recordings import bundled_recording
from swarmcap.world.take import load_take

LIMBS = ("hip_l", "hip_r", "knee_l", "knee_r", "ankle_l", "ankle_r", "shoulder_l", "shoulder_r", "elbow_l",
         "elbow_r", "wrist_l", "wrist_r")


def _blob(shape, box):
    m = np.zeros(shape, np.uint8)
    y0, y1, x0, x1 = box
    m[y0:y1, x0:x1] = 1
    return m


def test_fusion_modes():
    shape = (60, 80)
    person = _blob(shape, (10, 50, 20, 40)).astype(np.float32) * 0.9       # the learned mask
    subtracted = _blob(shape, (10, 40, 20, 70))                             # a shadow to the right
    subtracted[45:50, 20:40] = 0                                            # lost the feet
    out = np.empty(shape, np.uint8)
    for fusion, expect in (("mask", person > 0.5),
                           ("restrict", subtracted.astype(bool) & (person > 0.5)),
                           ("union", (subtracted.astype(bool) & (person > 0.5)) | (person > 0.5))):
        fuse(person, subtracted, EvidenceConfig(kind="masks", fusion=fusion, grow_px=0.0), None, out)
        assert np.array_equal(out.astype(bool), expect), fusion
    # the grown mask lets subtraction keep a rim outside the learned mask, and no more
    cfg = EvidenceConfig(kind="masks", fusion="restrict", grow_px=96.0)
    k = grow_kernel(cfg, 80)                       # 96 px of 1920 at an 80-px long side: radius 4
    assert k.shape == (9, 9)
    fuse(person, subtracted, cfg, k, out)
    assert out[20, 42] == 1 and out[20, 48] == 0 and out[47, 30] == 0
    # without a plate the mask alone
    fuse(person, None, cfg, k, out)
    assert np.array_equal(out.astype(bool), person > 0.5)
    with pytest.raises(ValueError, match="person mask is"):
        fuse(person[:10], subtracted, cfg, k, out)


def test_settings_and_the_one_source_of_w3(tmp_path):
    assert TrackerConfig().fitness.w3 == 0.0                     # background: kernels without keypoints
    cfg = TrackerConfig.from_tables({"evidence": {"kind": "keypoints", "w3": 2.0}})
    assert cfg.fitness.w3 == 2.0 and cfg.evidence.keypoints and not cfg.evidence.masks
    assert TrackerConfig.from_tables({"evidence": {"kind": "masks", "w3": 2.0}}).fitness.w3 == 0.0
    with pytest.raises(ValueError, match=r"\[fitness\] w3 is set by \[evidence\] w3"):
        TrackerConfig.from_tables({"fitness": {"w3": 1.0}})
    bad = tmp_path / "bad.toml"
    bad.write_text('[evidence]\nkind = "openpose"\n')
    with pytest.raises(ValueError, match=r"bad.toml: evidence.kind must be one of"):
        TrackerConfig.load(bad)
    with pytest.raises(ValueError, match="unknown \\[evidence\\] keys"):
        TrackerConfig.from_tables({"evidence": {"kinds": "all"}})


def test_crop_poses_lag_and_wait():
    poses = CropPoses(lag=2)
    start = np.zeros(27)
    poses.start(0, start)
    assert np.array_equal(poses.pose_for(0), start) and np.array_equal(poses.pose_for(1), start)
    got = {}
    t = threading.Thread(target=lambda: got.setdefault("p", poses.pose_for(2)))
    t.start()
    t.join(0.2)
    assert t.is_alive()                              # frame 2 waits for frame 0's estimate
    poses.put(0, np.ones(27))
    t.join(2.0)
    assert not t.is_alive() and np.array_equal(got["p"], np.ones(27))
    halt = threading.Event()
    halt.set()
    assert poses.pose_for(5, halt=halt) is None       # a halted wait gives up
    poses.start(10, np.full(27, 3.0), previous=np.full(27, 2.0))   # resumed after frame 9
    assert poses.pose_for(10)[0] == 2.0 and poses.pose_for(11)[0] == 3.0


@pytest.fixture(scope="module")
def real():
    folder = bundled_recording("pose2sim_balancing")
    take = load_take(folder)
    ref = read_keypoints(folder / "reference_frames_0-49.trc", take.cameras).as_model_joints()
    yield take, ref
    take.close()


@pytest.fixture(scope="module")
def evidence(real):
    take, _ = real
    pe = PersonEvidence(take.cameras, 0.25, default_body(), EvidenceConfig(kind="all"))
    yield pe
    pe.close()


def test_crops_behind_the_camera_are_none(real, evidence):
    take, ref = real
    crops = crops_from_joints(evidence.scaled, ref[0])
    assert all(c is not None for c in crops)
    behind = ref[0] - 2.0 * (ref[0].mean(axis=0) - evidence.scaled[0].center)   # through camera 0
    assert crops_from_joints(evidence.scaled, behind)[0] is None


def test_a_swapped_view_is_swapped_back(real, evidence):
    take, ref = real
    frame = evidence.observe_crops(take.images(0, scale=0.25), crops_from_joints(evidence.scaled, ref[0]))
    assert frame.found.all()
    views = list(frame.views)
    views[2] = views[2].mirrored()                        # as BlazePose does now and then
    broken = PersonFrame(views=views, keypoints=frame.keypoints, keypoint_weight=frame.keypoint_weight, ms=0.0)
    fixed = evidence.unswap(broken, ref[0])
    assert fixed.swapped == (False, False, True, False)
    assert np.allclose(fixed.views[2].landmarks, frame.views[2].landmarks, equal_nan=True)
    assert evidence.unswap(frame, ref[0]) is frame          # nothing to swap: the same frame


def test_observation_gets_fused_masks_and_keypoints(real, evidence):
    from swarmcap.vision.preprocess import Preprocessor

    take, ref = real
    images = take.images(0, scale=0.25)
    frame = evidence.observe_crops(images, crops_from_joints(evidence.scaled, ref[0]))
    h, w = evidence.scaled[0].size[1], evidence.scaled[0].size[0]
    with Preprocessor(take.cameras, 0.25, None, evidence=EvidenceConfig(kind="all", fusion="mask")) as pre:
        obs = pre.observe(images, person=frame)
    assert obs.keypoints.shape == (4, 12, 2) and (obs.keypoint_weight > 0).sum() >= 40
    for v in range(4):
        assert np.array_equal(obs.silhouette[v].astype(bool), frame.views[v].mask > 0.5)
        # the reference's limb joints fall inside the learned silhouette
        px = np.round(evidence.scaled[v].project(ref[0][[JOINT_NAMES.index(n) for n in LIMBS]])).astype(int)
        inside = obs.silhouette[v][np.clip(px[:, 1], 0, h - 1), np.clip(px[:, 0], 0, w - 1)]
        assert inside.mean() >= 0.75, v
    with Preprocessor(take.cameras, 0.25, None, evidence=EvidenceConfig(kind="background")) as pre:
        with pytest.raises(ValueError, match="no masks given and no background plates"):
            pre.observe(images, person=frame)


def test_start_from_the_landmarks_of_the_real_trial(real):
    """From frame 0 alone: the person placed, sized and turned as the reference says."""
    from swarmcap.start.landmark_start import landmark_start
    from swarmcap.track.tracker import Tracker
    from swarmcap.vision.background import RecordingBackground

    take, ref = real
    cfg = TrackerConfig().with_(evidence=EvidenceConfig(kind="all"))
    bg = RecordingBackground.from_frames(lambda i: take.images(i, scale=0.25), take.frame_count, take.cameras,
                                         0.25, max_samples=16)
    plates, _ = bg.plates(source="median")
    with Tracker(take.cameras, default_body(), cfg, backgrounds=plates) as tracker:
        images = take.images(0, scale=0.25)
        found = landmark_start(tracker, images, tracker.preprocessor.observe(images))
    assert not isinstance(found, str), found
    idx = [JOINT_NAMES.index(n) for n in LIMBS]
    joints = forward_kinematics(found.pose[None], found.body).joints[0]
    err = np.linalg.norm(joints[idx] - ref[0][idx], axis=1)
    assert np.median(err) < 90.0, err.round()
    # the heading: the model's left shoulder is the reference's left shoulder (no mirror image)
    sl, sr = JOINT_NAMES.index("shoulder_l"), JOINT_NAMES.index("shoulder_r")
    assert np.linalg.norm(joints[sl] - ref[0][sl]) < np.linalg.norm(joints[sl] - ref[0][sr])
    assert 1500 < found.body.height < 1950


def test_poor_fit_reads_the_silhouette_part_of_f():
    from swarmcap.evaluate.quality import silhouette_fitness, uncertain_start

    f1f2 = np.array([0.70, 0.60, 0.50])                        # 1 - f(x) without landmarks
    agreement = np.array([[0.5, 0.5, np.nan, 0.5], [0.8, 0.6, 0.7, np.nan], [np.nan] * 4])
    f3 = np.array([0.5, 0.7, 1.0])
    f = 1 - f1f2 * f3                                          # what a keypoint run records
    np.testing.assert_allclose(silhouette_fitness(f, agreement, 1.0), 1 - f1f2)
    np.testing.assert_allclose(silhouette_fitness(f, agreement, 0.0), f)        # no f3 in f(x)
    assert uncertain_start({"method": "landmarks", "joints_found": 12, "views_found": [True] * 4}) == []
    w = uncertain_start({"method": "landmarks", "joints_found": 7, "views_found": [True, True, False, False]})
    assert w and w[0]["kind"] == "uncertain_start" and w[0]["figures"]["views_found"] == 2
