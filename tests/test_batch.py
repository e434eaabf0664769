"""``swarmcap batch``: finding a session's trials, layered settings, dask's LocalCluster, a scheduler and
workers as separate processes on loopback, a worker killed mid-batch, the scheduler lost, resuming."""
from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swarmcap.app.batch import BatchOptions, plan, run_batch
from swarmcap.app.session import find_trials, layered_tables, read_settings_file

SMALL = "[tracker]\nparticles = 40\niterations = 5\nscale = 0.5\n"
DASK = Path(sys.executable).parent / "dask"


@pytest.fixture(scope="module")
def short_take(tmp_path_factory) -> Path:
    """Four frames of the CMU walk at 240x135 (the smallest size the small swarm still tracks)."""
    from swarmcap.lab import make_take
    from swarmcap.mocap import bundled

    out = tmp_path_factory.mktemp("batch_lab") / "walk"
    make_take(bundled("cmu_02_01/02_01.amc"), out, frames=4, path="straight", scale=0.125, seed=3, progress=False)
    shutil.rmtree(out / "truth_masks", ignore_errors=True)
    return out


def make_session(root: Path, take: Path, good=("walk_a", "walk_b"), broken: bool = True) -> Path:
    """A session of swarmcap takes: the session's small swarm, walk_b with its own particle count, and
    (``broken``) a trial without videos, one with an unreadable settings file and one whose
    cameras do not match its calibration."""
    root.mkdir(parents=True)
    (root / "swarmcap.toml").write_text(SMALL)
    for name in good:
        shutil.copytree(take, root / name)
    if "walk_b" in good:
        (root / "walk_b" / "swarmcap.toml").write_text("[tracker]\nparticles = 30\n")
    if broken:
        (root / "no_videos").mkdir()
        (root / "no_videos" / "notes.txt").write_text("the cameras were not recording\n")
        shutil.copytree(take, root / "bad_settings")
        (root / "bad_settings" / "swarmcap.toml").write_text("[tracker]\nparticles = = 3\n")
        shutil.copytree(take, root / "wrong_cameras")
        calib = root / "wrong_cameras" / "calibration.toml"
        calib.write_text(calib.read_text().replace("cam4", "cam9"))
    return root


def rows_of(out: Path) -> dict[str, dict]:
    with open(out / "session.csv", newline="") as fh:
        return {r["trial"]: r for r in csv.DictReader(fh)}


def test_pose2sim_session_layout_and_layered_settings(tmp_path, short_take):
    from swarmcap.calibrate.writers import anipose_text
    from swarmcap.world.calibration import load_calibration
    from swarmcap.world.take import load_take

    session = tmp_path / "Demo_Batch"
    (session / "calibration").mkdir(parents=True)
    (session / "calibration" / "Calib_scene.toml").write_text(anipose_text(load_calibration(short_take / "calibration.toml"), "m"))
    (session / "Config.toml").write_text("[project]\nframe_rate = 25\n\n[swarmcap.tracker]\nparticles = 40\nseed = 4\n")
    for n in (1, 2):
        shutil.copytree(short_take / "views", session / f"Trial_{n}" / "videos")
        shutil.copy(short_take / "init.csv", session / f"Trial_{n}")
    (session / "Trial_2" / "Config.toml").write_text("[swarmcap.tracker]\nparticles = 30\n")
    (session / "Trial_3").mkdir()
    (session / "Trial_3" / "Config.toml").write_text("[swarmcap.tracker]\nparticles = 30\n")
    (session / "Trial_4" / "videos").mkdir(parents=True)
    (session / "Trial_4" / "Config.toml").write_text("[swarmcap.tracker\nparticles = 30\n")
    out = session / "results"            # inside the session: never taken for a trial

    trials = {t.name: t for t in find_trials(session, out)}
    assert sorted(trials) == ["Trial_1", "Trial_2", "Trial_3", "Trial_4"]
    assert trials["Trial_1"].error is None and "no videos" in trials["Trial_3"].error
    assert trials["Trial_2"].settings == (session / "Config.toml", session / "Trial_2" / "Config.toml")
    take = load_take(trials["Trial_1"].path)          # the session's calibration/, above the trial
    assert [c.name for c in take.cameras] == ["cam1", "cam2", "cam3", "cam4"] and take.frame_count == 4
    # session -> trial -> command line
    t2 = layered_tables(trials["Trial_2"].settings, {"tracker": {"iterations": 3}})
    assert t2["tracker"] == {"particles": 30, "seed": 4, "iterations": 3}
    assert layered_tables(trials["Trial_1"].settings)["tracker"] == {"particles": 40, "seed": 4}
    with pytest.raises(ValueError, match="Trial_4/Config.toml"):
        read_settings_file(trials["Trial_4"].settings[-1])

    tasks, rows = plan(BatchOptions(session=session, out=out, command_line={"tracker": {"iterations": 3}}))
    assert [t.name for t in tasks] == ["Trial_1", "Trial_2"]
    assert tasks[1].tables["tracker"]["particles"] == 30 and tasks[0].tables["tracker"]["particles"] == 40
    assert tasks[0].digest != tasks[1].digest
    errors = {r["trial"]: r["error"] for r in rows}
    assert "no videos" in errors["Trial_3"] and "Trial_4/Config.toml" in errors["Trial_4"]
    # a setting changed in a trial's file changes only that trial's digest
    (session / "Trial_2" / "Config.toml").write_text("[swarmcap.tracker]\nparticles = 31\n")
    again, _ = plan(BatchOptions(session=session, out=out, command_line={"tracker": {"iterations": 3}}))
    assert again[0].digest == tasks[0].digest and again[1].digest != tasks[1].digest


