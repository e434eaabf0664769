"""Tracking without plates or a start: learned plates, the voting hull, the search for the
person, the front/back resolution, re-initialisation, and the real Pose2Sim trial."""
from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

import swarmcap
from swarmcap import TrackerConfig, load_take
from swarmcap.app.cli import main as cli_main
from swarmcap.mocap.keypoints import read_keypoints
from swarmcap.start.auto_init import InitConfig, mirrored
from swarmcap.runs.prepare import prepare
from swarmcap.evaluate.metrics import limb_errors
from swarmcap.track.recovery import FitMonitor, RecoveryConfig, swapped
from swarmcap.vision.evidence import EvidenceConfig
from swarmcap.vision.background import BackgroundConfig, RecordingBackground
from swarmcap.vision.carving import VoxelGrid
from swarmcap.world.pose import JOINT_NAMES, LAYOUT
from swarmcap.world.recordings import bundled_recording

#: a small search and few samples: the tests check behaviour, not the defaults' accuracy
SMALL = dict(particles=100, iterations=8, scale=0.5, seed=0)
SMALL_INIT = InitConfig(headings=12, hypotheses=3, rounds=2, particles=150, iterations=15, resolve_frames=3)
SMALL_BG = BackgroundConfig(samples=12, hull_passes=1, model_passes=0, hull_voxel=100)


@pytest.fixture(scope="module")
def walk(diagonal_walk_dir) -> Path:
    """Twelve frames of the CMU walk, 480x270, with plates and ground truth (shared: read only)."""
    return diagonal_walk_dir


def _bare(walk: Path, tmp: Path, keep_init: bool = False) -> Path:
    """A copy of the walk without plates (and without start joints unless ``keep_init``)."""
    copy = tmp / "bare"
    shutil.copytree(walk, copy, ignore=shutil.ignore_patterns("background", "truth_masks"))
    if not keep_init:
        (copy / "init.csv").unlink()
    return copy


def _errors(result, take) -> np.ndarray:
    truth = take.ground_truth.as_model_joints()[: len(result.joints)]
    ok = np.isfinite(truth)
    return np.array([np.linalg.norm(np.where(ok[t], result.joints[t] - truth[t], 0), axis=1)
                     [np.all(ok[t], axis=1)].mean() for t in range(len(truth))])


# ---------------------------------------------------------------- plates

