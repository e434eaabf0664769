"""Gap filling and zero-phase Butterworth smoothing; track --smooth."""
import json

import numpy as np
import pytest

from swarmcap.world.smoothing import Smoothing, fill_gaps, missing_runs


def sine(freq, fps=100.0, seconds=4.0):
    t = np.arange(int(fps * seconds)) / fps
    return t, np.sin(2 * np.pi * freq * t)


def gain(freq, cutoff=6.0, fps=100.0):
    _, x = sine(freq, fps)
    y = Smoothing.parse(f"butterworth:{cutoff}").apply(x, fps)
    mid = slice(len(x) // 4, 3 * len(x) // 4)
    return np.abs(y[mid]).max() / np.abs(x[mid]).max(), x, y


def test_butterworth_passes_below_cuts_above_and_is_minus_3_db_at_the_cutoff():
    assert gain(1.0)[0] == pytest.approx(1.0, abs=0.01)
    assert gain(6.0)[0] == pytest.approx(2 ** -0.5, abs=0.03)     # combined -3 dB at the stated cut-off
    assert gain(20.0)[0] < 0.05                                    # 4th order: about -40 dB a decade


def test_butterworth_is_zero_phase():
    _, x, y = gain(2.0)
    mid = slice(100, 300)
    lag = np.argmax(np.correlate(y[mid], x[mid], "full")) - (len(x[mid]) - 1)
    assert lag == 0


def test_smoothing_keeps_nan_and_filters_each_stretch():
    t, x = sine(1.0)
    x[150:160] = np.nan
    y = Smoothing.parse("butterworth:6").apply(x, 100.0)
    assert np.isnan(y[150:160]).all() and np.isfinite(y[:150]).all() and np.isfinite(y[160:]).all()
    np.testing.assert_allclose(y[20:130], x[20:130], atol=0.02)


def test_smoothing_options():
    assert not Smoothing.parse("none").active and Smoothing.parse(None).spec() == "none"
    s = Smoothing.parse("Butterworth:6.5")
    assert s.cutoff_hz == 6.5 and s.spec() == "butterworth:6.5"
    assert Smoothing.parse(s.spec()) == s
    assert "order 4, cut-off 6.5 Hz at 60 fps" in s.describe(60.0)
    for bad in ("gauss:3", "butterworth", "butterworth:-1", "butterworth:0"):
        with pytest.raises(ValueError, match="--smooth"):
            Smoothing.parse(bad)
    with pytest.raises(ValueError, match="below half the frame rate"):
        Smoothing.parse("butterworth:15").check(25.0)
    np.testing.assert_array_equal(Smoothing().apply(np.arange(5.0), 25.0), np.arange(5.0))


def test_fill_gaps_fills_short_inner_gaps_only():
    x = np.arange(30, dtype=float) ** 1.5
    y = x.copy()
    y[[0, 1]] = np.nan          # at the start: no neighbour before
    y[5:8] = np.nan             # 3 frames: filled
    y[12:24] = np.nan           # 12 frames: too long
    y[29] = np.nan              # at the end
    f, mask = fill_gaps(y[:, None], max_gap=10)
    assert mask[:, 0].tolist() == [i in (5, 6, 7) for i in range(30)]
    np.testing.assert_allclose(f[5:8, 0], x[5:8], rtol=0.02)
    assert np.isnan(f[[0, 1, 29], 0]).all() and np.isnan(f[12:24, 0]).all()
    assert missing_runs(np.isnan(f[:, 0])) == [(0, 1), (12, 23), (29, 29)]
    with pytest.raises(ValueError, match="--max-gap"):
        fill_gaps(y, max_gap=-1)


def test_track_smooth_writes_smoothed_poses_and_says_so(tmp_path, capsys):
    from swarmcap import read_joints_csv
    from swarmcap.app.cli import main
    from swarmcap.lab import make_take
    from swarmcap.mocap import bundled

    take = tmp_path / "walk"
    make_take(bundled("cmu_02_01/02_01.amc"), take, frames=12, path="straight", scale=0.125, seed=2, progress=False)
    common = ["--particles", "40", "--iterations", "4", "--seed", "1", "--quiet"]
    assert main(["track", str(take), "--out", str(tmp_path / "raw"), *common]) == 0
    assert "smoothing of poses.csv: none" in capsys.readouterr().out
    assert main(["track", str(take), "--out", str(tmp_path / "smooth"), "--smooth", "butterworth:3", *common]) == 0
    assert "Butterworth low-pass, zero-phase, order 4, cut-off 3 Hz at 25 fps" in capsys.readouterr().out
    raw = read_joints_csv(tmp_path / "raw" / "poses.csv").as_model_joints()
    smooth = read_joints_csv(tmp_path / "smooth" / "poses.csv").as_model_joints()
    assert not np.allclose(raw, smooth)
    accel = [np.abs(np.diff(j, 2, axis=0)).mean() for j in (raw, smooth)]
    assert accel[1] < accel[0]
    summary = json.loads((tmp_path / "smooth" / "summary.json").read_text())
    assert summary["smoothing"] == "butterworth:3" and summary["fps"] == 25.0
    # the checkpoint keeps the raw estimates: an export with --smooth none gives them back
    assert main(["export", str(tmp_path / "smooth"), "--smooth", "none", "--out", str(tmp_path / "r.json")]) == 0
    doc = json.loads((tmp_path / "r.json").read_text())
    got = np.array([[rec["joints"][n] for n in rec["joints"]] for rec in doc["frames"]])
    np.testing.assert_allclose(got, raw, atol=2e-3)
    # and the run's own smoothing by default
    assert main(["export", str(tmp_path / "smooth"), "--out", str(tmp_path / "s.json")]) == 0
    doc = json.loads((tmp_path / "s.json").read_text())
    got = np.array([[rec["joints"][n] for n in rec["joints"]] for rec in doc["frames"]])
    np.testing.assert_allclose(got, smooth, atol=2e-3)
    assert main(["track", str(take), "--out", str(tmp_path / "bad"), "--smooth", "butterworth:20", *common]) == 2
    assert "below half the frame rate" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
