"""The tracker on a short lab take: API, determinism, command line, resume, demo (workers: test_cluster)."""
import json

import numpy as np
import pytest

import swarmcap
from swarmcap import JOINT_NAMES, TrackerConfig, load_take, read_joints_csv
from swarmcap.app.cli import main as cli_main
from swarmcap.evaluate.metrics import frame_errors
from swarmcap.runs.whole_take import TrackRun, make_tracker, start_joints, take_body, track_take

FAST = dict(particles=80, iterations=6, scale=1.0)


def track_from_perturbed(take, config, frames=3, offset=(60.0, -50.0)):
    """Track ``frames`` frames from the take's start pose moved ``offset`` mm (78 mm) sideways.

    Returns (errors, frozen): per-frame mean joint error of the tracker, and of a tracker
    that stayed frozen at its start pose (mm)."""
    from swarmcap import forward_kinematics

    tracker = make_tracker(take, config)
    start = tracker.start(joints=start_joints(take))
    start[:2] += offset
    tracker.start(pose=start)
    held = forward_kinematics(start, tracker.body).joints[0]
    truth = take.ground_truth.as_model_joints()
    errors, frozen = [], []
    for i in range(frames):
        est = tracker.step(take.images(i))
        ok = np.all(np.isfinite(truth[i]), axis=1)
        errors.append(np.linalg.norm(est.joints[ok] - truth[i][ok], axis=1).mean())
        frozen.append(np.linalg.norm(held[ok] - truth[i][ok], axis=1).mean())
    return np.array(errors), np.array(frozen)


def assert_tracks(errors, frozen):
    """Better than standing still: the first frame already pulls the estimate in (a frozen
    tracker is 78 mm off there), and every frame beats the frozen start by a quarter (APF's
    first frame is 0.70 of it on PoCL 3.1 with AVX-512, 0.6 or less on PoCL 3.0 with AVX2)."""
    assert frozen[0] > 70.0
    assert np.all(errors < 0.75 * frozen), (errors, frozen)


def test_step_returns_an_estimate_near_the_truth(take):
    config = TrackerConfig(algorithm="rapso", seed=1, **FAST)
    tracker = make_tracker(take, config)
    start = tracker.start(joints=start_joints(take))
    assert start.shape == (swarmcap.POSE_SIZE,)
    truth = take.ground_truth.as_model_joints()
    errors = []
    for i in range(4):
        est = tracker.step(take.images(i))
        assert est.frame == i and est.pose.shape == (27,) and est.joints.shape == (15, 3)
        assert 0.0 <= est.fitness < 1.0
        # the swarm's and the limb-swap check's small swarms' (legs, arms: 30 each), in the same
        # launches; where a swapped swarm won, its estimate refined by 100 x (10 + 1)
        assert est.evaluations in ((80 + 2 * 30) * 7, (80 + 2 * 30) * 7 + 100 * 11)
        assert tracker.optimiser.main.n == 80 and [m.n for m in tracker.optimiser.mirrors] == [30, 30]
        assert est.observation_ms > 0 and est.optimisation_ms > 0
        ok = np.all(np.isfinite(truth[i]), axis=1)
        errors.append(np.linalg.norm(est.joints[ok] - truth[i][ok], axis=1).mean())
    assert np.mean(errors) < 45.0, errors          # standing still would average about 80 mm here


def test_step_needs_start_and_checks_images(take):
    tracker = make_tracker(take, TrackerConfig(**FAST))
    with pytest.raises(RuntimeError, match="start"):
        tracker.step(take.images(0))
    tracker.start(joints=start_joints(take))
    with pytest.raises(ValueError, match="cam"):
        tracker.step(take.images(0)[:3])


def test_same_seed_same_poses_other_seed_other_poses(take):
    def run(seed):
        return track_take(take, TrackerConfig(algorithm="rapso", seed=seed, **FAST), frames=3).poses
    a, b, c = run(5), run(5), run(6)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("algorithm", ["pso", "apso", "rapso", "apf"])
