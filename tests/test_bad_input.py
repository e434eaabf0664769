"""Malformed input, as a user meets it: the table of bad input in docs/bad-input.md, case by case.

Each case makes its bad input, runs the command as the console script does
(``swarmcap.app.cli.main``), and checks the exit code, that the message names the
file, line, frame or option, and that nothing is left at the output path (no
half-written file, no temporary file). That table must show each case's message.
"""
import os
from pathlib import Path

import numpy as np
import pytest

from runfactory import write_run
from swarmcap.app.cli import main
from swarmcap.world.recordings import bundled_recording

BAD_INPUT_DOC = Path(__file__).resolve().parents[1] / "docs" / "bad-input.md"
QCA = bundled_recording("pose2sim_balancing") / "calibration" / "Calib.qca.txt"
GOOD_TOML = """[cam_0]
name = "a"
size = [640, 480]
matrix = [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]
distortions = [0.0, 0.0, 0.0, 0.0]
rotation = [0.0, 0.0, 0.0]
translation = [0.0, 0.0, 3000.0]
"""


def _file(tmp, name, text):
    p = tmp / name
    p.write_text(text) if isinstance(text, str) else p.write_bytes(text)
    return str(p)


def _run(tmp, **kw):
    return str(write_run(tmp / "run", **kw))


def _edit(path, old, new):
    p = Path(path)
    p.write_text(p.read_text().replace(old, new, 1))


def _lines(path, change):
    p = Path(path)
    lines = p.read_text().splitlines()
    change(lines)
    p.write_text("\n".join(lines) + "\n")


def case_toml_missing_field(tmp):
    return ["calibrate", "convert", _file(tmp, "c.toml", GOOD_TOML.replace("matrix =", "#")), "--to", "qualisys",
            "--out", str(tmp / "out.qca.txt")]


def case_toml_syntax(tmp):
    return ["calibrate", "convert", _file(tmp, "c.toml", "[cam_0\nname ="), "--to", "easymocap", "--out",
            str(tmp / "out")]


def case_toml_bad_units(tmp):
    return ["calibrate", "convert", _file(tmp, "c.toml", GOOD_TOML + '[metadata]\nunits = "inch"\n'), "--to",
            "anipose", "--out", str(tmp / "out.toml")]


def case_qca_not_a_number(tmp):
    text = QCA.read_text()
    i = text.index('focalLengthU="') + len('focalLengthU="')
    return ["calibrate", "convert", _file(tmp, "c.qca.txt", text[:i] + "abc" + text[text.index('"', i):]), "--to",
            "anipose", "--out", str(tmp / "out.toml")]


def case_calibration_missing(tmp):
    return ["calibrate", "convert", str(tmp / "nothing.toml"), "--to", "anipose", "--out", str(tmp / "out.toml")]


def case_board_spec(tmp):
    return ["calibrate", "intrinsics", "--board", "4-7", "--square", "60", str(tmp / "a.jpg"), "--out",
            str(tmp / "out.toml")]


def case_board_not_found(tmp):
    import cv2

    paths = []
    for k in range(3):
        p = tmp / f"blank{k}.png"
        cv2.imwrite(str(p), np.full((480, 640), 128, np.uint8))
        paths.append(str(p))
    return ["calibrate", "intrinsics", "--board", "4x7", "--square", "60", *paths, "--out", str(tmp / "out.toml"),
            "--quiet"]


def case_image_unreadable(tmp):
    return ["calibrate", "intrinsics", "--board", "4x7", "--square", "60", _file(tmp, "a.jpg", b"not a jpeg"),
            "--out", str(tmp / "out.toml"), "--quiet"]


def case_take_without_calibration(tmp):
    (tmp / "take").mkdir()
    return ["track", str(tmp / "take"), "--out", str(tmp / "out")]


def case_video_unreadable(tmp):
    take = tmp / "take"
    (take / "views").mkdir(parents=True)
    (take / "calibration.toml").write_text(GOOD_TOML)
    (take / "views" / "a.mp4").write_bytes(os.urandom(4000))
    return ["track", str(take), "--out", str(tmp / "out")]