def test_anipose_project_nested_sessions(tmp_path, short_take):
    """An Anipose project: config.toml at the top, session folders below a subject folder, each
    with videos-raw/ and calibration/; the subject folder (no recording) is searched further."""
    from swarmcap.calibrate.writers import anipose_text
    from swarmcap.world.calibration import load_calibration
    from swarmcap.world.take import load_take

    project = tmp_path / "project"
    (project / "config.toml").parent.mkdir(parents=True)
    (project / "config.toml").write_text('model_folder = "dlc"\n\n[swarmcap.tracker]\nseed = 2\n')
    for name in ("session1", "session2"):
        trial = project / "subject_a" / name
        shutil.copytree(short_take / "views", trial / "videos-raw")
        (trial / "calibration").mkdir()
        (trial / "calibration" / "calibration.toml").write_text(
            anipose_text(load_calibration(short_take / "calibration.toml")))
        shutil.copy(short_take / "init.csv", trial)
    (project / "_scratch").mkdir()                 # names starting with _ or . are not trials
    trials = find_trials(project)
    assert [t.name for t in trials] == ["subject_a/session1", "subject_a/session2"]
    assert all(t.error is None and t.settings == (project / "config.toml",) for t in trials)
    assert layered_tables(trials[0].settings) == {"tracker": {"seed": 2}}
    assert load_take(trials[1].path).frame_count == 4
    tasks, rows = plan(BatchOptions(session=project, out=tmp_path / "out"))
    assert not rows and [t.final for t in tasks] == [(tmp_path / "out").resolve() / "subject_a" / n
                                                     for n in ("session1", "session2")]