def test_every_algorithm_tracks_from_a_perturbed_start(take, algorithm):
    assert_tracks(*track_from_perturbed(take, TrackerConfig(algorithm=algorithm, seed=0, **FAST)))


def test_sub_swarms_track_from_a_perturbed_start(take):
    assert_tracks(*track_from_perturbed(take, TrackerConfig(algorithm="rapso", swarms=3, seed=0, **FAST)))


def test_the_per_frame_path_never_builds_kernels(take, monkeypatch):
    import pyopencl as cl

    tracker = make_tracker(take, TrackerConfig(**FAST))
    tracker.start(joints=start_joints(take))
    tracker.step(take.images(0))

    def forbidden(*args, **kwargs):
        raise AssertionError("an OpenCL program was built in the per-frame path")

    monkeypatch.setattr(cl, "Program", forbidden)
    monkeypatch.setattr(cl.Program, "build", forbidden, raising=False)
    for i in (1, 2):
        tracker.step(take.images(i))


def test_init_with_only_limb_joints(take_dir, tmp_path):
    """init.csv may name only the twelve limb joints; the body is fitted to them."""
    import shutil

    copy = tmp_path / "partial"
    shutil.copytree(take_dir, copy)
    init = read_joints_csv(copy / "init.csv")
    limbs = [n for n in JOINT_NAMES if n.split("_")[0] in ("hip", "knee", "ankle", "shoulder", "elbow", "wrist")]
    assert len(limbs) == 12
    joints = init.as_model_joints()[:1]
    keep = np.array([n in limbs for n in JOINT_NAMES])
    joints[:, ~keep] = np.nan
    swarmcap.write_joints_csv(copy / "init.csv", joints)
    take = load_take(copy)
    body = take_body(take)
    thighs = [np.linalg.norm(joints[0, JOINT_NAMES.index(f"hip_{s}")] - joints[0, JOINT_NAMES.index(f"knee_{s}")])
              for s in "lr"]
    assert body.lengths["thigh"] == pytest.approx(np.mean(thighs), rel=1e-6)
    assert_tracks(*track_from_perturbed(take, TrackerConfig(seed=0, **FAST)))


def test_errors_use_joints_present_in_both(take_dir, tmp_path):
    import shutil

    copy = tmp_path / "gt"
    shutil.copytree(take_dir, copy)
    gt = read_joints_csv(copy / "ground_truth.csv").as_model_joints()
    gt[:, JOINT_NAMES.index("head_top")] = np.nan
    gt[1] = np.nan                          # a frame without any ground truth
    swarmcap.write_joints_csv(copy / "ground_truth.csv", gt)
    result = track_take(load_take(copy), TrackerConfig(seed=0, **FAST), frames=3)
    assert np.isfinite(result.errors[0]) and np.isnan(result.errors[1]) and np.isfinite(result.errors[2])
    assert result.summary()["error"]["frames"] == 2


def _cli(*args):
    return cli_main([str(a) for a in args])