def case_init_trc_short(tmp):
    take = tmp / "take"
    (take / "views" / "a").mkdir(parents=True)
    (take / "calibration.toml").write_text(GOOD_TOML)
    import cv2

    cv2.imwrite(str(take / "views" / "a" / "000000.png"), np.zeros((480, 640, 3), np.uint8))
    return ["track", str(take), "--init", _file(tmp, "start.trc", "PathFileType\t4\n"), "--out", str(tmp / "out")]


def case_poses_csv_bad_line(tmp):
    run = _run(tmp)
    _lines(Path(run) / "poses.csv", lambda ls: ls.__setitem__(4, "0,0,knee_l,1.0,2.0"))
    return ["export", run, "--out", str(tmp / "out.trc")]


def case_poses_csv_bad_person(tmp):
    run = _run(tmp)
    _lines(Path(run) / "poses.csv", lambda ls: ls.__setitem__(4, "0,first,knee_l,1.0,2.0,3.0"))
    return ["export", run, "--out", str(tmp / "out.trc")]


def case_person_not_in_run(tmp):
    return ["export", _run(tmp), "--person", "2", "--out", str(tmp / "out.trc")]


def case_poses_csv_unknown_joint(tmp):
    run = _run(tmp)
    _edit(Path(run) / "poses.csv", ",knee_l,", ",kneee_l,")
    return ["export", run, "--out", str(tmp / "out.c3d")]


def case_poses_csv_missing(tmp):
    run = _run(tmp)
    (Path(run) / "poses.csv").unlink()
    return ["export", run, "--out", str(tmp / "out.json")]


def case_checkpoint_truncated(tmp):
    run = _run(tmp)
    ck = Path(run) / "checkpoint.npz"
    ck.write_bytes(ck.read_bytes()[:300])
    return ["export", run, "--out", str(tmp / "out.bvh")]


def case_summary_garbage(tmp):
    run = _run(tmp)
    (Path(run) / "summary.json").write_text("{frames: 3")
    return ["export", run, "--out", str(tmp / "out.trc")]


def case_fps_unknown(tmp):
    run = _run(tmp)
    (Path(run) / "summary.json").unlink()
    return ["export", run, "--out", str(tmp / "out.trc")]


def case_gap_too_long(tmp):
    return ["export", _run(tmp, drop=list(range(10, 22))), "--out", str(tmp / "out.trc")]


def case_run_take_moved(tmp):
    return ["render", _run(tmp, take=str(tmp / "moved_take")), "--video", str(tmp / "out.mp4")]


def case_video_suffix(tmp):
    return ["render", _run(tmp), "--video", str(tmp / "out.gif")]


def case_smooth_unknown(tmp):
    return ["export", _run(tmp), "--smooth", "gauss:3", "--out", str(tmp / "out.trc")]


def case_smooth_above_nyquist(tmp):
    return ["export", _run(tmp), "--smooth", "butterworth:40", "--out", str(tmp / "out.trc")]


def case_frames_reversed(tmp):
    return ["export", _run(tmp), "--frames", "9:3", "--out", str(tmp / "out.trc")]


def case_max_gap_negative(tmp):
    return ["export", _run(tmp), "--max-gap", "-1", "--out", str(tmp / "out.trc")]


def case_format_unknown(tmp):
    return ["export", _run(tmp), "--out", str(tmp / "out.xyz")]


def case_mass_negative(tmp):
    return ["opensim", _run(tmp), "--mass", "-5", "--out", str(tmp / "out")]