def test_masked_median_is_the_median_of_the_free_samples():
    rng = np.random.default_rng(0)
    K, V, H, W = 9, 2, 5, 7
    samples = rng.integers(0, 256, (K, V, H, W, 3), dtype=np.uint8)
    covered = rng.random((K, V, H, W)) < 0.4
    covered[:, 0, 0, 0] = True                      # never free: the plain median
    cams = swarmcap.CameraGroup(swarmcap.Camera(f"c{v}", (W, H), np.diag([50.0, 50.0, 1.0])) for v in range(V))
    bg = RecordingBackground(samples, np.arange(K), cams)
    plates, stats = bg.plates(covered, min_samples=1)
    for v in range(V):
        data = samples[:, v].astype(float)
        data[covered[:, v]] = np.nan
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            expect = np.nanmedian(data, axis=0)
        expect[np.isnan(expect)] = np.median(samples[:, v], axis=0)[np.isnan(expect)]
        free = (~covered[:, v]).sum(axis=0)
        even = (free % 2 == 0)[..., None] & (covered[:, v].sum(axis=0) % 2 == 1)[..., None]
        # an odd number of covered samples shifts the median by at most one rank
        sorted_free = np.sort(np.where(covered[:, v][..., None], np.nan, samples[:, v]), axis=0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")                  # all-NaN where no sample is free
            gap = np.nanmax(np.abs(np.diff(sorted_free, axis=0)), axis=0)
        tol = np.where(even, np.nan_to_num(gap, nan=255), 0.51)
        assert np.all(np.abs(plates[v] - expect) <= tol + 0.51)
    assert stats.unknown[0] == pytest.approx(1 / (H * W)) and stats.samples == K
    np.testing.assert_array_equal(bg.plates()[0][1], np.median(samples[:, 1], axis=0).round().astype(np.uint8))


def test_model_masking_removes_the_ghost_of_a_person_who_stays(walk):
    """Seven of twelve samples show the person at one place (a subject who stays put): the
    plain median keeps them there, and so do plates masked by the visual hull (subtracted
    from that ghost, the staying person is invisible); masking by the body model at each
    sample's pose shows the empty scene, and the pixels no sample showed free are reported."""
    from swarmcap.runs.prepare import _margin, hull_plates, model_covered

    take = load_take(walk)
    config = TrackerConfig(**SMALL).with_(background=BackgroundConfig(hull_passes=1, hull_voxel=100))
    cams = take.cameras.scaled(config.scale)
    frames = [0] * 7 + [2, 4, 6, 8, 10]
    samples = np.stack([[cv2.resize(im, c.size, interpolation=cv2.INTER_AREA) for im, c in zip(take.images(i), cams)]
                        for i in frames])
    bg = RecordingBackground(samples, np.arange(len(frames)), cams)
    truth = [cv2.resize(b, c.size, interpolation=cv2.INTER_AREA).astype(float) for b, c in zip(take.backgrounds(), cams)]
    person = [cv2.resize(cv2.imread(str(walk / "truth_masks" / c.name / "000000.png"), 0), c.size,
                         interpolation=cv2.INTER_AREA) > 127 for c in cams]
    body = swarmcap.fit_body(take.init.frame(0))
    gt = take.ground_truth.as_model_joints()
    poses = {k: swarmcap.inverse_kinematics(gt[f], body) for k, f in enumerate(frames)}
    plain, _ = bg.plates()
    hulled, _ = hull_plates(bg, config)
    masked, stats = bg.plates(model_covered(bg, poses, body, _margin(config, cams[0].size)), min_samples=3)
    for v in range(len(cams)):
        gain = np.median(masked[v] / np.maximum(truth[v], 1.0))

        def err(plate):
            return np.abs(plate - gain * truth[v]).max(axis=2)

        assert np.median(err(plain[v])[person[v]]) > 30 and np.median(err(hulled[v])[person[v]]) > 30
        # where some samples showed the scene free, the plate is the scene; where none did
        # (the walker passes close by too), the pixel is reported unknown, not left as a ghost
        unknown = stats.unknown_masks[v]
        clean = err(masked[v]) < 20
        assert np.median(err(masked[v])[person[v] & ~unknown]) < 16          # sensor noise and gain drift
        assert np.mean((clean | unknown)[person[v]]) > 0.95, v
    assert max(stats.unknown) < 0.05


@pytest.mark.parametrize("person_masks,last", [("model", "model pass 1"), ("segmenter", "segmenter"),
                                               ("auto", "segmenter")])
def test_learned_plates_from_a_take(walk, tmp_path, person_masks, last):
    take = load_take(_bare(walk, tmp_path, keep_init=True))
    config = TrackerConfig(**SMALL).with_(background=BackgroundConfig(samples=10, hull_passes=1, model_passes=1,
                                                                      hull_voxel=100, person_masks=person_masks))
    start = prepare(take, config)          # "auto" evidence on a take without plates: the learned evidence
    assert [p["source"] for p in start.report["background"]["passes"]] == ["median", "hull pass 1", last]
    assert start.report["background"]["person_masks"] == ("model" if person_masks == "model" else "segmenter")
    assert start.always is not None and len(start.always) == 4      # both mask what stays covered
    assert start.report["start"]["method"] == "start joints"
    assert len(start.plates) == 4 and start.plates[0].shape == (135, 240, 3)


# ---------------------------------------------------------------- the hull

def test_voting_hull_contains_the_person_and_survives_one_bad_view(walk):
    take = load_take(walk)
    truth_masks = [cv2.imread(str(walk / "truth_masks" / c.name / "000000.png"), 0) for c in take.cameras]
    sil = np.stack([m > 127 for m in truth_masks]).astype(np.uint8)
    grid = VoxelGrid.around_cameras(take.cameras, voxel=60)
    occ = grid.largest_blob(grid.occupancy(sil, misses=1))
    pts = grid.points(occ)
    joints = take.ground_truth.as_model_joints()[0]
    trunk_and_legs = [JOINT_NAMES.index(n) for n in ("pelvis", "hip_l", "hip_r", "knee_l", "knee_r", "ankle_l",
                                                       "ankle_r", "neck", "shoulder_l", "shoulder_r")]
    near = np.min(np.linalg.norm(joints[trunk_and_legs][:, None] - pts[None], axis=2), axis=1)
    assert np.all(near < 80), near          # inside or next to the hull (thin forearms may carve away)
    assert 40 < len(pts) * 0.06 ** 3 * 1000 < 800                    # litres: a person, not a room
    cover = grid.cover(occ)
    assert np.mean([(c & (s > 0)).sum() / s.sum() for c, s in zip(cover, sil)]) > 0.9
    strict = grid.largest_blob(grid.occupancy(sil))
    assert 0 < strict.sum() < occ.sum()
    holed = sil.copy()
    holed[0] = 0                                                     # one view sees nothing at all
    assert grid.occupancy(holed).sum() == 0
    assert grid.largest_blob(grid.occupancy(holed, misses=1)).sum() >= 0.5 * strict.sum()


# ---------------------------------------------------------------- the search

def test_mirrored_swaps_left_and_right():
    pose = LAYOUT.rest.copy()
    pose[LAYOUT.index("hip_l_flex")], pose[LAYOUT.index("knee_r")] = 0.5, 0.9
    m = mirrored(pose)
    assert m[LAYOUT.index("hip_r_flex")] == 0.5 and m[LAYOUT.index("knee_l")] == 0.9
    body = swarmcap.default_body()
    a = swarmcap.forward_kinematics(pose, body).joints[0]
    b = swarmcap.forward_kinematics(m, body).joints[0]
    # the mirror image about the body's sagittal plane (yaw 0: the x = x_root plane)
    b_back = b.copy()
    b_back[:, 0] = 2 * pose[0] - b[:, 0]
    for n in ("knee", "ankle", "hip"):
        np.testing.assert_allclose(a[JOINT_NAMES.index(f"{n}_l")], b_back[JOINT_NAMES.index(f"{n}_r")], atol=1e-6)
    np.testing.assert_allclose(mirrored(m), pose, atol=1e-12)


def test_no_start_finds_the_person_and_tracks(walk, tmp_path):
    take = load_take(_bare(walk, tmp_path))
    assert take.init is None and take.backgrounds() is None
    # the heading search (background evidence: the lab's rendered people are not for BlazePose)
    config = TrackerConfig(**{**SMALL, "scale": 1.0}).with_(init=SMALL_INIT, background=SMALL_BG,
                                                            evidence=EvidenceConfig(kind="background"))
    result = swarmcap.track_take(take, config, frames=8)
    start = result.start["start"]
    assert start["method"] == "search" and len(start["hypotheses"]) >= 1
    assert start["travel"]["walking"] and start["travel"]["speed_mm_s"] > 300  # a walker
    assert "visual hull" in result.start["body"]["source"]
    assert abs(result.start["body"]["height_mm"] - 1750) < 150
    truth = load_take(walk)
    true_start = swarmcap.inverse_kinematics(truth.init.as_model_joints()[0], swarmcap.fit_body(truth.init.frame(0)))
    gap = abs((result.poses[0, 3] - true_start[3] + np.pi) % (2 * np.pi) - np.pi)
    assert np.degrees(gap) < 45                                         # facing the right way
    assert np.linalg.norm(result.poses[0, :2] - true_start[:2]) < 200   # in the right place
    errors = _errors(result, take)
    assert np.all(errors < 200) and errors[-3:].mean() < 110, errors   # and tracking it


def test_front_and_back_are_told_apart_over_the_first_frames(walk, tmp_path):
    """The correct start and the same person turned around are both given as hypotheses;
    tracking over the first frames prefers the correct one."""
    from swarmcap.start.auto_init import Hypothesis
    from swarmcap.runs.prepare import resolve
    from swarmcap.runs.whole_take import make_tracker, start_joints

    take = load_take(walk)
    tracker = make_tracker(take, TrackerConfig(**SMALL))
    right = tracker.start(joints=start_joints(take))
    turned = right.copy()
    turned[3] += np.pi
    chosen, means = resolve(tracker, take, [Hypothesis(turned, 0.0), Hypothesis(right, 0.0)], 6)
    assert chosen == 1 and means[1] < means[0]


# ---------------------------------------------------------------- recovery

def test_monitor_flags_a_jump_not_the_noise():
    mon = FitMonitor(RecoveryConfig(warmup=5, patience=2, cooldown=3))
    rng = np.random.default_rng(0)
    assert not any(mon.should_search(0.30 + 0.005 * rng.standard_normal()) for _ in range(20))
    assert not mon.should_search(0.45)          # one bad frame is not enough (patience 2)
    resumed = FitMonitor(RecoveryConfig(warmup=5, patience=2, cooldown=3))
    resumed.restore(json.loads(json.dumps(mon.state())))      # as a resumed run of several people takes it back
    assert resumed.should_search(0.46) and not FitMonitor(RecoveryConfig(warmup=5, patience=2)).should_search(0.46)
    assert mon.should_search(0.46)
    assert not mon.should_search(0.47)          # cooling down after a search
    off = FitMonitor(RecoveryConfig(enabled=False, warmup=5))
    assert not any(off.should_search(f) for f in [0.3] * 10 + [0.9] * 5)


def test_a_lost_tracker_is_re_initialised(walk):
    from swarmcap.runs.whole_take import make_tracker, start_joints

    take = load_take(walk)
    truth = take.ground_truth.as_model_joints()
    config = TrackerConfig(**SMALL).with_(init=SMALL_INIT, recovery=RecoveryConfig(warmup=3, patience=1))
    tracker = make_tracker(take, config)
    tracker.start(joints=start_joints(take))
    events, errors = [], []
    for i in range(10):
        if i == 5:                               # knock it 700 mm off and turn it round
            tracker._last = tracker._last.copy()
            tracker._last[:2] += (500.0, 500.0)
            tracker._last[3] += 2.0
        est = tracker.step(take.images(i))
        events.append(est.recovery)
        errors.append(np.nanmean(np.linalg.norm(est.joints - truth[i], axis=1)))
    assert "adopted" in events[5:7], events
    assert max(errors[:5]) < 100 and errors[-1] < 100, np.round(errors)


def test_swapped_puts_each_limb_where_the_other_was():
    pose = LAYOUT.rest.copy()
    pose[LAYOUT.index("hip_l_flex")], pose[LAYOUT.index("knee_r")] = 0.5, 0.9
    pose[LAYOUT.index("shoulder_l_flex")], pose[LAYOUT.index("elbow_l")] = 0.4, 0.7
    body = swarmcap.default_body()
    a = swarmcap.forward_kinematics(pose, body).joints[0]
    for pair, moved, kept in (("legs", ("knee", "ankle"), ("elbow", "wrist")),
                              ("arms", ("elbow", "wrist"), ("knee", "ankle"))):
        s = swapped(pose, pair)
        b = swarmcap.forward_kinematics(s, body).joints[0]
        b_back = b.copy()
        b_back[:, 0] = 2 * pose[0] - b[:, 0]       # mirrored about the sagittal plane (yaw 0)
        for n in moved:
            np.testing.assert_allclose(a[JOINT_NAMES.index(f"{n}_l")], b_back[JOINT_NAMES.index(f"{n}_r")], atol=1e-6)
        for n in kept:
            np.testing.assert_allclose(a[JOINT_NAMES.index(f"{n}_l")], b[JOINT_NAMES.index(f"{n}_l")], atol=1e-9)
        np.testing.assert_allclose(swapped(s, pair), pose, atol=1e-12)
    with pytest.raises(ValueError, match="unknown limb pair"):
        swapped(pose, "wings")
    with pytest.raises(ValueError, match="unknown swaps"):
        RecoveryConfig(swaps=("legs", "tail"))


@pytest.mark.parametrize("swaps", [("legs", "arms"), ()])
def test_legs_swapped_left_for_right_are_swapped_back(walk, swaps):
    """A walker's legs put on the wrong sides mid-take cost the fit too little for the
    monitor (its search is off here); the swap check puts them back in that frame, and
    without it that frame's estimate keeps them swapped."""
    from swarmcap.runs.whole_take import make_tracker, start_joints

    take = load_take(walk)
    truth = take.ground_truth.as_model_joints()
    legs = [JOINT_NAMES.index(f"{n}_{s}") for n in ("knee", "ankle") for s in "lr"]
    config = TrackerConfig(**SMALL).with_(recovery=RecoveryConfig(jump=1.0, min_coverage=0.0, swaps=swaps))
    tracker = make_tracker(take, config)
    tracker.start(joints=start_joints(take))
    events, errors = [], []
    for i in range(12):
        if i == 6:                               # the legs apart: put each where the other is
            tracker._last = swapped(tracker._last, "legs")
        est = tracker.step(take.images(i))
        events.append(est.recovery)
        errors.append(np.linalg.norm(est.joints[legs] - truth[i][legs], axis=1).mean())
    assert max(errors[:6]) < 80, np.round(errors)
    if swaps:
        assert events[6] == "swapped" and errors[6] < 80 and max(errors[7:]) < 80, (events, np.round(errors))
    else:
        assert events == [""] * 12 and errors[6] > 120, np.round(errors)


# ---------------------------------------------------------------- the real recording

REC = bundled_recording("pose2sim_balancing")


def test_real_trial_from_the_reference_start(tmp_path):
    """``swarmcap track`` on the shipped folder, started from the reference's frame 0."""
    cfg = tmp_path / "fast.toml"
    cfg.write_text("[tracker]\nparticles = 120\niterations = 8\n[background]\nsamples = 16\nhull_passes = 1\n"
                   "model_passes = 0\n")
    out = tmp_path / "run"
    rc = cli_main(["track", str(REC), "--scale", "4", "--frames", "12", "--init",
                   str(REC / "reference_frames_0-49.trc"), "--config", str(cfg), "--out", str(out), "--quiet"])
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 12 and summary["start"]["start"]["method"] == "start joints"
    assert [p["source"] for p in summary["start"]["background"]["passes"]] == ["median", "hull pass 1", "segmenter"]
    assert (out / "start" / "plates" / "cam01.png").exists() and (out / "body.toml").exists()
    take = load_take(REC)
    ref = read_keypoints(REC / "reference_frames_0-49.trc", take.cameras).as_model_joints()
    got = swarmcap.read_joints_csv(out / "poses.csv").as_model_joints()
    err = limb_errors(got, ref).mean(axis=1)                             # (12,) mm
    # The person sways about 12 mm a frame: a tracker stuck on its frame 0 is 140 mm off by
    # frame 11, and one that follows stays near its frame-0 offset from the landmarks.
    frozen = limb_errors(np.repeat(got[:1], len(got), axis=0), ref).mean(axis=1)
    assert frozen[-1] > 120, frozen
    assert np.all(err < 65), np.round(err, 1)
    # (on PoCL 3.1 with AVX-512 frame 8 sits at 0.50-0.52 of the frozen error, both runtimes)
    assert np.mean(err[8:]) < 0.5 * np.mean(frozen[8:]) and np.all(err[8:] < 0.6 * frozen[8:]), \
        (np.round(err, 1), np.round(frozen, 1))


def test_real_trial_resumes_with_its_saved_start(tmp_path, monkeypatch):
    """A run killed after two frames goes on from its checkpoint with the plates and start
    it saved (they are not learned again), and ends with the poses of an uninterrupted run."""
    import swarmcap.runs.whole_take as whole

    cfg = tmp_path / "fast.toml"
    cfg.write_text("[tracker]\nparticles = 60\niterations = 4\n[background]\nsamples = 8\nhull_passes = 1\n"
                   "model_passes = 0\n")
    args = ["track", str(REC), "--scale", "8", "--init", str(REC / "reference_frames_0-49.trc"), "--config",
            str(cfg), "--quiet", "--frames", "3"]
    assert cli_main(args + ["--out", str(tmp_path / "once")]) == 0
    part = tmp_path / "part"
    original = whole.track_take

    def killed_after_two(*a, on_frame=None, **k):
        def hook(est, snapshot):
            on_frame(est, snapshot)
            if est.frame == 1:
                raise KeyboardInterrupt
        return original(*a, on_frame=hook, **k)

    monkeypatch.setattr(whole, "track_take", killed_after_two)
    monkeypatch.setattr(whole.TrackRun, "on_frame", lambda self, est, snap: self.save(snap()))
    with pytest.raises(KeyboardInterrupt):
        cli_main(args + ["--out", str(part)])
    monkeypatch.undo()
    assert len(np.load(part / "checkpoint.npz")["poses"]) == 2
    plates = (part / "start" / "plates" / "cam02.png").read_bytes()

    def no(*a, **k):
        raise AssertionError("the start was prepared again instead of being read back")

    monkeypatch.setattr(whole, "prepare", no)
    assert cli_main(args + ["--out", str(part)]) == 0
    assert (part / "start" / "plates" / "cam02.png").read_bytes() == plates
    np.testing.assert_allclose(swarmcap.read_joints_csv(part / "poses.csv").joints,
                               swarmcap.read_joints_csv(tmp_path / "once" / "poses.csv").joints, atol=1e-3)
    # --restart starts over: the start is learned again, not read back
    with pytest.raises(AssertionError, match="prepared again"):
        cli_main(args + ["--out", str(part), "--restart"])
    assert not (part / "checkpoint.npz").exists() and not (part / "start" / "start.json").exists()


def test_widths_are_fitted_to_silhouettes_of_a_known_body():
    """Silhouettes of the cone model itself with narrow shoulders and hips: starting from the
    default widths, the fit comes most of the way to the true ones."""
    from swarmcap.lab.model_scenes import corner_cameras, model_observation
    from swarmcap.start.shape import fit_widths
    from swarmcap.world.kinematics import rest_pose

    cams = corner_cameras(640, 360)
    start = swarmcap.default_body()
    truth = start.with_lengths(shoulder_half_width=150.0, hip_half_width=80.0)
    poses = []
    for k, (abd, flex) in enumerate(((0.4, 0.0), (1.2, 0.3), (0.8, -0.4))):
        p = rest_pose(truth, yaw=0.7 * k)
        p[LAYOUT.index("shoulder_l_abd")] = p[LAYOUT.index("shoulder_r_abd")] = abd
        p[LAYOUT.index("hip_l_flex")], p[LAYOUT.index("hip_r_flex")] = flex, -flex
        poses.append(p)
    observations = [model_observation(cams, 0.5, p, truth, dilate=0) for p in poses]
    fitness = swarmcap.Fitness(cams, start)
    config = TrackerConfig(particles=100, iterations=10)
    tracker_like = swarmcap.swarm.make_optimiser
    factory = lambda: tracker_like(config.swarm_config().with_(swarms=1), dim=LAYOUT.size, lower=LAYOUT.lower,
                                   upper=LAYOUT.upper, periodic=LAYOUT.periodic)
    fit = fit_widths(fitness, factory, observations, poses, start, config.sigma_array * 0.3, np.random.default_rng(0))
    assert fit.fitness_after < fit.fitness_before
    for name, true in (("shoulder_half_width", 150.0), ("hip_half_width", 80.0)):
        before = abs(start.lengths[name] - true)
        assert abs(fit.body.lengths[name] - true) < 0.5 * before, (name, fit.body.lengths[name])
    assert fit.body.lengths["upper_arm"] == start.lengths["upper_arm"]          # lengths are left alone