def test_track_command_writes_results_and_resumes(take_dir, tmp_path):
    common = ["track", take_dir, "--algorithm", "rapso", "--particles", 80, "--iterations", 6, "--scale", 1,
              "--seed", 2, "--quiet"]
    full = tmp_path / "full"
    assert _cli(*common, "--out", full) == 0
    summary = json.loads((full / "summary.json").read_text())
    assert summary["complete"] and summary["frames"] == 7
    assert summary["config"]["algorithm"] == "rapso" and summary["config"]["particles"] == 80
    assert summary["iterations_run"] == 6 and summary["evaluations_per_frame"] == 80 * 7
    assert set(summary["ms_per_frame"]) >= {"wall", "read", "observation", "optimisation"}
    assert summary["ms_per_frame"]["wall"] > 0 and summary["ms_per_frame"]["read"] > 0
    poses = read_joints_csv(full / "poses.csv")
    assert len(poses.frames) == 7 and poses.names == JOINT_NAMES
    # the summary's error is that of poses.csv against the ground truth, and it is well
    # below that of a tracker frozen on its frame 0 (the person walks on)
    truth = read_joints_csv(take_dir / "ground_truth.csv").as_model_joints()[:7]
    got = poses.as_model_joints()
    per_frame = frame_errors(got, truth)
    frozen = frame_errors(np.repeat(got[:1], 7, axis=0), truth)
    assert summary["error"]["mean_mm"] == pytest.approx(np.mean(per_frame), abs=0.1)
    assert summary["error"]["std_mm"] == pytest.approx(np.std(per_frame), abs=0.1)
    assert summary["error"]["mean_mm"] < 45.0, summary["error"]
    assert np.mean(per_frame[3:]) < 0.5 * np.mean(frozen[3:]), (per_frame, frozen)

    # an interrupted run: three frames, then the same command again goes on from there
    part = tmp_path / "part"
    take = load_take(take_dir)
    config = TrackerConfig(algorithm="rapso", particles=80, iterations=6, scale=1.0, seed=2)
    TrackRun(part, take, config, frames=None).save(track_take(take, config, frames=3))
    assert not json.loads((part / "summary.json").read_text())["complete"]
    assert _cli(*common, "--out", part) == 0
    np.testing.assert_allclose(read_joints_csv(part / "poses.csv").joints, poses.joints, atol=1e-3)

    # a run killed after its fourth frame leaves a checkpoint that the next run resumes from
    killed = TrackRun(tmp_path / "killed", take, config, frames=None, save_every_s=0.0)

    def die_after_four(est, snapshot):
        killed.on_frame(est, snapshot)
        if est.frame == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        track_take(take, config, on_frame=die_after_four)
    assert len(killed.load().frames) == 4
    again = TrackRun(tmp_path / "killed", take, config, frames=None).run(progress=False)
    np.testing.assert_allclose(again.joints, poses.joints, atol=1e-3)

    # a checkpoint of other settings is refused, naming the file
    with pytest.raises(ValueError, match="checkpoint.npz: made with other settings"):
        TrackRun(part, take, config.with_(seed=9), frames=None).load()
    assert _cli("track", take_dir, "--seed", 9, "--scale", 1, "--out", part, "--quiet") == 2


def test_track_command_reports_a_bad_take(tmp_path, capsys):
    assert _cli("track", tmp_path, "--out", tmp_path / "o", "--quiet") == 2
    assert "calibration.toml" in capsys.readouterr().err


def test_tracker_config_toml_merges_and_rejects(tmp_path):
    assert TrackerConfig() == TrackerConfig.load()      # one set of defaults: data/tracker.toml
    p = tmp_path / "t.toml"
    p.write_text('[tracker]\nparticles = 120\n[sigma]\n"knee_*" = 0.3\nroot_x = 10.0\n')
    cfg = TrackerConfig.load(p)
    assert cfg.particles == 120 and cfg.iterations == 20
    sig = dict(zip(swarmcap.LAYOUT.names, cfg.sigma))
    assert sig["knee_l"] == sig["knee_r"] == 0.3 and sig["root_x"] == 10.0 and sig["root_y"] == 30.0
    p.write_text("[fitness]\nw2 = 0.7\n[swarm]\nbeta = 7.0\n")
    cfg = TrackerConfig.load(p)
    assert cfg.fitness.w2 == 0.7 and cfg.fitness.w1 == 1.0
    assert cfg.swarm_config().beta == 7.0 and cfg.swarm_config().algorithm == "rapso"
    p.write_text("[swarm]\nparticles = 5\n")
    with pytest.raises(ValueError, match=r"unknown \[swarm\] keys \['particles'\].*belong in \[tracker\]"):
        TrackerConfig.load(p)
    p.write_text("[fitnes]\nw2 = 1\n")
    with pytest.raises(ValueError, match=r"unknown tables \['fitnes'\]"):
        TrackerConfig.load(p)
    p.write_text("[tracker]\nparticels = 1\n")
    with pytest.raises(ValueError, match=r"t.toml: unknown \[tracker\] keys \['particels'\]"):
        TrackerConfig.load(p)
    p.write_text('[sigma]\n"elbw_*" = 0.1\n')
    with pytest.raises(ValueError, match="matches no degree of freedom"):
        TrackerConfig.load(p)
    p.write_text("[preprocess]\nedge_band_px = 30.0\n")
    cfg = TrackerConfig.load(p)
    assert cfg.preprocess.edge_band_px == 30.0 and cfg.to_dict()["preprocess"]["edge_band_px"] == 30.0
    p.write_text("[preprocess]\nedge_band = 30.0\n")
    with pytest.raises(ValueError, match=r"unknown \[preprocess\] keys \['edge_band'\]"):
        TrackerConfig.load(p)


