"""The console script's subcommands that other tests do not drive: synth and bench."""
import json


from swarmcap import load_take
from swarmcap.app.cli import main
from swarmcap.mocap import bundled


def test_synth_command_makes_a_take(tmp_path, capsys):
    out = tmp_path / "take"
    code = main(["synth", "--motion", str(bundled("opensim_rajagopal_walk/motion_capture_walk.trc")), "--out",
                 str(out), "--frames", "2", "--size", "240x135", "--path", "diagonal", "--seed", "4", "--quiet"])
    assert code == 0
    take = load_take(out)
    assert take.frame_count == 2 and [c.size for c in take.cameras] == [(240, 135)] * 4
    assert take.ground_truth is not None and take.init is not None
    assert take.backgrounds() is not None


def test_synth_command_reports_a_missing_motion(tmp_path, capsys):
    assert main(["synth", "--motion", str(tmp_path / "nothing.amc"), "--out", str(tmp_path / "t")]) == 2
    assert "nothing" in capsys.readouterr().err


def test_bench_kernels_command_writes_json(tmp_path):
    out = tmp_path / "k.json"
    assert main(["bench", "kernels", "--json", str(out), "--hypotheses", "200", "--repeats", "2", "--warmup", "1",
                 "--oracle-poses", "2"]) == 0
    data = json.loads(out.read_text())
    rows = data["rows"]
    assert {r["resolution"] for r in rows} >= {"240x135", "480x270", "960x540"}
    assert {r["w3"] for r in rows} == {"0", "1"}
    for r in rows:
        assert {"resolution", "views", "hypotheses", "hypotheses_per_s", "device", "threads"} <= set(r)
        assert r["hypotheses_per_s"] > 0 and r["views"] == 4
    assert data["metadata"]["threads"] >= 1
