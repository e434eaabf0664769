"""Motion capture readers on the bundled real recordings (CMU 02_01, OpenSim walk)."""
from pathlib import Path

import numpy as np
import pytest

from swarmcap.world.body import ANKLE_HEIGHT
from swarmcap.mocap import Motion, bundled, load_motion
from swarmcap.mocap.asf_amc import parse_asf
from swarmcap.mocap.trc import read_trc
from swarmcap.world.pose import JOINT_INDEX

AMC = bundled("cmu_02_01/02_01.amc")
ASF = bundled("cmu_02_01/02.asf")
TRC = bundled("opensim_rajagopal_walk/motion_capture_walk.trc")


def seg(m, a, b):
    return np.linalg.norm(m.joint(a) - m.joint(b), axis=1)


@pytest.fixture(scope="module")
def cmu():
    return load_motion(AMC)


@pytest.fixture(scope="module")
def walk():
    return load_motion(TRC)


def test_bundled_data_is_inside_the_package():
    import swarmcap

    package = Path(swarmcap.__file__).resolve().parent
    for f in (AMC, ASF, TRC):
        assert f.is_file() and package in Path(f).resolve().parents, f
    assert (bundled("cmu_02_01") / "SOURCE.md").is_file()
    with pytest.raises(FileNotFoundError):
        bundled("no_such_recording")


def test_asf_units_and_skeleton():
    s = parse_asf(ASF)
    assert s.mm_per_unit == pytest.approx(25.4 / 0.45)
    assert len(s.bones) == 30 and s.root_order == ("tx", "ty", "tz", "rx", "ry", "rz")
    assert s.bones["lclavicle"].dofs == ("ry", "rz") and s.bones["lhipjoint"].dofs == ()
    assert s.length_mm("lfemur") == pytest.approx(7.59371 * 25.4 / 0.45)


def test_cmu_walk(cmu):
    assert isinstance(cmu, Motion)
    assert cmu.frame_count == 343 and cmu.fps == 120.0 and cmu.joints.shape == (343, 15, 3)
    assert np.all(np.isfinite(cmu.joints))
    assert cmu.source == str(AMC)
    # on the floor: the lowest ankle at the ankle height
    ankles = cmu.joints[:, [JOINT_INDEX["ankle_l"], JOINT_INDEX["ankle_r"]], 2]
    assert ankles.min() == pytest.approx(ANKLE_HEIGHT)
    pelvis = cmu.joint("pelvis")
    assert 820 < np.median(pelvis[:, 2]) < 1000
    travel = np.linalg.norm(pelvis[-1, :2] - pelvis[0, :2])
    assert 3200 < travel < 3600
    for a, b in (("hip_l", "knee_l"), ("hip_r", "knee_r")):
        assert 350 < seg(cmu, a, b).mean() < 500
    assert np.ptp(seg(cmu, "hip_l", "knee_l")) < 1e-6  # rigid bones
    assert 350 < seg(cmu, "knee_r", "ankle_r").mean() < 500
    # upright: head above neck above pelvis above knees above ankles, in every frame
    z = lambda n: cmu.joint(n)[:, 2]  # noqa: E731
    assert np.all(z("head_top") > z("neck")) and np.all(z("neck") > z("pelvis"))
    assert np.all(z("pelvis") > z("knee_l")) and np.all(z("knee_l") > z("ankle_l"))
    # handedness: walking direction x up = the subject's right, so right joints lie on that side
    fwd = pelvis[-1] - pelvis[0]
    right = np.cross(fwd, [0, 0, 1])
    assert np.all((cmu.joint("hip_r") - cmu.joint("hip_l")) @ right > 0)
    assert np.all((cmu.joint("shoulder_r") - cmu.joint("shoulder_l")) @ right > 0)
    # knees bend backwards: the ankle is behind the straight extension of the thigh
    for s in "lr":
        thigh = cmu.joint(f"knee_{s}") - cmu.joint(f"hip_{s}")
        shin = cmu.joint(f"ankle_{s}") - cmu.joint(f"knee_{s}")
        assert np.all((shin / np.linalg.norm(shin, axis=1, keepdims=True)
                       - thigh / np.linalg.norm(thigh, axis=1, keepdims=True)) @ fwd < 0.05 * np.linalg.norm(fwd))