def check_demo_figures(out_dir, printed):
    """The demo's printed figures are those of the runs it wrote, and they are in range."""
    import re

    from swarmcap.mocap.keypoints import read_keypoints
    from swarmcap.evaluate.metrics import limb_errors
    from swarmcap.world.recordings import bundled_recording

    def number(pattern):
        m = re.search(pattern, printed)
        assert m, f"{pattern!r} not in the demo's output:\n{printed}"
        return [float(g) for g in m.groups()]

    # the lab take: the printed error is that of track/poses.csv against the ground truth, and
    # well below a tracker frozen on frame 0 (the subject walks about 40 mm a frame)
    take_dir = next((out_dir / "takes").iterdir())
    got = read_joints_csv(out_dir / "track" / "poses.csv").as_model_joints()
    truth = read_joints_csv(take_dir / "ground_truth.csv").as_model_joints()[: len(got)]
    per_frame = frame_errors(got, truth)
    frozen = frame_errors(np.repeat(got[:1], len(got), axis=0), truth)
    mean, std, worst = number(r"mean joint error ([\d.]+) ± ([\d.]+) mm \(max frame ([\d.]+) mm\)")
    assert (mean, std, worst) == pytest.approx((per_frame.mean(), per_frame.std(), per_frame.max()), abs=0.06)
    assert mean < 40.0 and mean < 0.5 * frozen.mean(), (per_frame, frozen)
    wall, read, observation, optimisation = number(r"([\d.]+) ms per frame end to end \(read ([\d.]+), "
                                                   r"observation ([\d.]+), optimisation ([\d.]+)\)")
    ms = json.loads((out_dir / "track" / "summary.json").read_text())["ms_per_frame"]
    assert (wall, read) == pytest.approx((ms["wall"], ms["read"]), abs=0.06) and 0 < optimisation < 60_000
    # PARSEC: tracking lowers f(x) from the start pose, and the limbs lie on the real masks
    frames = re.findall(r"frame \d+: f\(x\) ([\d.]+) at the start pose, ([\d.]+) tracked; ([\d.]+)% of limb", printed)
    assert len(frames) == 2
    for start, tracked, inside in ((float(a), float(b), float(c)) for a, b, c in frames):
        assert 0 < tracked <= start < 1 and inside > 90.0
    # the real trial from nothing: the printed error is that of real/poses.csv against the reference
    rec = bundled_recording("pose2sim_balancing")
    reference = read_keypoints(rec / "reference_frames_0-49.trc", load_take(rec).cameras).as_model_joints()
    real = limb_errors(read_joints_csv(out_dir / "real" / "poses.csv").as_model_joints(), reference).mean(axis=1)
    mean, worst = number(r"\(frames 0-1\): ([\d.]+) mm mean, worst frame ([\d.]+) mm")
    assert (mean, worst) == pytest.approx((real.mean(), real.max()), abs=0.06)
    assert len(real) == 2 and worst < 250.0, real
    # its speed leads with the end-to-end time, the rate a user gets (the parts overlap)
    wall, read = number(r"([\d.]+) ms per frame end to end \(read ([\d.]+), observation [\d.]+, optimisation "
                        r"[\d.]+, overlapped\)")
    ms = json.loads((out_dir / "real" / "summary.json").read_text())["ms_per_frame"]
    assert (wall, read) == pytest.approx((ms["wall"], ms["read"]), abs=0.06)


