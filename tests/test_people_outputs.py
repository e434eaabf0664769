"""Run folders of several people: poses.csv with a person column, load_people, and every
output (export, report, render, plots, opensim) per person, on a two-person lab take's truth."""
from __future__ import annotations

import builtins
import json
import re

import cv2
import numpy as np
import pytest

from runfactory import write_run
from swarmcap.app.cli import main
from swarmcap.export.markers import MARKER_NAMES, from_y_up
from swarmcap.export.run import RunError, load_people, load_run
from swarmcap.lab.synth import make_take
from swarmcap.mocap import bundled
from swarmcap.mocap.trc import read_trc
from swarmcap.world.body import fit_body
from swarmcap.world.ik import inverse_kinematics
from swarmcap.world.joints_csv import joints_csv_text, people_csv_text, read_joints_csv, read_people_csv
from swarmcap.world.kinematics import forward_kinematics
from swarmcap.runs.run_folder import PERSON_COLOURS, PersonFiles, colour_bgr, write_people_layout
from swarmcap.world.pose import JOINT_NAMES, LAYOUT
from swarmcap.world.take import load_take

FRAMES = 6
#: person 1 enters at frame 1: their folder's poses.csv starts there
FIRST = {0: 0, 1: 1}


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """A two-person run written by ``write_people_layout`` from the truth of a synthetic
    two-person take: poses fitted to each person's true joints by inverse kinematics,
    joints from forward kinematics (what a tracker writes); truth kept for comparison."""
    root = tmp_path_factory.mktemp("people")
    take_dir = make_take(bundled("cmu_02_01/02_01.amc"), root / "take", frames=FRAMES, path="straight", scale=0.125,
                         seed=2, progress=False, people=2)
    take = load_take(take_dir)
    people, truth, joints = [], {}, {}
    for k, track in enumerate(take.people_truth):
        J = track.as_model_joints()
        f0 = FIRST[k]
        body = fit_body({n: J[f0, j] for j, n in enumerate(JOINT_NAMES) if np.all(np.isfinite(J[f0, j]))})
        poses, prev = [], None
        for f in range(f0, FRAMES):
            prev = inverse_kinematics(J[f], body, init=prev)
            poses.append(prev)
        poses = np.array(poses)
        fk = forward_kinematics(poses, body).joints
        rng = np.random.default_rng(k)
        n = len(poses)
        people.append(PersonFiles(id=k, frames=np.arange(f0, FRAMES), joints=fk, poses=poses, body=body,
                                   fitness=0.1 + 0.05 * k + 0.01 * rng.random(n), observation_ms=10 + rng.random(n),
                                   optimisation_ms=30 + rng.random(n)))
        truth[k], joints[k] = J[f0:], fk
    summary = {"take": str(take_dir), "fps": 25.0, "smoothing": "none", "max_gap": 10,
               "config": {"algorithm": "rapso", "particles": 300, "iterations": 20}}
    run_dir = write_people_layout(root / "run", people, summary, identity_swaps=0)
    return {"run": run_dir, "take": take_dir, "truth": truth, "joints": joints, "people": people}


def _near(truth: np.ndarray, got: np.ndarray, mm: float = 25.0) -> None:
    """``got`` is within ``mm`` of the known true joints (IK fits them to a few mm)."""
    ok = np.all(np.isfinite(truth), axis=-1)
    assert ok.sum() > 0.9 * ok.size - FRAMES          # person 1's head top was never recorded
    d = np.linalg.norm(got[ok] - truth[ok], axis=-1)
    assert d.max() < mm, d.max()


# ------------------------------------------------------------------ poses.csv and the folder


