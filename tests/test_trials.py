"""Recordings as other tools lay them out: the real Pose2Sim trial, Qualisys and TOML
calibrations (units), keypoint TRCs, Anipose and EasyMocap folders, and bad input."""
from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

import swarmcap
from calibration_files import write_easymocap_yaml
from swarmcap import TakeError, load_calibration, load_take
from swarmcap.mocap.keypoints import read_keypoints, visible_fraction
from swarmcap.world.calibration import CalibrationError, calibration_toml
from swarmcap.world.recordings import bundled_recording

REC = bundled_recording("pose2sim_balancing")
QCA = REC / "calibration" / "Calib.qca.txt"
P2S_TOML = REC / "calibration" / "Calib_qualisys.toml"
REFERENCE = REC / "reference_frames_0-49.trc"


@pytest.fixture(scope="module")
def trial():
    return load_take(REC)


def test_pose2sim_trial_opens_as_shipped(trial):
    assert trial.meta["layout"] == "pose2sim"
    assert trial.cameras.names == ["cam01", "cam02", "cam03", "cam04"]
    assert trial.frame_count == 100 and trial.fps == 60.0
    assert all(c.size == (1088, 1920) for c in trial.cameras)
    assert any("Calib.qca.txt" in n for n in trial.notes)
    text = " ".join(trial.warnings)
    assert "cam01.mp4: 1080x1920" in text and "cam02.mp4: 1080x1920" in text and "padded back by 8 x 0" in text
    assert "Calib_qualisys.toml differs" in text and "k1" in text


def test_padded_frames_keep_the_decoded_pixels(trial):
    images = trial.images(3)
    cap = cv2.VideoCapture(str(REC / "videos" / "cam01.mp4"))
    for _ in range(4):
        ok, raw = cap.read()
    assert ok and raw.shape == (1920, 1080, 3)
    np.testing.assert_array_equal(images[0][:, :1080], raw)
    np.testing.assert_array_equal(images[0][:, 1080:], np.repeat(raw[:, -1:], 8, axis=1))
    assert images[2].shape == (1920, 1088, 3)


def test_padded_frames_decode_at_the_working_scale(trial):
    """The 1080-wide videos are decoded at 1/4 (not whole, then resized) and padded by 2 px,
    as the full-size frames are by 8; their content matches the full frame resized."""
    small = trial.images(3, scale=0.25)
    assert [im.shape for im in small] == [(480, 272, 3)] * 4
    full = trial.images(3)[0][:, :1080]
    resized = cv2.resize(full, (270, 480), interpolation=cv2.INTER_AREA)
    assert np.mean(np.abs(small[0][:, :270].astype(int) - resized.astype(int))) < 4.0
    np.testing.assert_array_equal(small[0][:, 270:], np.repeat(small[0][:, 269:270], 2, axis=1))


def test_qualisys_reader_matches_pose2sims_conversion():
    qca, p2s = load_calibration(QCA), load_calibration(P2S_TOML)
    assert any("metres" in n for n in p2s.notes)
    for a, b in zip(qca, p2s):
        assert a.size == b.size == (1088, 1920)
        np.testing.assert_allclose(a.center, b.center, atol=0.01)          # mm
        np.testing.assert_allclose(a.rotation, b.rotation, atol=1e-6)
        np.testing.assert_allclose(a.matrix, b.matrix, rtol=1e-6)
        # the TOML's distortion is the .qca.txt's divided by 64 (see SOURCE.md)
        np.testing.assert_allclose(b.dist[:4] * 64, a.dist[:4], rtol=0.02, atol=2e-4)
    # the cameras look at the subject: the reference's joints project into every image
    joints = read_keypoints(REFERENCE, qca).as_model_joints()[0]
    assert visible_fraction(joints, qca) == 1.0


