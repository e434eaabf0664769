"""The synthetic lab: take folder, rig geometry, paths, subject, determinism, CLI."""
from __future__ import annotations

import math
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest

from swarmcap.lab import layout
from swarmcap.lab.subject import PRESETS, build_subject, make_subject
from swarmcap.lab.synth import fill_gaps_linearly, main, make_take, prepare_lab
from swarmcap.mocap import bundled, load_motion
from swarmcap.world.pose import JOINT_INDEX, JOINT_NAMES
from swarmcap.world.take import load_take

CMU = bundled("cmu_02_01/02_01.amc")
TRC = bundled("opensim_rajagopal_walk/motion_capture_walk.trc")
TINY = 0.125  # 240x135


@pytest.fixture(scope="module")
def straight_take(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("lab") / "straight"
    return make_take(CMU, out, frames=5, path="straight", scale=TINY, seed=1, progress=False)


def _png_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*.png"))}


def test_take_reads_back(straight_take):
    take = load_take(straight_take)
    assert take.frame_count == 5
    assert take.cameras.names == ["cam1", "cam2", "cam3", "cam4"]
    assert all(c.size == (240, 135) for c in take.cameras)
    imgs = take.images(4)
    assert all(im.shape == (135, 240, 3) and im.dtype == np.uint8 for im in imgs)
    assert take.masks(0) is None                       # truth masks are not the tracker's masks
    assert len(take.backgrounds()) == 4
    meta = tomllib.loads((straight_take / "meta.toml").read_text())
    assert meta["image_scale"] == TINY and meta["size"] == [240, 135] and meta["full_size"] == [1920, 1080]
    assert meta["fps"] == 25.0 and meta["seed"] == 1 and meta["path"] == "straight"
    assert take.ground_truth.joints.shape == (5, 15, 3)
    np.testing.assert_allclose(take.init.as_model_joints()[0], take.ground_truth.as_model_joints()[0], atol=1e-3)
    for cam in take.cameras:
        assert len(list((straight_take / "truth_masks" / cam.name).glob("*.png"))) == 5
    # the calibration at the rendered size is the full-size rig scaled
    full = layout.lab_cameras()
    for a, b in zip(take.cameras, full):
        np.testing.assert_allclose(a.matrix, b.scaled(TINY).matrix, rtol=1e-9)


def test_true_joints_fall_in_true_silhouettes(straight_take):
    take = load_take(straight_take)
    gt = take.ground_truth.as_model_joints()
    for i in range(take.frame_count):
        uv = take.cameras.project(gt[i])
        for k, cam in enumerate(take.cameras):
            mask = cv2.imread(str(straight_take / "truth_masks" / cam.name / f"{i:06d}.png"), cv2.IMREAD_GRAYSCALE)
            assert 0 < np.count_nonzero(mask) < 0.2 * mask.size
            dist = cv2.distanceTransform(np.where(mask > 0, 0, 255).astype(np.uint8), cv2.DIST_L2, 5)
            for j, (u, v) in enumerate(uv[k]):
                x, y = int(round(u)), int(round(v))
                assert 0 <= x < cam.size[0] and 0 <= y < cam.size[1], (cam.name, JOINT_NAMES[j])
                assert dist[y, x] <= 2.0, f"frame {i} {cam.name} {JOINT_NAMES[j]} {dist[y, x]:.1f} px outside"


def test_rendered_view_differs_from_plate_where_the_subject_is(straight_take):
    take = load_take(straight_take)
    plate = take.backgrounds()[0].astype(int)
    img = take.images(2)[0].astype(int)
    mask = cv2.imread(str(straight_take / "truth_masks" / "cam1" / "000002.png"), cv2.IMREAD_GRAYSCALE) > 0
    diff = np.abs(img - plate).max(axis=2)
    assert diff[mask].mean() > 3 * diff[~mask].mean()


def test_same_seed_same_bytes_other_seed_differs(tmp_path):
    a = make_take(CMU, tmp_path / "a", frames=2, scale=TINY, seed=7, progress=False)
    b = make_take(CMU, tmp_path / "b", frames=2, scale=TINY, seed=7, progress=False)
    c = make_take(CMU, tmp_path / "c", frames=2, scale=TINY, seed=8, progress=False)
    pa, pb, pc = _png_bytes(a), _png_bytes(b), _png_bytes(c)
    assert len(pa) == 4 * (2 + 2) + 4 and pa == pb
    assert pa["views/cam1/000000.png"] != pc["views/cam1/000000.png"]
    assert (a / "ground_truth.csv").read_text() == (b / "ground_truth.csv").read_text()
    assert not list(tmp_path.glob(".*tmp"))            # no temporary folder left behind


def test_existing_folder_needs_overwrite(tmp_path, straight_take):
    out = tmp_path / "t"
    out.mkdir()
    with pytest.raises(FileExistsError):
        make_take(CMU, out, frames=1, scale=TINY, progress=False)
    make_take(CMU, out, frames=1, scale=TINY, progress=False, overwrite=True)
    assert load_take(out).frame_count == 1


def _heading(joints: np.ndarray) -> np.ndarray:
    p = joints[:, JOINT_INDEX["pelvis"], :2]
    d = p[-1] - p[0]
    return d / np.linalg.norm(d)


def _angle(a, b) -> float:
    return math.degrees(math.acos(np.clip(abs(np.dot(a, b)) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))


@pytest.mark.parametrize("source", [CMU, TRC])
def test_paths_follow_camera_axis_and_room_diagonal(source):
    m = load_motion(source).resample(25.0)
    room = layout.Room()
    cams = layout.lab_cameras(room)
    c = {cam.name: cam.center[:2] for cam in cams}
    straight = layout.place_walk(m.joints, "straight", room).apply(m.joints)
    diagonal = layout.place_walk(m.joints, "diagonal", room).apply(m.joints)
    # straight: along the line joining the opposite cameras cam1 and cam3, through the centre
    assert _angle(_heading(straight), c["cam3"] - c["cam1"]) < 3.0
    assert _angle(_heading(straight), c["cam4"] - c["cam2"]) > 85.0
    # diagonal: along the line joining two non-adjacent corners (45 degrees to the camera axes)
    corner = np.array([room.width, room.depth])
    assert _angle(_heading(diagonal), corner) < 3.0
    assert 40.0 < _angle(_heading(diagonal), c["cam3"] - c["cam1"]) < 50.0
    for placed in (straight, diagonal):
        pel = placed[:, JOINT_INDEX["pelvis"]]
        mid = (pel[0, :2] + pel[-1, :2]) / 2
        assert np.linalg.norm(mid - np.array(room.aim[:2])) < 1.0
        np.testing.assert_allclose(placed[..., 2], m.joints[..., 2])        # heights kept
        # rigid: pairwise distances preserved
        d0 = np.linalg.norm(m.joints[3, 0] - m.joints[3, 8])
        assert abs(np.linalg.norm(placed[3, 0] - placed[3, 8]) - d0) < 1e-6 or np.isnan(d0)
    # the whole walk is in every camera's image for both paths
    for placed in (straight, diagonal):
        pts = fill_gaps_linearly(placed).reshape(-1, 3)
        uv = cams.project(pts)
        assert np.all((uv[..., 0] > 0) & (uv[..., 0] < 1920) & (uv[..., 1] > 0) & (uv[..., 1] < 1080))


def test_rig_geometry():
    room = layout.Room()
    cams = layout.lab_cameras(room)
    assert all(c.size == (1920, 1080) for c in cams)
    centres = {c.name: c.center for c in cams}
    for c in cams:
        assert 2300 < c.center[2] < 2700
        hfov = 2 * math.degrees(math.atan(960 / c.matrix[0, 0]))
        assert 55 < hfov < 70
        assert 0 < np.abs(c.dist).max() < 0.1                                # small distortion
        u, v = c.project(np.array([room.aim]))[0]
        assert abs(u - 960) < 20 and abs(v - 540) < 20                       # aimed at the centre
    a = centres["cam3"][:2] - centres["cam1"][:2]
    b = centres["cam4"][:2] - centres["cam2"][:2]
    assert 85 < _angle(a, b) <= 90
    with pytest.raises(ValueError, match="aspect"):
        layout.lab_cameras(room, (500, 300))


def test_subject_is_not_the_cone_model():
    m = load_motion(CMU).resample(25.0)
    joints = m.joints[10]
    shape = make_subject("average")
    prims = build_subject(joints, shape)
    assert prims.contains(joints).all()                    # every joint inside the body
    radii = 1.0 / np.linalg.norm(prims.inv, axis=2)        # (P, 3) semi-axes
    limbs = radii[:, 0] < 100                              # limb pieces: elliptical cross-sections
    assert np.any(np.abs(radii[limbs, 0] / radii[limbs, 1] - 1) > 0.05)
    assert shape.chest[0] > 1.2 * shape.chest[1]           # torso wider than deep
    broad = make_subject("broad")
    assert broad.chest[0] > shape.chest[0] and set(PRESETS) >= {"average", "slim", "broad"}
    varied = [make_subject("average", np.random.default_rng(s)) for s in (0, 1)]
    assert varied[0] != varied[1] and varied[0] == make_subject("average", np.random.default_rng(0))
    # a foot points forward from the ankle along the given walking direction
    fwd = np.array([0.0, 1.0, 0.0])
    p = build_subject(joints, shape, forward=fwd)
    ahead = joints[JOINT_INDEX["ankle_l"]] + 150 * fwd
    ahead[2] = 40.0
    behind = joints[JOINT_INDEX["ankle_l"]] - 150 * fwd
    behind[2] = 40.0
    assert p.contains(ahead[None])[0] and not p.contains(behind[None])[0]


def test_motion_without_head_top_renders():
    renderer, placed, _, _ = prepare_lab(TRC, frames=2, scale=TINY, path="diagonal")
    assert np.isnan(placed[:, JOINT_INDEX["head_top"]]).all()
    images, masks = renderer.frame(1)
    assert all(np.count_nonzero(mk) > 50 for mk in masks)


def test_cli_main(tmp_path, capsys):
    out = tmp_path / "cli"
    rc = main(["--motion", str(CMU), "--out", str(out), "--frames", "2", "--size", "240x135",
               "--path", "diagonal", "--seed", "3", "--noise", "low", "--subject", "slim", "--quiet"])
    assert rc == 0 and str(out) in capsys.readouterr().out
    meta = tomllib.loads((out / "meta.toml").read_text())
    assert meta["path"] == "diagonal" and meta["subject"] == "slim" and meta["noise"] == "low"
    assert load_take(out).frame_count == 2
    with pytest.raises(SystemExit):
        main(["--motion", str(CMU), "--out", str(tmp_path / "x"), "--size", "500x300"])
    assert main(["--motion", str(CMU), "--out", str(tmp_path / "y"), "--frames", "9999", "--size", "240x135"]) == 2
    assert main(["--motion", str(CMU), "--out", str(tmp_path / "z"), "--noise", "loud", "--size", "240x135"]) == 2


def test_standard_takes_say_what_was_chosen_on_them():
    from swarmcap.lab.standard_takes import HELD_OUT_TAKES, STANDARD_TAKES, TUNING_TAKES

    for name, take in STANDARD_TAKES.items():
        assert isinstance(take.chosen, tuple) and all(isinstance(c, str) and c for c in take.chosen), name
        assert take.held_out == (not take.chosen)
    assert len(HELD_OUT_TAKES) >= 2 and all(STANDARD_TAKES[n].held_out for n in HELD_OUT_TAKES)
    for name in TUNING_TAKES:
        assert "edge band" in STANDARD_TAKES[name].chosen
    # the RAPSO smoothing, arm radii, arm Sigma_0 and edge weight were chosen on the walks
    for name in ("opensim_straight", "opensim_diagonal", "cmu_straight", "cmu_diagonal"):
        assert {"rapso smoothing", "arm radii", "arm Sigma_0", "edge weight w2"} <= set(STANDARD_TAKES[name].chosen)


def test_accuracy_cells_carry_the_seed_spread_and_the_takes_their_labels():
    from swarmcap.bench.accuracy import aggregate, markdown, take_labels

    rows = [{"take": "cmu_straight", "algorithm": "rapso", "particles": 300, "iterations": 20, "seed": s,
             "mean_mm": m, "std_mm": 5.0, "max_mm": x, "optimisation_ms": 30.0, "evaluations": 6300}
            for s, m, x in ((2, 40.0, 90.0), (0, 30.0, 50.0), (1, 35.0, 60.0))]
    (cell,) = aggregate(rows)
    assert cell["seed_means_mm"] == [30.0, 35.0, 40.0]
    assert (cell["seed_min_mm"], cell["seed_max_mm"]) == (30.0, 40.0)
    assert cell["seed_std_mm"] == pytest.approx(np.std([30.0, 35.0, 40.0]))
    assert (cell["max_frame_mm"], cell["worst_seed"]) == (90.0, 2)
    md = markdown([cell], ["cmu_straight"])
    assert "30.0-40.0 (4.1); 90 (s2)" in md and "| cmu_straight | rapso smoothing" in md
    labels = take_labels(["cmu49slim_straight", "cmu_straight"])
    assert labels["cmu49slim_straight"]["chosen"] == [] and labels["cmu49slim_straight"]["held_out"]
    assert not labels["cmu_straight"]["held_out"]


def test_the_session_cache_renders_a_take_once_per_arguments(lab_take):
    a = lab_take(frames=1, scale=TINY, seed=11)
    assert lab_take(frames=1, scale=TINY, seed=11) == a                 # the same folder, not rendered again
    b = lab_take(frames=1, scale=TINY, seed=12)
    assert b != a and (a / "calibration.toml").exists() and (b / "calibration.toml").exists()
    assert sorted(p.name for p in (a / "views").iterdir()) == sorted(p.name for p in (b / "views").iterdir())