#: (case, exit code, what the message says)
CASES = [
    (case_toml_missing_field, 2, "camera 'a': missing field 'matrix'"),
    (case_toml_syntax, 2, "not a readable calibration.toml: Expected ']' at the end of a table declaration (at line 1"),
    (case_toml_bad_units, 2, "[metadata] units = 'inch'; expected \"mm\", \"cm\" or \"m\""),
    (case_qca_not_a_number, 2, "camera 'cam01': <intrinsic focalLengthU='abc'> is not a number"),
    (case_calibration_missing, 2, "nothing.toml: no such calibration file or folder"),
    (case_board_spec, 2, "--board '4-7': expected COLSxROWS"),
    (case_board_not_found, 2, "was found in 0 of 3 images; at least 3 are needed. Not found in:"),
    (case_image_unreadable, 2, "a.jpg: not a readable image"),
    (case_take_without_calibration, 2, "calibration.toml: missing (a take needs calibration.toml and views/"),
    (case_video_unreadable, 2, "a.mp4: cannot open video"),
    (case_init_trc_short, 2, "start.trc: too short for a TRC file (2 lines)"),
    (case_poses_csv_bad_line, 2, "poses.csv: line 5: expected 6 fields (frame,person,joint,x,y,z), got 5"),
    (case_poses_csv_bad_person, 2, "poses.csv: line 5: person must be a non-negative integer id, got 'first'"),
    (case_person_not_in_run, 2, "a run of one person (id 0); there is no person 2"),
    (case_poses_csv_unknown_joint, 2, "poses.csv: unknown joint names kneee_l"),
    (case_poses_csv_missing, 2, "poses.csv: missing (a run folder holds the poses.csv that swarmcap track writes)"),
    (case_checkpoint_truncated, 2, "checkpoint.npz: unreadable checkpoint"),
    (case_summary_garbage, 2, "summary.json: unreadable summary"),
    (case_fps_unknown, 2, "the frame rate is unknown (summary.json has no fps and the take (none named) is not there); pass --fps"),
    (case_gap_too_long, 2, "joint 'pelvis' is missing at 12 frames (10..21), a gap longer than --max-gap 10"),
    (case_run_take_moved, 2, "moved_take: the run's take is not there (moved?); pass --take"),
    (case_video_suffix, 2, "out.gif: expected a .mp4, .avi, .mov or .mkv file name"),
    (case_smooth_unknown, 2, "--smooth 'gauss:3': expected 'none' or 'butterworth:CUTOFF_HZ'"),
    (case_smooth_above_nyquist, 2, "--smooth butterworth:40: the cut-off must be below half the frame rate"),
    (case_frames_reversed, 2, "--frames '9:3': LAST is before FIRST"),
    (case_max_gap_negative, 2, "--max-gap must be 0 or more frames, got -1"),
    (case_format_unknown, 2, "--format is needed: 'out.xyz' has no suffix of trc, c3d, bvh, json, csv"),
    (case_mass_negative, 2, "--mass must be a positive number of kg, got -5.0"),
]


def _outputs(tmp: Path, before: set) -> list[str]:
    return sorted(p.name for p in tmp.iterdir() if p.name not in before and (p.name.startswith("out") or
                                                                            p.name.startswith(".")))


@pytest.mark.parametrize("make,code,message", CASES, ids=[c[0].__name__[5:] for c in CASES])
def test_bad_input_gets_a_clear_error_and_leaves_nothing(tmp_path, capsys, make, code, message):
    args = make(tmp_path)
    before = {p.name for p in tmp_path.iterdir()}
    try:
        rc = main(args)
    except SystemExit as exc:          # argparse's own errors
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == code, err
    assert message in err, err
    assert _outputs(tmp_path, before) == []
    assert "Traceback" not in err


@pytest.mark.parametrize("make,code,message", CASES, ids=[c[0].__name__[5:] for c in CASES])
def test_the_docs_table_shows_each_case(make, code, message):
    text = BAD_INPUT_DOC.read_text()
    row = next((ln for ln in text.splitlines() if ln.startswith("| ") and message.replace("|", "\\|") in ln), None)
    assert row is not None, f"docs/bad-input.md's table lacks: {message}"
    assert row.rstrip().endswith(f"| {code} |"), row