def test_cmu_explicit_skeleton_and_crlf(tmp_path, cmu):
    for name in ("02.asf", "02_01.amc"):
        data = (bundled("cmu_02_01") / name).read_bytes().replace(b"\r\n", b"\n").replace(b"\n", b"\r\n")
        (tmp_path / name.replace("02", "77", 1)).write_bytes(data)
    m = load_motion(tmp_path / "77_01.amc")  # found by CMU naming: 77_01.amc -> 77.asf
    np.testing.assert_allclose(m.joints, cmu.joints)
    (tmp_path / "walk.amc").write_bytes((tmp_path / "77_01.amc").read_bytes())
    m2 = load_motion(tmp_path / "walk.amc", skeleton=tmp_path / "77.asf")
    np.testing.assert_allclose(m2.joints, cmu.joints)


def test_units_are_read_not_hard_coded(tmp_path, cmu):
    text = ASF.read_text().replace("length 0.45", "length 0.9")
    (tmp_path / "02.asf").write_text(text)
    (tmp_path / "02_01.amc").write_bytes(AMC.read_bytes())
    m = load_motion(tmp_path / "02_01.amc")
    np.testing.assert_allclose(seg(m, "hip_l", "knee_l"), seg(cmu, "hip_l", "knee_l") / 2)


def _bad_amc(tmp_path, edit):
    (tmp_path / "02.asf").write_bytes(ASF.read_bytes())
    lines = AMC.read_text().splitlines()
    edit(lines)
    p = tmp_path / "02_01.amc"
    p.write_text("\n".join(lines) + "\n")
    return p


@pytest.mark.parametrize("edit, match", [
    (lambda L: L.__setitem__(6, "lowerbackX 1 2 3"), r"02_01\.amc:7: unknown bone 'lowerbackX'"),
    (lambda L: L.__setitem__(6, "upperback 1 2"), r"02_01\.amc:7.*expected 3 numbers"),
    (lambda L: L.__setitem__(6, "upperback 1 abc 3"), r"02_01\.amc:7.*non-numeric"),
    # drop rtibia from frame 2 (frame number on line 34): the error names that frame's line
    (lambda L: L.pop(next(i for i in range(34, 70) if L[i].startswith("rtibia "))),
     r"02_01\.amc:34: frame lacks bone\(s\) rtibia"),
])
def test_amc_errors_name_file_and_line(tmp_path, edit, match):
    p = _bad_amc(tmp_path, edit)
    with pytest.raises(ValueError, match=match):
        load_motion(p)


def test_asf_errors_name_file_and_line(tmp_path):
    text = ASF.read_text().replace("length 7.59371", "length seven", 1)
    p = tmp_path / "bad.asf"
    p.write_text(text)
    with pytest.raises(ValueError, match=r"bad\.asf:\d+: non-numeric"):
        parse_asf(p)
    p.write_text(ASF.read_text().replace("lfemur ltibia", "lfemur shinbone"))
    with pytest.raises(ValueError, match=r"bad\.asf:\d+: hierarchy names unknown bone 'shinbone'"):
        parse_asf(p)


def test_opensim_walk(walk):
    raw = read_trc(TRC)
    assert raw.positions.shape == (238, 41, 3) and raw.fps == 100.0 and len(raw.names) == 41
    assert walk.frame_count == 238 and walk.fps == 100.0
    assert np.all(np.isnan(walk.joint("head_top")))  # no head markers
    known = [i for i in range(15) if i != JOINT_INDEX["head_top"]]
    assert np.all(np.isfinite(walk.joints[:, known]))
    pelvis = walk.joint("pelvis")
    travel = pelvis[-1] - pelvis[0]
    assert 2800 < np.linalg.norm(travel[:2]) < 3200 and travel[0] > 2800  # along +x as recorded
    assert 800 < np.median(pelvis[:, 2]) < 1000
    assert 350 < np.median(seg(walk, "hip_l", "knee_l")) < 500
    assert 140 < np.median(seg(walk, "hip_l", "hip_r")) < 220
    right = np.cross(travel, [0, 0, 1])
    assert np.all((walk.joint("hip_r") - walk.joint("hip_l")) @ right > 0)
    ankles = walk.joints[:, [JOINT_INDEX["ankle_l"], JOINT_INDEX["ankle_r"]], 2]
    assert ankles.min() == pytest.approx(ANKLE_HEIGHT)