def test_poses_csv_has_the_person_column_and_round_trips(pair):
    top = pair["run"] / "poses.csv"
    assert top.read_text().splitlines()[0] == "frame,person,joint,x,y,z"
    people = read_people_csv(top)
    assert sorted(people) == [0, 1]
    for k, track in people.items():
        assert list(track.frames) == list(range(FIRST[k], FRAMES))
        np.testing.assert_allclose(track.as_model_joints(), pair["joints"][k], atol=0.01)
        _near(pair["truth"][k], track.as_model_joints())
        # the person's own folder holds the same joints, as a run of one person
        own = read_joints_csv(pair["run"] / f"person{k}" / "poses.csv")
        np.testing.assert_allclose(own.as_model_joints(), pair["joints"][k], atol=0.01)
    with pytest.raises(ValueError, match=r"holds 2 people \(ids 0, 1\)"):
        read_joints_csv(top)
    np.testing.assert_allclose(read_joints_csv(top, person=1).joints, people[1].joints)
    # rows by frame, then person
    rows = [ln.split(",")[:2] for ln in top.read_text().splitlines()[1:]]
    assert rows == sorted(rows, key=lambda r: (int(r[0]), int(r[1])))
    summary = json.loads((pair["run"] / "summary.json").read_text())
    assert summary["identity_swaps"] == 0
    assert summary["people"] == [
        {"id": 0, "folder": "person0", "first_frame": 0, "last_frame": 5, "frames": 6, "colour": PERSON_COLOURS[0]},
        {"id": 1, "folder": "person1", "first_frame": 1, "last_frame": 5, "frames": 5, "colour": PERSON_COLOURS[1]}]
    for name in ("poses.csv", "checkpoint.npz", "summary.json", "body.toml"):
        assert (pair["run"] / "person1" / name).is_file()


def test_old_files_without_the_person_column_read_as_person_0(tmp_path):
    joints = np.random.default_rng(3).normal(size=(3, 15, 3)) * 400
    old = joints_csv_text(joints, frames=[4, 5, 6], person=None)
    assert old.splitlines()[0] == "frame,joint,x,y,z"
    (tmp_path / "old.csv").write_text(old)
    people = read_people_csv(tmp_path / "old.csv")
    assert list(people) == [0] and list(people[0].frames) == [4, 5, 6]
    np.testing.assert_allclose(people[0].as_model_joints(), joints, atol=5e-4)
    # a run folder of the old layout still loads, as person 0
    run_dir = write_run(tmp_path / "run")
    new = load_run(run_dir).joints
    csv = run_dir / "poses.csv"
    csv.write_text(joints_csv_text(read_joints_csv(csv).as_model_joints(), frames=np.arange(40), person=None))
    assert csv.read_text().startswith("frame,joint,x,y,z\n")
    people = load_people(run_dir)
    assert [(p.id, p.folder) for p in people] == [(0, ".")]
    np.testing.assert_allclose(people[0].run.joints, new)


@pytest.mark.parametrize("cell, why", [("x", "person must be a non-negative integer id, got 'x'"),
                                       ("-1", "person must be a non-negative integer id, got '-1'"),
                                       ("", "person must be a non-negative integer id, got ''")])
def test_a_bad_person_cell_names_the_file_and_line(tmp_path, cell, why):
    bad = tmp_path / "bad.csv"
    bad.write_text(f"frame,person,joint,x,y,z\n0,0,pelvis,1,2,3\n\n0,{cell},hip_l,1,2,3\n")
    with pytest.raises(ValueError, match=re.escape(f"bad.csv: line 4: {why}")):
        read_people_csv(bad)
    run_dir = write_run(tmp_path / "run")
    (run_dir / "poses.csv").write_text(bad.read_text())
    with pytest.raises(RunError, match=re.escape(f"poses.csv: line 4: {why}")):
        load_run(run_dir)
    bad.write_text("frame,persons,joint,x,y,z\n0,0,pelvis,1,2,3\n")
    with pytest.raises(ValueError, match=r"bad.csv: line 1: header must be frame,person,joint,x,y,z"):
        read_people_csv(bad)