def test_local_cluster_two_workers_broken_trials_and_rerun(tmp_path, short_take):
    session = make_session(tmp_path / "session", short_take)
    out = tmp_path / "out"
    options = BatchOptions(session=session, out=out, exports=("trc", "c3d"), report=0, workers=2, threads=1,
                           progress=False)
    outcome = run_batch(options)
    rows = rows_of(out)
    assert set(rows) == {"walk_a", "walk_b", "no_videos", "bad_settings", "wrong_cameras"}
    for name in ("walk_a", "walk_b"):
        r = rows[name]
        assert r["status"] == "done" and r["run"] == "ran" and r["frames"] == "4", r
        assert 0 < float(r["fitness_mean"]) < 1 and float(r["ms_per_frame"]) > 0 and float(r["wall_s"]) > 0
        assert r["worker"].startswith("tcp://127.0.0.1:")
        assert {p.name for p in (out / name).iterdir()} >= {"poses.csv", "summary.json", f"{name}.trc", f"{name}.c3d",
                                                           "report.html", "trial.json"}
    # each trial tracked with its own settings: the session's 40 particles, walk_b's 30
    assert json.loads((out / "walk_a" / "summary.json").read_text())["config"]["particles"] == 40
    assert json.loads((out / "walk_b" / "summary.json").read_text())["config"]["particles"] == 30
    assert "no videos" in rows["no_videos"]["error"]
    assert "bad_settings/swarmcap.toml" in rows["bad_settings"]["error"]
    assert rows["wrong_cameras"]["status"] == "failed" and "cam9" in rows["wrong_cameras"]["error"]
    assert not (out / "wrong_cameras").exists() and len(outcome.failed) == 3
    page = (out / "report.html").read_text()
    assert 'href="walk_a/report.html"' in page and 'href="walk_b/report.html"' in page and "cam9" in page
    assert [p.name.rsplit("-", 1)[0] for p in (out / ".partial").iterdir()] == ["wrong_cameras"]

    # rerun: done trials kept by digest, the mended trial redone, a changed setting redoes only its trial
    calib = session / "wrong_cameras" / "calibration.toml"
    calib.write_text(calib.read_text().replace("cam9", "cam4"))
    (session / "walk_a" / "swarmcap.toml").write_text("[tracker]\nseed = 7\n")
    stamp = (out / "walk_b" / "poses.csv").stat().st_mtime_ns
    run_batch(BatchOptions(session=session, out=out, exports=("trc", "c3d"), report=0, serial=True, progress=False))
    again = rows_of(out)
    assert again["walk_b"]["run"] == "kept" and again["walk_b"]["digest"] == rows["walk_b"]["digest"]
    assert (out / "walk_b" / "poses.csv").stat().st_mtime_ns == stamp
    assert again["walk_a"]["run"] == "ran" and again["walk_a"]["digest"] != rows["walk_a"]["digest"]
    assert json.loads((out / "walk_a" / "summary.json").read_text())["config"]["seed"] == 7
    assert again["wrong_cameras"]["status"] == "done" and again["bad_settings"]["status"] == "failed"
    assert not (out / ".partial").exists() or not any((out / ".partial").iterdir())


def _start_scheduler(folder: Path) -> tuple[subprocess.Popen, str]:
    info = folder / "scheduler.json"
    info.unlink(missing_ok=True)
    proc = subprocess.Popen([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                             "--scheduler-file", str(info)], stdout=subprocess.DEVNULL,
                            stderr=open(folder / "scheduler.log", "ab"))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if info.exists():
            try:
                return proc, json.loads(info.read_text())["address"]
            except (ValueError, KeyError):
                pass
        if proc.poll() is not None:
            raise RuntimeError(f"dask scheduler exited: {(folder / 'scheduler.log').read_text()[-2000:]}")
        time.sleep(0.2)
    raise RuntimeError("dask scheduler did not start in 60 s")


def _start_workers(folder: Path, address: str, count: int) -> dict[str, subprocess.Popen]:
    """``count`` dask workers on ports the system picks, by the address the scheduler knows
    each by (matched through their process ids)."""
    from distributed import Client

    env = {**os.environ, "POCL_MAX_PTHREAD_COUNT": "1"}
    procs = [subprocess.Popen([str(DASK), "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
                               "--host", "127.0.0.1", "--worker-port", "0", "--death-timeout", "30"],
                              stdout=subprocess.DEVNULL, stderr=open(folder / f"worker-{k}.log", "ab"), env=env)
             for k in range(count)]
    by_pid = {p.pid: p for p in procs}
    with Client(address, timeout=60) as client:
        client.wait_for_workers(count, timeout=60)
        seen = {pid: addr for addr, pid in client.run(os.getpid).items()}
    return {seen[pid]: proc for pid, proc in by_pid.items()}


