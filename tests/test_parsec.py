"""PARSEC sequenceB: bodytrack's start pose and body converted to swarmcap's, checked against the
real FG masks, and both frames tracked from the masks (the tracker, the command line, the demo's pictures)."""
import json
import shutil

import cv2
import numpy as np
import pytest

import swarmcap
from swarmcap.app.cli import main
from swarmcap.evaluate.metrics import LIMB_SEGMENTS, limb_points_inside
from swarmcap.world.ik import inverse_kinematics
from swarmcap.world.joints_csv import read_joints_csv
from swarmcap.world.kinematics import forward_kinematics
from swarmcap.world.parsec import (BodytrackError, bodytrack_cones, bodytrack_joints, read_bodytrack_poses,
                                   read_bodytrack_shape, read_parsec_start)
from swarmcap.world.pose import JOINT_INDEX, JOINT_NAMES
from swarmcap.world.take import TakeError, bundled_parsec, load_take


@pytest.fixture(scope="module")
def take():
    return load_take(bundled_parsec())


@pytest.fixture(scope="module")
def start(take):
    return read_parsec_start(take.path)


def _copy_parsec(tmp_path):
    root = tmp_path / "seqB"
    shutil.copytree(bundled_parsec(), root)
    return root


# ---------------------------------------------------------------- files

def test_bodytrack_files_are_read(start):
    assert start.pose.shape == (31,)
    np.testing.assert_allclose(start.pose[3:6], [134.693, 940.095, 867.287])   # the pelvis, mm
    shape = start.shape
    assert shape.radii.shape == (10, 2) and shape.scales.shape == (10, 2) and shape.lengths.shape == (18,)
    np.testing.assert_allclose(shape.radii[0], [160.0, 160.0])                 # torso
    np.testing.assert_allclose(shape.lengths[[0, 2, 17]], [578.571268037074, 424.775528050607, 268.030179506415])


def test_bad_bodytrack_files_name_the_file(tmp_path):
    (tmp_path / "p.txt").write_text("0 " * 30)
    with pytest.raises(BodytrackError, match=r"p.txt: a bodytrack pose has 31 numbers; the file holds 30"):
        read_bodytrack_poses(tmp_path / "p.txt")
    (tmp_path / "p.txt").write_text("0 " * 30 + "x")
    with pytest.raises(BodytrackError, match=r"p.txt: bodytrack pose: 'x' is not a number"):
        read_bodytrack_poses(tmp_path / "p.txt")
    (tmp_path / "s.txt").write_text("1 " * 57)
    with pytest.raises(BodytrackError, match=r"s.txt: expected 58 numbers"):
        read_bodytrack_shape(tmp_path / "s.txt")
    (tmp_path / "s.txt").write_text("1 " * 4 + "-1 " + "1 " * 53)
    with pytest.raises(BodytrackError, match=r"s.txt: radii and scales must be positive \(part 'thigh_l'\)"):
        read_bodytrack_shape(tmp_path / "s.txt")


def test_a_take_with_a_broken_start_says_which_file(tmp_path):
    root = _copy_parsec(tmp_path)
    (root / "BodyShapeParameters.txt").unlink()
    with pytest.raises(TakeError, match=r"BodyShapeParameters.txt: missing \(InitialPose.txt is there"):
        load_take(root)
    (root / "InitialPose.txt").unlink()
    bare = load_take(root)                    # neither file: a take without a start, as before
    assert bare.init is None and bare.body is None
    # ... which the tracker now starts by finding the person in the masks itself
    result = swarmcap.track_take(bare, swarmcap.TrackerConfig(scale=0.5, particles=100, iterations=5),
                                 frames=1)
    assert result.start["start"]["method"] == "search"
    inside = limb_points_inside(bare.cameras, bare.masks(0), result.joints[0])
    assert inside.mean() > 0.8, inside


# ---------------------------------------------------------------- geometry