def _trc_lines():
    return TRC.read_text().splitlines()


def _write(tmp_path, lines, name="w.trc", nl="\n"):
    p = tmp_path / name
    p.write_bytes((nl.join(lines) + nl).encode())
    return p


def test_trc_crlf_and_missing_values(tmp_path, walk):
    lines = _trc_lines()
    m = load_motion(_write(tmp_path, lines, "crlf.trc", "\r\n"))
    np.testing.assert_allclose(m.joints, walk.joints)
    # blank out R.Knee (marker 21: columns 2 + 3*20 ...) in the first data row
    row = lines[6].split("\t")
    row[2 + 3 * 20: 2 + 3 * 21] = ["", "", ""]
    lines[6] = "\t".join(row)
    m = load_motion(_write(tmp_path, lines, "gap.trc"))
    assert np.all(np.isnan(m.joints[0, JOINT_INDEX["knee_r"]]))
    assert np.all(np.isfinite(m.joints[1, JOINT_INDEX["knee_r"]]))
    assert np.all(np.isfinite(m.joints[0, JOINT_INDEX["knee_l"]]))


def test_trc_metres(tmp_path, walk):
    lines = _trc_lines()
    lines[2] = lines[2].replace("mm", "m")
    for i in range(6, len(lines)):
        cells = lines[i].split("\t")
        lines[i] = "\t".join(cells[:2] + [f"{float(c) / 1000:.6f}" for c in cells[2:]])
    m = load_motion(_write(tmp_path, lines))
    np.testing.assert_allclose(m.joints, walk.joints, atol=1e-3)


@pytest.mark.parametrize("line, edit, match", [
    (0, lambda s: "Garbage", r"w\.trc:1: expected 'PathFileType'"),
    (2, lambda s: s.replace("41", "40"), r"w\.trc:4: 41 marker names but NumMarkers is 40"),
    (2, lambda s: s.replace("mm", "furlong"), r"w\.trc:3: unknown Units"),
    (10, lambda s: s + "\t1.0", r"w\.trc:11: 126 columns, expected 125"),
    (10, lambda s: s.replace("\t", "\tx", 3), r"w\.trc:11: non-numeric"),
])
def test_trc_errors_name_file_and_line(tmp_path, line, edit, match):
    lines = _trc_lines()
    lines[line] = edit(lines[line])
    with pytest.raises(ValueError, match=match):
        load_motion(_write(tmp_path, lines))


def test_trc_custom_marker_map(tmp_path):
    m = tmp_path / "mine.toml"
    m.write_text('[joints.knee_r]\nmarkers = ["R.Knee", "R.Ankle"]\nweights = [0.5, 0.5]\n'
                 '[joints.ankle_r]\nmarkers = ["R.Ankle"]\n')
    mot = load_motion(TRC, markers=m)
    raw = read_trc(TRC)
    assert np.all(np.isnan(mot.joint("pelvis")))
    expect = 0.5 * (raw.get("R.Knee") + raw.get("R.Ankle"))
    d = mot.joint("knee_r") - mot.joint("ankle_r")
    want = expect - raw.get("R.Ankle")
    np.testing.assert_allclose(d, want @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]]).T, atol=1e-9)
    m.write_text('[joints.knee_r]\nmarkers = ["R.Nope"]\n')
    with pytest.raises(ValueError, match="R.Nope"):
        load_motion(TRC, markers=m)


def test_resample(cmu):
    r = cmu.resample(25.0)
    assert r.fps == 25.0 and r.frame_count == int(np.floor((343 - 1) / 120 * 25)) + 1
    np.testing.assert_allclose(r.joints[0], cmu.joints[0])
    # frame 5 at t = 0.2 s = CMU frame 24 exactly
    np.testing.assert_allclose(r.joints[5], cmu.joints[24], atol=1e-9)
    # t = 0.04 s = CMU frame 4.8: linear between frames 4 and 5
    np.testing.assert_allclose(r.joints[1], 0.2 * cmu.joints[4] + 0.8 * cmu.joints[5], atol=1e-9)


def test_unknown_suffix(tmp_path):
    with pytest.raises(ValueError, match="unknown motion file type"):
        load_motion(tmp_path / "x.bvh")