def test_toml_units_detected_and_declared(tmp_path):
    metres = load_calibration(P2S_TOML)
    text = calibration_toml(metres)                       # ours: [metadata] units = "mm"
    (tmp_path / "ours.toml").write_text(text)
    np.testing.assert_allclose(load_calibration(tmp_path / "ours.toml")[0].tvec, metres[0].tvec)
    undeclared = text.replace('units = "mm"', "")         # mm without a declaration: detected
    (tmp_path / "mm.toml").write_text(undeclared)
    mm = load_calibration(tmp_path / "mm.toml")
    assert any("millimetres" in n for n in mm.notes)
    np.testing.assert_allclose(mm[0].tvec, metres[0].tvec)
    (tmp_path / "bad.toml").write_text(text.replace('units = "mm"', 'units = "furlongs"'))
    with pytest.raises(CalibrationError, match="furlongs"):
        load_calibration(tmp_path / "bad.toml")


def test_qualisys_errors_name_the_field(tmp_path):
    bad = tmp_path / "bad.qca.txt"
    bad.write_text(QCA.read_text().replace('focalLengthU="107599.671875"', 'focalLengthU="wide"'))
    with pytest.raises(CalibrationError, match=r"cam01.*focalLengthU"):
        load_calibration(bad)
    (tmp_path / "trunc.qca.txt").write_text(QCA.read_text()[:900])
    with pytest.raises(CalibrationError, match="trunc.qca.txt"):
        load_calibration(tmp_path / "trunc.qca.txt")


def test_keypoint_trc_maps_openpose_names(trial):
    ref = read_keypoints(REFERENCE, trial.cameras)
    joints = ref.as_model_joints()
    assert joints.shape == (50, 15, 3) and np.all(np.isfinite(joints))
    J = dict(zip(swarmcap.JOINT_NAMES, joints[0]))
    assert J["head_top"][2] > J["neck"][2] > J["pelvis"][2] > J["knee_l"][2] > J["ankle_l"][2]   # Z up, mm
    assert 1500 < J["head_top"][2] - min(J["ankle_l"][2], J["ankle_r"][2]) + 100 < 2000
    np.testing.assert_allclose(J["pelvis"], (J["hip_l"] + J["hip_r"]) / 2)


def test_keypoints_with_too_few_names_or_wrong_calibration(tmp_path, trial):
    lines = REFERENCE.read_text().splitlines()
    names = ["RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "Neck", "Head", "RShoulder", "RElbow", "RWrist",
             "LShoulder", "LElbow", "LWrist"]
    header = lines[3]
    for k, n in enumerate(names[:10]):
        header = header.replace(f"\t{n}\t", f"\tmarker{k}\t")
    (tmp_path / "few.trc").write_text("\n".join(lines[:3] + [header] + lines[4:]) + "\n")
    with pytest.raises(ValueError, match="few.trc: only 4 of its keypoints"):
        read_keypoints(tmp_path / "few.trc", trial.cameras)
    far = [c for c in load_calibration(QCA)]
    moved = swarmcap.CameraGroup(swarmcap.Camera(c.name, c.size, c.matrix, c.dist, c.rvec, c.tvec + [0, 0, -9e4])
                                 for c in far)
    with pytest.raises(ValueError, match="outside the cameras' views"):
        read_keypoints(REFERENCE, moved)


# ---------------------------------------------------------------- small synthetic trials

def _cameras(n=3, size=(64, 48)):
    from swarmcap.lab.model_scenes import corner_cameras

    return swarmcap.CameraGroup(corner_cameras(*size).cameras[:n])


def _video(path: Path, frames: int, size=(64, 48), fps=25.0, seed=0):
    path.parent.mkdir(parents=True, exist_ok=True)
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    assert w.isOpened()
    rng = np.random.default_rng(seed)
    for _ in range(frames):
        w.write(rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8))
    w.release()


def _pose2sim(root: Path, names=("cam_1", "cam_2", "cam_3"), videos=("cam01", "cam02", "cam03"), frames=5, **kw):
    cams = _cameras(len(names))
    renamed = swarmcap.CameraGroup(swarmcap.Camera(n, c.size, c.matrix, c.dist, c.rvec, c.tvec) for n, c in zip(names, cams))
    (root / "calibration").mkdir(parents=True)
    (root / "calibration" / "Calib.toml").write_text(calibration_toml(renamed))
    for k, v in enumerate(videos):
        _video(root / "videos" / f"{v}.mp4", frames, seed=k, **kw)
    return root