def test_cones_are_rigid_and_the_joints_are_their_ends(start):
    rng = np.random.default_rng(3)
    pose = start.pose + rng.normal(0, 0.4, 31) * (np.arange(31) >= 6)
    cones = bodytrack_cones(pose, start.shape)
    R = cones.frames[:, :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    J = bodytrack_joints(pose, start.shape)
    L = start.shape.lengths
    d = lambda a, b: np.linalg.norm(J[JOINT_INDEX[a]] - J[JOINT_INDEX[b]])   # noqa: E731
    # segment lengths do not depend on the pose
    for (a, b), length in ((("hip_l", "knee_l"), L[2]), (("knee_l", "ankle_l"), L[3]), (("hip_r", "knee_r"), L[6]),
                           (("knee_r", "ankle_r"), L[7]), (("neck", "shoulder_l"), L[9]), (("shoulder_l", "elbow_l"), L[10]),
                           (("elbow_l", "wrist_l"), L[11]), (("neck", "shoulder_r"), L[13]),
                           (("shoulder_r", "elbow_r"), L[14]), (("elbow_r", "wrist_r"), L[15]), (("neck", "head_top"), L[17]),
                           (("pelvis", "hip_l"), L[1]), (("pelvis", "hip_r"), L[5])):
        assert d(a, b) == pytest.approx(length, abs=1e-6), (a, b)


def test_zero_pose_stands_along_the_world_axes(start):
    """All angles zero: pelvis frame = world; legs hang down from hips on +-y, torso and head go up."""
    pose = np.zeros(31)
    pose[3:6] = (0.0, 0.0, 1000.0)
    J = bodytrack_joints(pose, start.shape)
    L = start.shape.lengths
    np.testing.assert_allclose(J[JOINT_INDEX["hip_l"]], [0, L[1], 1000], atol=1e-9)
    np.testing.assert_allclose(J[JOINT_INDEX["hip_r"]], [0, -L[5], 1000], atol=1e-9)
    np.testing.assert_allclose(J[JOINT_INDEX["ankle_l"]], [0, L[1], 1000 - L[2] - L[3]], atol=1e-9)
    np.testing.assert_allclose(J[JOINT_INDEX["neck"]], [0, 0, 1000 + L[0]], atol=1e-9)
    np.testing.assert_allclose(J[JOINT_INDEX["head_top"]], [0, 0, 1000 + L[0] + L[17]], atol=1e-9)


# ---------------------------------------------------------------- against the real masks

def test_converted_start_lies_inside_the_masks_in_all_views(take, start):
    inside = limb_points_inside(take.cameras, take.masks(0), start.joints)
    assert inside.shape == (4, len(LIMB_SEGMENTS))
    assert np.all(inside.mean(axis=1) >= 0.95) and inside.min() >= 0.8, inside
    # the measure can fail: the same pose with its joint angles negated falls off the person
    wrong = start.pose.copy()
    wrong[6:] *= -1
    off = limb_points_inside(take.cameras, take.masks(0), bodytrack_joints(wrong, start.shape))
    assert off.mean() < 0.85 and off.min() == 0.0


def test_converted_start_agrees_with_bodytracks_own_frame0_estimate(take, start):
    estimate = bodytrack_joints(read_bodytrack_poses(take.path / "poses_from_parsec_small.txt")[0], start.shape)
    d = np.linalg.norm(start.joints - estimate, axis=1)
    assert d.mean() < 15 and d.max() < 40
    assert limb_points_inside(take.cameras, take.masks(0), estimate).mean() >= 0.95


def test_take_gets_the_start_and_the_body(take, start):
    assert take.meta["layout"] == "parsec" and "InitialPose.txt" in take.meta["start"]
    np.testing.assert_allclose(take.init.as_model_joints()[0], start.joints)
    assert list(take.init.frames) == [0]
    body = take.body
    assert body.radii["thigh"] == (90.0, 80.0) and body.radii["forearm"] == (40.0, 30.0)
    L = start.shape.lengths
    assert body.lengths["thigh"] == pytest.approx((L[2] + L[6]) / 2)
    assert body.lengths["head"] == pytest.approx(L[17])
    pose = inverse_kinematics(start.joints, body)
    model = forward_kinematics(pose, body).joints[0]
    assert np.linalg.norm(model - start.joints, axis=1).mean() < 25
    for frame in (0, 1):
        assert limb_points_inside(take.cameras, take.masks(frame), model).mean() >= 0.95


def test_tracking_both_frames_beats_the_start_and_stays_on_the_masks(take):
    config = swarmcap.TrackerConfig().with_(algorithm="rapso", particles=300, iterations=20, scale=0.5, seed=0)
    tracker = swarmcap.Tracker(take.cameras, take.body, config)
    pose0 = tracker.start(joints=take.init.as_model_joints()[0])
    for frame in range(take.frame_count):
        images, masks = take.images(frame), take.masks(frame)
        obs = tracker.preprocessor.observe(images, masks)
        f_start = tracker.fitness.evaluate(obs, pose0[None])[0]
        est = tracker.step_observation(obs)
        assert est.fitness < f_start - 0.002, (frame, est.fitness, f_start)
        inside = limb_points_inside(take.cameras, masks, est.joints)
        assert np.all(inside.mean(axis=1) >= 0.9), (frame, inside)


def test_track_command_runs_on_the_bundled_folder(tmp_path, capsys):
    assert main(["track", str(bundled_parsec()), "--out", str(tmp_path / "run"), "--quiet"]) == 0
    assert "2 frames" in capsys.readouterr().out
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["complete"] and summary["frames"] == 2 and summary["fitness_mean"] < 0.35
    track = read_joints_csv(tmp_path / "run" / "poses.csv")
    assert list(track.frames) == [0, 1] and set(track.names) == set(JOINT_NAMES)
    take = load_take(bundled_parsec())
    for frame in (0, 1):
        joints = track.as_model_joints()[frame]
        assert limb_points_inside(take.cameras, take.masks(frame), joints).mean() >= 0.9


def test_parsec_pictures_draw_both_frames(tmp_path):
    from swarmcap.app.parsec_pictures import parsec_pictures

    written = {}
    figures = parsec_pictures(tmp_path / "run", tmp_path / "pictures",
                              lambda path, img: written.__setitem__(path.name, img))
    assert sorted(written) == ["parsec_overlay_0000.png", "parsec_overlay_0001.png"]
    images = load_take(bundled_parsec()).images(0)
    for img in written.values():
        assert img.shape == (960, 1280, 3)                 # four 640x480 views
        view = cv2.cvtColor(images[0], cv2.COLOR_GRAY2BGR) if images[0].ndim == 2 else images[0]
        assert np.mean(np.any(img[100:480, :640] != view[100:], axis=2)) > 0.01   # the model is drawn
    assert all(b < a for a, b in zip(figures["f_start"], figures["f_tracked"]))
    assert all(x >= 0.9 for x in figures["inside"])