def test_load_people_and_load_run(pair, tmp_path):
    people = load_people(pair["run"])
    assert [(p.id, p.folder, p.colour) for p in people] == [(0, "person0", PERSON_COLOURS[0]),
                                                             (1, "person1", PERSON_COLOURS[1])]
    p1 = people[1].run
    assert list(p1.frames) == [1, 2, 3, 4, 5] and p1.fps == 25.0
    # checkpoint rows are frames 0..5; person 1's start at frame 1
    np.testing.assert_allclose(p1.poses, pair["people"][1].poses)
    np.testing.assert_allclose(p1.fitness, pair["people"][1].fitness)
    with pytest.raises(RunError, match=r"a run of 2 people; read one of .*person0, .*person1"):
        load_run(pair["run"])
    np.testing.assert_allclose(load_run(pair["run"], person=1).joints, p1.joints)
    np.testing.assert_allclose(load_run(pair["run"] / "person1").joints, p1.joints)
    with pytest.raises(RunError, match="no person 7; its people are ids 0, 1"):
        load_run(pair["run"], person=7)
    # a single-person run: no people key, or a list of one with folder "."
    one = write_run(tmp_path / "one")
    assert [(p.id, p.folder) for p in load_people(one)] == [(0, ".")]
    summary = json.loads((one / "summary.json").read_text())
    summary["people"] = [{"id": 0, "folder": ".", "colour": "#123456"}]
    (one / "summary.json").write_text(json.dumps(summary))
    assert [(p.id, p.folder, p.colour) for p in load_people(one)] == [(0, ".", "#123456")]
    assert load_run(one, person=0).frames.shape == (40,)
    with pytest.raises(RunError, match="a run of one person"):
        load_run(one, person=1)
    summary["people"] = [{"id": 0, "folder": "person0"}, {"id": 0, "folder": "person1"}]
    (one / "summary.json").write_text(json.dumps(summary))
    with pytest.raises(RunError, match=r"summary.json: people\[1\].id 0 appears twice"):
        load_people(one)


def test_writer_refuses_bad_people(tmp_path, pair):
    p = pair["people"][0]
    with pytest.raises(ValueError, match="person ids must be distinct"):
        write_people_layout(tmp_path / "r", [p, p])
    with pytest.raises(ValueError, match=r"joints must have shape \(6, 15, 3\)"):
        write_people_layout(tmp_path / "r", [PersonFiles(id=0, frames=p.frames, joints=p.joints[:3])])
    assert not (tmp_path / "r" / "summary.json").exists()


# ------------------------------------------------------------------ exports


def test_trc_is_one_file_per_person(pair, tmp_path, capsys):
    out = tmp_path / "walk.trc"
    assert main(["export", str(pair["run"]), "--out", str(out)]) == 0
    assert "TRC of 2 people" in capsys.readouterr().out
    assert not out.exists()
    for k in (0, 1):
        path = tmp_path / f"walk_person{k}.trc"
        lines = path.read_text().split("\n")
        assert lines[0].split("\t")[3] == path.name
        header = dict(zip(lines[1].split("\t"), lines[2].split("\t")))
        assert header["NumFrames"] == str(FRAMES - FIRST[k]) and header["OrigDataStartFrame"] == str(FIRST[k] + 1)
        assert lines[6].split("\t")[0] == str(FIRST[k] + 1)        # frame numbers from the take's, + 1
        markers = read_trc(path)
        assert markers.names == MARKER_NAMES
        world = from_y_up(markers.positions)
        np.testing.assert_allclose(world, pair["joints"][k], atol=0.01)
        _near(pair["truth"][k], world)
    # --person K: that person alone, under the name given
    assert main(["export", str(pair["run"]), "--person", "1", "--out", str(tmp_path / "one.trc")]) == 0
    np.testing.assert_allclose(from_y_up(read_trc(tmp_path / "one.trc").positions), pair["joints"][1], atol=0.01)


@pytest.mark.filterwarnings("ignore:No analog data found")
def test_c3d_is_one_file_with_prefixed_markers(pair, tmp_path):
    import c3d

    out = tmp_path / "walk.c3d"
    assert main(["export", str(pair["run"]), "--out", str(out)]) == 0
    with open(out, "rb") as fh:
        reader = c3d.Reader(fh)
        labels = [s.strip() for s in reader.point_labels]
        frames = [(i, p.copy()) for i, p, _ in reader.read_frames()]
    assert labels == [f"P{k}_{n}" for k in (0, 1) for n in MARKER_NAMES]
    assert [i for i, _ in frames] == list(range(1, FRAMES + 1))
    pts = np.stack([p for _, p in frames])
    M = len(MARKER_NAMES)
    np.testing.assert_allclose(pts[:, :M, :3], pair["joints"][0], atol=0.01)
    np.testing.assert_allclose(pts[1:, M:, :3], pair["joints"][1], atol=0.01)
    _near(pair["truth"][1], pts[1:, M:, :3])
    assert np.all(pts[0, M:, 3] == -1)                 # person 1 is not there at frame 0: invalid
    assert np.all(pts[1:, M:, 3] > 0) and np.all(pts[:, :M, 3] > 0)