def test_synthetic_pose2sim_trial_matches_names_by_number(tmp_path):
    take = load_take(_pose2sim(tmp_path / "t"))
    assert take.cameras.names == ["cam_1", "cam_2", "cam_3"] and take.frame_count == 5 and take.fps == 25.0
    assert take.images(4)[2].shape == (48, 64, 3)


def test_session_calibration_in_the_parent_and_extra_video(tmp_path):
    root = _pose2sim(tmp_path / "session" / "trial1")
    shutil.move(root / "calibration", tmp_path / "session" / "calibration")
    _video(root / "videos" / "spare.mp4", 5)
    take = load_take(root)
    assert take.frame_count == 5 and any("spare.mp4: no camera" in w for w in take.warnings)


def test_bad_trials_get_clear_errors(tmp_path):
    root = _pose2sim(tmp_path / "missing")
    (root / "videos" / "cam02.mp4").unlink()
    with pytest.raises(TakeError, match=r"no video for camera\(s\) 'cam_2'"):
        load_take(root)
    root = _pose2sim(tmp_path / "lengths")
    _video(root / "videos" / "cam03.mp4", 7)
    with pytest.raises(TakeError, match=r"different numbers of frames \(cam01.mp4: 5, cam02.mp4: 5, cam03.mp4: 7\)"):
        load_take(root)
    root = _pose2sim(tmp_path / "rates")
    _video(root / "videos" / "cam01.mp4", 5, fps=30.0)
    with pytest.raises(TakeError, match="different frame rates"):
        load_take(root)
    root = _pose2sim(tmp_path / "garbage")
    (root / "videos" / "cam02.mp4").write_bytes(b"not a video at all" * 100)
    with pytest.raises(TakeError, match="cam02.mp4: cannot open video"):
        load_take(root)
    root = _pose2sim(tmp_path / "size")
    _video(root / "videos" / "cam01.mp4", 5, size=(40, 48))
    with pytest.raises(TakeError, match="frames are 40x48 but calibration camera 'cam_1' is 64x48"):
        load_take(root)
    root = _pose2sim(tmp_path / "nocal")
    (root / "calibration" / "Calib.toml").unlink()
    with pytest.raises(TakeError, match="no calibration file"):
        load_take(root)
    root = _pose2sim(tmp_path / "two")
    shutil.copy(root / "calibration" / "Calib.toml", root / "calibration" / "Other.toml")
    with pytest.raises(TakeError, match="choose one with --calibration"):
        load_take(root)
    assert load_take(root, calibration=root / "calibration" / "Other.toml").frame_count == 5


def test_downscaled_videos_scale_the_cameras(tmp_path):
    root = tmp_path / "half"
    cams = _cameras(2, size=(128, 96))
    (root / "calibration").mkdir(parents=True)
    (root / "calibration" / "calibration.toml").write_text(calibration_toml(cams))
    for c in cams:
        _video(root / "videos-raw" / f"{c.name}.mp4", 3, size=(64, 48))
    take = load_take(root)
    assert take.meta["layout"] == "anipose"
    assert all(c.size == (64, 48) for c in take.cameras)
    np.testing.assert_allclose(take.cameras[0].matrix[0, 0], cams[0].matrix[0, 0] / 2)


def test_easymocap_folder(tmp_path):
    cams = _cameras(2)
    write_easymocap_yaml(tmp_path, cams)
    for c in cams:
        _video(tmp_path / "videos" / f"{c.name}.mp4", 4)
    take = load_take(tmp_path)
    assert take.meta["layout"] == "easymocap" and take.frame_count == 4
    np.testing.assert_allclose(take.cameras[1].center, cams[1].center, atol=1e-6)