def test_demo_prints_accuracy_and_speed_and_draws(tmp_path, capsys):
    assert _cli("demo", "--out", tmp_path, "--take-frames", 4, "--real-frames", 2) == 0
    out = capsys.readouterr().out
    check_demo_figures(tmp_path, out)
    assert "rendering lab take" in out
    assert "RAPSO 300x20" in out and "mean joint error" in out and "ms per frame" in out
    pictures = sorted(p.name for p in (tmp_path / "pictures").iterdir())
    assert "error_per_joint.png" in pictures and "ankle_distance.png" in pictures
    assert any(p.startswith("overlay_") for p in pictures)
    assert {"parsec_overlay_0000.png", "parsec_overlay_0001.png"} <= set(pictures)   # the real PARSEC frames
    assert "PARSEC sequenceB" in out
    assert "Pose2Sim balancing trial" in out and "started by landmarks" in out and "re-initialisations" in out
    assert "real_overlay_0000.png" in pictures                                   # the real videos, from nothing
    import cv2

    overlay = cv2.imread(str(tmp_path / "pictures" / "overlay_0000.png"))
    assert overlay.shape == (1080, 1920, 3)      # four 960x540 views
    # a second run reuses the rendered take and the finished track
    assert _cli("demo", "--out", tmp_path, "--take-frames", 4, "--real-frames", 2) == 0
    assert "rendering" not in capsys.readouterr().out


def test_track_command_takes_init_and_body_files(take_dir, tmp_path):
    import shutil

    bare = tmp_path / "bare"
    shutil.copytree(take_dir, bare)
    (bare / "init.csv").rename(tmp_path / "start.csv")
    # without init.csv the take is tracked from nothing, through its own background/ plates
    (tmp_path / "small_search.toml").write_text("[init]\nheadings = 8\nhypotheses = 2\nrounds = 1\n"
                                                "particles = 100\niterations = 10\nresolve_frames = 1\n")
    assert _cli("track", bare, "--out", tmp_path / "o1", "--quiet", "--scale", 2, "--frames", 1, "--particles", 40,
                "--iterations", 4, "--config", tmp_path / "small_search.toml") == 0
    assert json.loads((tmp_path / "o1" / "summary.json").read_text())["start"]["start"]["method"] == "search"
    body = swarmcap.default_body().with_lengths(thigh=455.0)
    body.save(tmp_path / "body.toml")
    assert _cli("track", bare, "--out", tmp_path / "o2", "--quiet", "--scale", 1, "--frames", 2, "--particles", 60,
                "--iterations", 4, "--init", tmp_path / "start.csv", "--body", tmp_path / "body.toml") == 0
    summary = json.loads((tmp_path / "o2" / "summary.json").read_text())
    assert summary["init"].endswith("start.csv") and summary["body"].endswith("body.toml")
    assert summary["frames"] == 2 and summary["error"]["mean_mm"] < 150
    J = read_joints_csv(tmp_path / "o2" / "poses.csv").as_model_joints()
    thigh = np.linalg.norm(J[:, JOINT_NAMES.index("hip_l")] - J[:, JOINT_NAMES.index("knee_l")], axis=1)
    np.testing.assert_allclose(thigh, 455.0, atol=0.01)      # the given body, not one fitted to init