def _batch(session: Path, out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "swarmcap.app.cli", "batch", str(session), "--out", str(out),
                             "--export", "trc", "--no-report", "--quiet", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _wait_for(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = predicate()
        if got:
            return got
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _attempts(out: Path) -> dict[str, list[str]]:
    found = {}
    for f in (out / ".partial").glob("*/attempts.txt"):
        lines = [ln.split()[0] for ln in f.read_text().splitlines() if ln.strip()]
        if lines:
            found[f.parent.name.rsplit("-", 1)[0]] = lines
    return found


def _stop(proc: subprocess.Popen | None) -> None:
    if proc is not None and proc.poll() is None:
        proc.kill()
        proc.wait(10)


def test_scheduler_and_workers_as_processes_worker_killed_then_scheduler_lost(tmp_path, short_take):
    """A ``dask scheduler`` and two ``dask worker`` processes on loopback (the session on the one
    disk they share). One worker is killed while it runs a trial: the trial is retried on the
    other and every trial ends done once. Then the scheduler is killed mid-batch: the command
    says so and exits 3; a rerun resumes."""
    session = make_session(tmp_path / "session", short_take, good=("walk_a", "walk_b", "walk_c"), broken=False)
    out = tmp_path / "out"
    procs: list[subprocess.Popen] = []
    batch = None
    try:
        scheduler, address = _start_scheduler(tmp_path)
        procs.append(scheduler)
        workers = _start_workers(tmp_path, address, 2)
        procs += workers.values()
        batch = _batch(session, out, "--scheduler", address)
        # kill the worker of the first trial that starts, while it is still running it
        trial, attempts = _wait_for(lambda: next(iter(_attempts(out).items()), None) if (out / ".partial").is_dir()
                                    else None, 120, "a trial to start")
        victim = attempts[0]
        workers[victim].send_signal(signal.SIGKILL)
        workers[victim].wait(10)
        assert not (out / trial / "trial.json").exists(), "the trial ended before its worker was killed"
        text, _ = batch.communicate(timeout=240)
        assert batch.returncode == 0, text
        rows = rows_of(out)
        assert {r["status"] for r in rows.values()} == {"done"} and set(rows) == {"walk_a", "walk_b", "walk_c"}
        survivor = next(a for a in workers if a != victim)
        assert rows[trial]["worker"] == survivor and rows[trial]["attempts"] == "2", rows[trial]
        record = json.loads((out / trial / "trial.json").read_text())
        assert record["worker"] == survivor
        assert (out / trial / "attempts.txt").read_text().split()[0] == victim
        for name in rows:                # every trial's outputs once, nothing left half-written
            assert sorted(p.name for p in (out / name).glob("*.trc")) == [f"{name}.trc"]
        assert not any((out / ".partial").iterdir())

        # the scheduler gone mid-batch: a clear error, exit 3; the rerun resumes
        out2 = tmp_path / "out2"
        batch = _batch(session, out2, "--scheduler", address)
        _wait_for(lambda: (out2 / ".partial").is_dir() and _attempts(out2), 120, "a trial to start")
        scheduler.send_signal(signal.SIGKILL)
        scheduler.wait(10)
        text, _ = batch.communicate(timeout=120)
        assert batch.returncode == 3, text
        assert "scheduler" in text and "rerun" in text
        batch = _batch(session, out2, "--serial")
        text, _ = batch.communicate(timeout=240)
        assert batch.returncode == 0, text
        assert {r["status"] for r in rows_of(out2).values()} == {"done"}
    finally:
        _stop(batch)
        for p in procs:
            _stop(p)


def test_serial_batch_with_opensim_and_exports(tmp_path, short_take):
    pytest.importorskip("opensim")
    session = make_session(tmp_path / "session", short_take, good=("walk_a",), broken=False)
    out = tmp_path / "out"
    outcome = run_batch(BatchOptions(session=session, out=out, exports=("trc", "bvh"), opensim=True, report=0,
                                     serial=True, progress=False))
    assert not outcome.failed, outcome.failed
    trial = out / "walk_a"
    assert (trial / "walk_a.trc").exists() and (trial / "walk_a.bvh").exists()
    assert (trial / "opensim" / "ik.mot").exists() and (trial / "opensim" / "model_scaled.osim").exists()
    assert json.loads((trial / "trial.json").read_text())["opensim_rms_cm"] > 0
    assert "<h2>OpenSim</h2>" in (trial / "report.html").read_text()