def test_json_records_carry_the_person(pair, tmp_path):
    out = tmp_path / "walk.json"
    assert main(["export", str(pair["run"]), "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert [p["id"] for p in doc["people"]] == [0, 1] and doc["people"][1]["first_frame"] == 1
    recs = doc["frames"]
    assert [(r["frame"], r["person"]) for r in recs] == [(f, k) for f in range(FRAMES) for k in (0, 1) if f >= FIRST[k]]
    for r in recs:
        k, t = r["person"], r["frame"] - FIRST[r["person"]]
        got = np.array([r["joints"][n] for n in JOINT_NAMES])
        np.testing.assert_allclose(got, pair["joints"][k][t], atol=0.01)
        np.testing.assert_allclose(r["pose"], pair["people"][k].poses[t], atol=1e-9)


def test_bvh_and_joint_angles_are_one_file_per_person(pair, tmp_path):
    assert main(["export", str(pair["run"]), "--out", str(tmp_path / "walk.bvh")]) == 0
    assert main(["export", str(pair["run"]), "--out", str(tmp_path / "angles.csv")]) == 0
    for k in (0, 1):
        bvh = (tmp_path / f"walk_person{k}.bvh").read_text()
        assert f"Frames: {FRAMES - FIRST[k]}" in bvh
        rows = (tmp_path / f"angles_person{k}.csv").read_text().splitlines()
        assert rows[0].split(",")[:3] == ["frame", "time_s", LAYOUT.names[0]]
        table = np.array([[float(v) for v in r.split(",")] for r in rows[1:]])
        assert list(table[:, 0]) == list(range(FIRST[k], FRAMES))
        is_angle = np.array([a in ("x", "y", "z") for a in LAYOUT.axes])
        want = np.where(is_angle, np.degrees(pair["people"][k].poses), pair["people"][k].poses)
        np.testing.assert_allclose(table[:, 2:2 + LAYOUT.size], want, atol=0.01)
    assert not (tmp_path / "walk.bvh").exists() and not (tmp_path / "angles.csv").exists()


def test_single_person_exports_keep_their_names(tmp_path):
    run_dir = write_run(tmp_path / "run")
    assert main(["export", str(run_dir), "--out", str(tmp_path / "walk.trc")]) == 0
    assert (tmp_path / "walk.trc").exists() and not list(tmp_path.glob("walk_person*"))
    assert main(["export", str(run_dir), "--out", str(tmp_path / "walk.json")]) == 0
    doc = json.loads((tmp_path / "walk.json").read_text())
    assert "people" not in doc and "person" not in doc["frames"][0]


# ------------------------------------------------------------------ pictures


def _colour_pixels(img: np.ndarray, colour: str, tol: int = 12) -> int:
    return int(np.all(np.abs(img.astype(int) - np.array(colour_bgr(colour))) <= tol, axis=2).sum())


def test_each_person_is_drawn_in_their_colour(pair):
    from swarmcap.app.draw import mosaic
    from swarmcap.app.render import columns_for, people_picture

    take = load_take(pair["take"])
    people = load_people(pair["run"])
    H = 2 * take.cameras[0].size[1]                    # the views: 2 x 2 under the caption

    def views(frame):
        return people_picture(take, people, frame, None, columns_for(take))[-H:]

    plain = mosaic(take.images(3), columns_for(take))
    counts = {c: _colour_pixels(views(3), c) for c in PERSON_COLOURS[:2]}
    for colour in PERSON_COLOURS[:2]:
        assert counts[colour] > 100, counts
        assert _colour_pixels(plain, colour) < 5, colour       # the colours are the models', not the scene's
    # person 1 enters at frame 1: at frame 0 only person 0's colour
    assert _colour_pixels(views(0), PERSON_COLOURS[0]) > 100
    assert _colour_pixels(views(0), PERSON_COLOURS[1]) < 5


def test_render_draws_every_person_over_the_whole_take(pair, tmp_path, capsys):
    from swarmcap.app.draw import mosaic
    from swarmcap.app.render import columns_for, people_picture
    from swarmcap.app.runview import people_truth_of

    video = tmp_path / "pair.mp4"
    assert main(["render", str(pair["run"]), "--video", str(video), "--quiet"]) == 0
    said = capsys.readouterr().out
    assert f"{FRAMES} frames" in said and PERSON_COLOURS[1] in said
    cap = cv2.VideoCapture(str(video))
    frames = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img.astype(int))
    assert len(frames) == FRAMES
    take, people = load_take(pair["take"]), load_people(pair["run"])
    truths = people_truth_of(people, take)
    H = 2 * take.cameras[0].size[1]
    for f in (0, 3, 5):
        want = people_picture(take, people, f, truths, columns_for(take)).astype(int)
        assert frames[f].shape == want.shape
        drawn = np.abs(want[-H:] - mosaic(take.images(f), columns_for(take))).max(axis=2) > 40
        err = np.abs(frames[f][-H:] - want[-H:]).max(axis=2)
        # mp4v blurs edges: most drawn pixels come back close (0.9 here; 0.57 with one person left out)
        assert drawn.sum() > 200 and np.mean(err[drawn] < 40) > 0.8, (f, np.mean(err[drawn] < 40))


def test_plots_have_a_line_per_person_in_their_colour(pair):
    from swarmcap.app.plots import people_plots
    from swarmcap.app.runview import people_truth_of

    people = load_people(pair["run"])
    truths = people_truth_of(people, load_take(pair["take"]))
    assert truths[0][0] == 0 and truths[1][0] == 1
    np.testing.assert_allclose(truths[1][1], pair["truth"][1])
    plots = people_plots(people, truths)
    assert set(plots) == {"error_per_person", "ankle_distance", "fitness", "ms_per_frame"}
    for name, png in plots.items():
        img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
        for colour in PERSON_COLOURS[:2]:
            assert _colour_pixels(img, colour, tol=20) > 30, (name, colour)


def test_truth_is_matched_to_people_whatever_their_ids(pair):
    from swarmcap.app.runview import people_truth_of
    from swarmcap.export.run import Person

    people = load_people(pair["run"])
    swapped = [Person(1, people[0].run, people[0].colour), Person(0, people[1].run, people[1].colour)]
    truths = people_truth_of(swapped, load_take(pair["take"]))
    assert truths[1][0] == 0 and truths[0][0] == 1


def test_report_has_every_person_in_their_colour(pair, tmp_path, capsys):
    out = tmp_path / "report.html"
    assert main(["report", str(pair["run"]), "--out", str(out), "--overlays", "2", "--quiet"]) == 0
    assert "2 people" in capsys.readouterr().out
    page = out.read_text()
    assert "<h2>People</h2>" in page and page.count("<h2>Plots</h2>") == 1
    table = page.split("<h2>People</h2>", 1)[1].split("</table>", 1)[0]
    rows = re.findall(r"<tr style=\"border-left: 6px solid (#[0-9A-Fa-f]{6})\">(.*?)</tr>", table)
    assert [c for c, _ in rows] == list(PERSON_COLOURS[:2])
    # per-person summary: frames and the error against that person's truth (IK fits: a few mm)
    assert "<td>1..5</td>" in rows[1][1] and "true person 1" in rows[1][1]
    errors = [float(re.search(r"<td>([0-9.]+) ± ", r).group(1)) for _, r in rows]
    assert all(0 < e < 15 for e in errors), errors
    assert "identity swaps</td><td>0</td>" in page
    images = re.findall(r'src="data:image/jpeg;base64,([^"]+)"', page)
    assert len(images) == 2


# ------------------------------------------------------------------ opensim


def test_opensim_scales_and_solves_each_person(pair, tmp_path, monkeypatch, capsys):
    """Without the opensim package: the command runs the (stood-in) solver once per
    person, into one subfolder each, with that person's run."""
    from swarmcap.export import opensim

    calls = []

    class Result:
        def __init__(self, run):
            self.run = run

        def summary(self):
            return {"frames": len(self.run.frames), "rms_cm": {"mean": 1.0, "max": 1.5},
                    "max_cm": {"mean": 2.0, "max": 3.0}, "worst_marker": "wrist_r", "passed": True}

    def fake(run, out, mass_kg=70.0, static_frame=None, progress=None):
        out.mkdir(parents=True)
        (out / "opensim.json").write_text("{}")
        calls.append((run.path.name, out.name, len(run.frames), static_frame, mass_kg))
        return Result(run)

    monkeypatch.setattr(opensim, "import_opensim", lambda: None)
    monkeypatch.setattr(opensim, "run_opensim", fake)
    out = tmp_path / "osim"
    assert main(["opensim", str(pair["run"]), "--out", str(out), "--mass", "60", "--static-frame", "0"]) == 0
    assert calls == [("person0", "person0", 6, 0, 60.0), ("person1", "person1", 5, None, 60.0)]
    assert sorted(p.name for p in out.iterdir()) == ["person0", "person1"]
    assert (out / "person1" / "opensim.json").exists() and not list(tmp_path.glob(".osim.*"))
    said = capsys.readouterr().out
    assert "person 1 (person1/)" in said and f"{out / 'person1'}" in said


def test_opensim_of_people_without_opensim_says_how_and_writes_nothing(pair, tmp_path, monkeypatch, capsys):
    real_import = builtins.__import__

    def no_opensim(name, *args, **kwargs):
        if name == "opensim":
            raise ImportError("No module named 'opensim'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_opensim)
    assert main(["opensim", str(pair["run"]), "--out", str(tmp_path / "o")]) == 3
    assert "pip install 'swarmcap[opensim]'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists() and not list(tmp_path.glob(".o.*"))


def test_the_run_folder_contract_reads_what_it_writes_and_names_a_bad_file(tmp_path):
    from swarmcap.runs import run_folder as rf

    run = tmp_path / "r"
    rf.write_summary(run, {"frames": 3, "fps": 25.0})
    rf.update_summary(run, {"live": {"fps_held": 24.9}})
    assert rf.read_summary(run) == {"frames": 3, "fps": 25.0, "live": {"fps_held": 24.9}}
    rf.write_checkpoint(run, {"key": np.array("k"), "fitness": np.arange(3.0)})
    np.testing.assert_array_equal(rf.read_checkpoint(run)["fitness"], [0.0, 1.0, 2.0])
    assert rf.read_summary(tmp_path / "none") == {} and rf.read_checkpoint(tmp_path / "none") is None
    with pytest.raises(rf.RunError, match="no summary.json"):
        rf.read_summary(tmp_path / "none", required=True)
    (run / rf.SUMMARY).write_text("[1, 2]")
    with pytest.raises(rf.RunError, match=r"summary\.json: expected a JSON object"):
        rf.read_summary(run)
    (run / rf.CHECKPOINT).write_bytes(b"not a zip")
    with pytest.raises(rf.RunError, match=r"checkpoint\.npz: unreadable checkpoint"):
        rf.read_checkpoint(run)
    with pytest.raises(TypeError):
        rf.write_summary(run, {"x": object()})          # no silent strings for unknown values


def test_only_the_run_folder_module_names_the_run_files():
    """Every writer and reader goes through ``swarmcap.runs.run_folder``: no other module of
    the package spells out a run file's name."""
    import ast

    from swarmcap.runs import run_folder as rf

    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    names = {rf.POSES, rf.SUMMARY, rf.CHECKPOINT, rf.LIVE}      # body.toml is a take's file too
    found = []
    for path in sorted((root / "engine").rglob("*.py")) + sorted((root / "net").rglob("*.py")):
        if path.name == "run_folder.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and node.value in names:
                found.append(f"{path.relative_to(root)}:{node.lineno} {node.value!r}")
    assert not found, "\n".join(found)
