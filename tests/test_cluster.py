"""Worker daemons on loopback: one estimate per frame, faults, keys, the command line.

The workers are real ``swarmcap worker`` processes (one PoCL thread each); most tests
share three of them, which is also how they serve session after session.
"""
import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from dataclasses import replace

import numpy as np
import pytest
import zmq

from swarmcap import TrackerConfig
from swarmcap.net.cluster_config import ClusterConfig
from swarmcap.net.local import start_worker, start_workers, stop_worker
from swarmcap.net.protocol import TO_COORDINATOR, pack, unpack
from swarmcap.net.coordinator import ClusterError, assign, on_workers
from swarmcap.runs.whole_take import make_tracker, track_take

FAST = dict(algorithm="rapso", particles=120, iterations=8, scale=1.0, seed=2)


#: the coordinator's settings in these tests: quick to notice a lost worker
CLUSTER = ClusterConfig(heartbeat_s=0.2, timeout_s=2.0, deadline_ms=3000.0)


def tracker_config(swarms: int) -> TrackerConfig:
    return TrackerConfig(swarms=swarms, **FAST)


def workers_at(endpoints, keys=None, **cluster):
    """``on_workers(endpoints)`` with ``CLUSTER``'s settings, ``cluster`` changed in them."""
    return on_workers(endpoints, keys=keys, cluster=replace(CLUSTER, **cluster))


@pytest.fixture(scope="module")
def workers():
    ws = start_workers(3, threads=1)
    yield ws
    codes = [stop_worker(w) for w in ws]
    assert codes == [0] * len(codes), [w.stderr()[-2000:] for w in ws]


def hello(endpoint: str, timeout_ms: int = 2000, curve=None) -> dict | None:
    """A worker's status, asked as a client would (None if it does not answer)."""
    ctx = zmq.Context.instance()
    sock = ctx.socket(zmq.DEALER)
    sock.setsockopt(zmq.LINGER, 0)
    if curve is not None:
        curve(sock)
    sock.connect(endpoint)
    try:
        sock.send_multipart(pack("hello", ""))
        if not sock.poll(timeout_ms):
            return None
        return unpack(sock.recv_multipart(), TO_COORDINATOR, 1 << 20).header
    finally:
        sock.close(0)


def test_assign_spreads_contiguous_blocks():
    assert assign(8, ["a", "b", "c"]) == {"a": (0, 1, 2), "b": (3, 4, 5), "c": (6, 7)}
    assert assign(2, ["a", "b", "c"]) == {"a": (0,), "b": (1,)}
    assert assign(4, []) == {}


def test_three_workers_give_one_estimate_per_frame(take, workers):
    config = tracker_config(6)
    with make_tracker(take, config, remote=workers_at([w.control for w in workers])) as tracker:
        result = track_take(take, config, tracker=tracker)
        reports = tracker.remote.frames
    summary = tracker.remote.summary()       # after close: with the workers' own counters
    assert len(result.frames) == take.frame_count == len(reports)
    assert [r.frame for r in reports] == list(range(take.frame_count))
    for r in reports:
        assert set(r.answered) == {w.control for w in workers} and not r.missing
        assert sorted(i for _, ids in r.assignment for i in ids) == list(range(6))
        assert r.best_worker in r.answered and r.bytes_out > 0 and r.bytes_in > 0
        # the best answer, or better where the local limb-swap check found a better pose
        assert result.fitness[r.frame] <= min(a.fitness for a in r.answers) + 1e-6
        assert sum(a.evaluations for a in r.answers) == 120 * 9
    assert np.mean(result.errors) < 60.0, result.errors
    assert summary["frames_with_missing_worker"] == 0 and summary["late_answers"] == 0
    # every chosen answer was scored again here, and honest workers' claims held up
    assert summary["rescored"] == take.frame_count and summary["fitness_mismatches"] == 0
    assert summary["answers_outside_limits"] == 0 and summary["unusable"] == {}
    # each worker shared bests with the others, and none of them was dropped as bad
    for endpoint, info in summary["per_worker"].items():
        ex = info["worker"]["exchange"]
        assert ex["received"] > 0 and ex["sent"] > 0, endpoint
        assert not {"malformed", "version", "layout", "wrong_session"} & set(ex["dropped"]), ex


def test_two_worker_processes_draw_different_swarms(take, workers):
    """Sub-swarm streams come from (seed, frame, swarm id): two processes explore differently,
    and a swarm id draws the same particles whichever process runs it."""
    config = tracker_config(2).with_(particles=60, iterations=0)

    def first_frame(endpoints):
        with make_tracker(take, config, remote=workers_at(endpoints)) as tracker:
            track_take(take, config, frames=1, tracker=tracker)
            return {i: f for a in tracker.remote.frames[0].answers for i, f in zip(a.swarm_ids, a.init_fitness)}

    two = first_frame([workers[0].control, workers[1].control])
    one = first_frame([workers[2].control])
    assert sorted(two) == sorted(one) == [0, 1]
    assert two[0] != two[1]
    assert two == one


def test_lockstep_gives_the_same_poses_on_any_number_of_workers(take, workers):
    config = tracker_config(4)

    def poses(endpoints):
        with make_tracker(take, config, remote=workers_at(endpoints, lockstep=True)) as tracker:
            return track_take(take, config, frames=3, tracker=tracker).poses

    three = poses([w.control for w in workers])
    np.testing.assert_array_equal(three, poses([workers[2].control]))


def test_killing_one_of_three_workers_loses_no_frame_and_it_rejoins(take, workers):
    # lockstep: the run does not depend on timing, so the two runs differ by what the
    # kill did, not by the timing of the asynchronous exchange
    config = tracker_config(6).with_(particles=240, iterations=12)
    endpoints = [w.control for w in workers]
    remote = workers_at(endpoints, lockstep=True, lockstep_wait_ms=10000.0)
    with make_tracker(take, config, remote=remote) as tracker:
        ref = track_take(take, config, tracker=tracker)
    reference = float(np.mean(ref.errors))
    victim = workers[2]
    port = victim.control.rsplit(":", 1)[1]
    state = {}

    def on_frame(est, snapshot):
        if est.frame == 2:
            # it dies in the middle of frame 3, before it has shared anything (stopped first,
            # so that what the others saw of it does not depend on timing)
            os.kill(victim.process.pid, signal.SIGSTOP)
            threading.Timer(0.05, victim.process.kill).start()
        if est.frame == 4:        # bring a new worker up on the same address; it rejoins
            victim.process.wait()
            state["new"] = start_worker(threads=1, bind=f"tcp://127.0.0.1:{port}",
                                        args=["--publish", "tcp://127.0.0.1:0"])
            end = time.monotonic() + 60
            while tracker.remote.states()[victim.control] != "ready" and time.monotonic() < end:
                time.sleep(0.05)

    try:
        with make_tracker(take, config, remote=remote) as tracker:
            result = track_take(take, config, tracker=tracker, on_frame=on_frame)
            reports = tracker.remote.frames
            summary = tracker.remote.summary()
    finally:
        if "new" in state:
            workers[2] = state["new"]      # the fixture stops it
    assert len(result.frames) == take.frame_count and np.all(np.isfinite(result.poses))
    assert abs(np.mean(result.errors) - reference) < 5.0, (np.mean(result.errors), reference)
    # lost early in frame 3, its sub-swarms went to the others for that frame too (sent again),
    # so, with lockstep, not even frame 3 differs from the run without the kill
    assert summary["frames_resent"] == 1 and reports[3].resent
    np.testing.assert_array_equal(result.poses, ref.poses)
    lost = summary["workers_lost"]
    assert lost.get("disconnect", 0) + lost.get("heartbeat", 0) >= 1, summary
    # while it was down its sub-swarms ran on the other two
    down = [r for r in reports if 4 <= r.frame <= 4]
    for r in down:
        assert victim.control not in dict(r.assignment)
        assert sorted(i for _, ids in r.assignment for i in ids) == list(range(6))
    assert summary["rejoins"] >= 1
    assert victim.control in reports[-1].answered


def test_a_stopped_worker_never_stalls_a_frame_beyond_the_deadline(take, workers):
    # the deadline is far below the heartbeat timeout: only the deadline can end these frames
    config = tracker_config(3)
    slow = workers[1]
    remote = workers_at([w.control for w in workers], deadline_ms=300.0, timeout_s=30.0)
    with make_tracker(take, config, remote=remote) as tracker:
        def on_frame(est, snapshot):
            if est.frame == 1:
                os.kill(slow.process.pid, signal.SIGSTOP)
            if est.frame == 4:
                os.kill(slow.process.pid, signal.SIGCONT)
        try:
            result = track_take(take, config, frames=6, tracker=tracker, on_frame=on_frame)
        finally:
            os.kill(slow.process.pid, signal.SIGCONT)
        reports = tracker.remote.frames
        before = hello(slow.control)["counters"].get("frames_superseded", 0)
    assert len(result.frames) == 6
    for r in reports[2:5]:
        assert r.missing == (slow.control,) and r.deadline_hit
        assert r.wait_ms < 300.0 + 2500.0          # bounded by the deadline, not the 30 s timeout
    # resumed, it found the frames it had missed queued and went for the newest
    assert before >= 1


def test_a_dead_coordinator_loses_its_session_and_the_worker_serves_the_next(tmp_path, take, workers):
    target = workers[0]
    script = textwrap.dedent(f"""
        import time
        from swarmcap import TrackerConfig, default_body
        from swarmcap.lab.model_scenes import corner_cameras
        from swarmcap.net.coordinator import Coordinator
        from swarmcap.net.cluster_config import ClusterConfig
        config = TrackerConfig(particles=40, iterations=2, scale=1.0)
        c = Coordinator([{target.control!r}], corner_cameras(480, 270), default_body(), config,
                        ClusterConfig(heartbeat_s=0.2, timeout_s=1.0))
        print("up", flush=True)
        time.sleep(120)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert proc.stdout.readline().strip() == b"up", proc.stderr.read().decode()[-2000:]
        status = hello(target.control)
        assert status["busy_session"] != ""
        before = status["counters"].get("coordinators_lost", 0)
        proc.kill()
        proc.wait()
        end = time.monotonic() + 15
        while time.monotonic() < end and hello(target.control)["busy_session"]:
            time.sleep(0.1)
        status = hello(target.control)
        assert status["busy_session"] == "" and status["counters"]["coordinators_lost"] == before + 1
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    # and it takes the next session
    config = tracker_config(1)
    with make_tracker(take, config, remote=workers_at([target.control])) as tracker:
        assert len(track_take(take, config, frames=2, tracker=tracker).frames) == 2


def test_bad_control_messages_are_dropped_and_counted(workers):
    endpoint = workers[0].control
    before = hello(endpoint)["counters"]
    sock = zmq.Context.instance().socket(zmq.DEALER)
    sock.setsockopt(zmq.LINGER, 0)
    sock.connect(endpoint)
    try:
        sock.send_multipart([b"\x80\x04\x95 a pickle"])                                           # malformed
        sock.send_multipart([json.dumps({"v": 1, "kind": "hello", "session": ""}).encode()])      # old version
        # oversized in all (each part under the socket's limit): received, dropped, counted
        sock.send_multipart([*pack("frame", "ab" * 8, {"frame": 0}), b"\0" * (33 << 20), b"\0" * (33 << 20)])
        sock.send_multipart(pack("frame", "cd" * 8, {"frame": 0}, [np.zeros(27)]))               # no such session
        time.sleep(0.3)
    finally:
        sock.close(0)
    # one part over the socket's MAXMSGSIZE: never received whole; the connection is cut, and counted
    cut = zmq.Context.instance().socket(zmq.DEALER)
    cut.setsockopt(zmq.LINGER, 0)
    cut.connect(endpoint)
    try:
        cut.send_multipart([*pack("frame", "ab" * 8, {"frame": 0}), b"\0" * (70 << 20)])
        time.sleep(0.5)
    finally:
        cut.close(0)
    after = hello(endpoint)["counters"]
    for key in ("dropped_malformed", "dropped_version", "dropped_oversized", "dropped_wrong_session"):
        assert after.get(key, 0) == before.get(key, 0) + 1, (key, before, after)
    assert after.get("connections_cut", 0) >= before.get("connections_cut", 0) + 2, (before, after)


def test_sigterm_stops_a_worker_cleanly_mid_take(take, workers):
    extra = start_worker(threads=1)
    config = tracker_config(4)
    with make_tracker(take, config, remote=workers_at([workers[0].control, extra.control])) as tracker:
        def on_frame(est, snapshot):
            if est.frame == 2:
                extra.process.send_signal(signal.SIGTERM)
        result = track_take(take, config, frames=7, tracker=tracker, on_frame=on_frame)
        summary = tracker.remote.summary()
    assert extra.process.wait(20) == 0, extra.stderr()[-2000:]
    stop_worker(extra)
    assert len(result.frames) == 7
    assert summary["workers_lost"].get("left") == 1
    assert tracker.remote.frames[-1].answered == (workers[0].control,)


def test_curve_keys_admit_known_clients_and_refuse_the_others(tmp_path, take):
    from swarmcap.net.security import ClientKeys, NodeKeys, make_keys

    keys, allowed = tmp_path / "keys", tmp_path / "allowed"
    allowed.mkdir()
    for name in ("worker", "coordinator", "stranger"):
        make_keys(keys, name)
    for name in ("worker", "coordinator"):
        (allowed / f"{name}.key").write_text((keys / f"{name}.key").read_text())
    args = ["--key", str(keys / "worker.key_secret"), "--allow", str(allowed)]
    secured = start_workers(2, threads=1, args=args)
    try:
        endpoint = secured[0].control
        client = ClientKeys.load(keys / "coordinator.key_secret", keys / "worker.key")
        stranger = ClientKeys.load(keys / "stranger.key_secret", keys / "worker.key")
        assert hello(endpoint, 1000) is None                                 # plain TCP: no handshake
        assert hello(endpoint, 1000, curve=stranger.make_client) is None     # unknown key: refused
        status = hello(endpoint, 2000, curve=client.make_client)
        assert status is not None and status["public_key"] == NodeKeys.load(keys / "worker.key_secret").public_text
        assert status["counters"].get("clients_refused", 0) >= 1
        # a coordinator with the right keys tracks; the workers' bests also travel encrypted
        config = tracker_config(2)
        with make_tracker(take, config, remote=workers_at([w.control for w in secured], keys=client)) as tracker:
            assert len(track_take(take, config, frames=3, tracker=tracker).frames) == 3
        summary = tracker.remote.summary()
        assert all(v["worker"]["exchange"]["received"] > 0 for v in summary["per_worker"].values())
        # a key the workers do not allow is known at the handshake: the default timeouts are not waited out
        t0 = time.monotonic()
        with pytest.raises(ClusterError, match=f"no usable worker: {endpoint}: refused our key"):
            make_tracker(take, config, remote=workers_at([endpoint], keys=stranger))
        assert time.monotonic() - t0 < 10.0
    finally:
        assert [stop_worker(w) for w in secured] == [0, 0]


def test_plain_tcp_beyond_loopback_needs_insecure():
    from swarmcap.net.worker import main as worker_main

    assert worker_main(["--bind", "tcp://0.0.0.0:0"]) == 2
    with pytest.raises(ValueError, match="--insecure"):
        from swarmcap.net.coordinator import Coordinator
        from swarmcap.lab.model_scenes import corner_cameras
        from swarmcap import default_body

        Coordinator(["tcp://10.9.8.7:5601"], corner_cameras(480, 270), default_body(), TrackerConfig())


def test_worker_settings_command_line_over_config_over_defaults(tmp_path):
    from swarmcap.net.worker import WorkerConfig, build_parser, config_from_args

    cfg = tmp_path / "worker.toml"
    cfg.write_text('[worker]\nbind = "tcp://127.0.0.1:7001"\nmax_message_mb = 8.0\n')
    parse = build_parser().parse_args
    assert config_from_args(parse([])) == WorkerConfig()
    got = config_from_args(parse(["--config", str(cfg)]))
    assert (got.bind, got.max_message_mb, got.insecure) == ("tcp://127.0.0.1:7001", 8.0, False)
    got = config_from_args(parse(["--config", str(cfg), "--bind", "tcp://127.0.0.1:7005"]))
    assert (got.bind, got.max_message_mb) == ("tcp://127.0.0.1:7005", 8.0)
    cfg.write_text("[worker]\nbnd = 1\n")
    with pytest.raises(ValueError, match=r"unknown \[worker\] keys \['bnd'\]"):
        config_from_args(parse(["--config", str(cfg)]))


def test_track_command_with_local_workers(take_dir, tmp_path):
    from swarmcap.app.cli import main as cli_main

    cfg = tmp_path / "settings.toml"
    cfg.write_text("[tracker]\nparticles = 60\nswarms = 2\n\n[cluster]\ndeadline_ms = 2500.0\nheartbeat_s = 0.2\n")
    out = tmp_path / "run"
    code = cli_main(["track", str(take_dir), "--out", str(out), "--local-workers", "2", "--worker-threads", "1",
                     "--config", str(cfg), "--iterations", "3", "--scale", "1", "--frames", "3", "--quiet"])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 3 and summary["complete"]
    # command line over --config over tracker.toml
    assert summary["config"]["particles"] == 60 and summary["config"]["iterations"] == 3
    assert summary["config"]["cluster"]["deadline_ms"] == 2500.0 and summary["config"]["cluster"]["timeout_s"] == 3.0
    cluster = summary["cluster"]
    assert len(cluster["workers"]) == 2 and cluster["frames"] == 3 and cluster["frames_with_missing_worker"] == 0
    rows = (out / "cluster.csv").read_text().splitlines()
    assert rows[0].startswith("frame,answered,missing") and len(rows) == 4
    assert all(len(r.split(",")[1].split(";")) == 2 for r in rows[1:])


def _with_true_landmarks(obs, take, frame: int, shift_px: float = 0.0):
    """``obs`` with the model keypoints of the ground truth of ``frame`` as its landmarks
    (every view, weight 1), moved by ``shift_px``."""
    from swarmcap.vision.keypoints import KEYPOINTS
    from swarmcap.world.pose import JOINT_INDEX

    truth = take.ground_truth.as_model_joints()[frame]
    a = truth[[JOINT_INDEX[j] for j in KEYPOINTS.joints]]
    b = truth[[JOINT_INDEX[j] for j in KEYPOINTS.toward]]
    pts = a + np.asarray(KEYPOINTS.offset)[:, None] * (b - a)
    kp = np.stack([c.project(pts) for c in obs.cameras]).astype(np.float32) + np.float32(shift_px)
    return obs.with_keypoints(kp, np.ones(kp.shape[:2], np.float32))


def test_workers_score_the_landmarks_as_this_process_does(take, workers):
    """With landmarks in the fitness (f3), the compact observation carries them: the worker's
    claimed fitness of its best pose is what the coordinator scores for that pose, frame after
    frame (fitness_mismatches stays 0), and the landmarks pull the estimate."""
    base = tracker_config(2)
    config = base.with_(evidence=replace(base.evidence, kind="keypoints"))
    assert config.fitness.w3 > 0
    with make_tracker(take, config, remote=workers_at([workers[0].control])) as tracker:
        tracker.start(joints=take.init.frame(int(take.init.frames[0])))
        for i in range(3):
            obs = _with_true_landmarks(tracker.preprocessor.observe(take.images(i)), take, i)
            assert obs.keypoints is not None
            est = tracker.step_observation(obs)
            assert np.isfinite(est.fitness)
        counters = tracker.remote.summary()
    assert counters["fitness_mismatches"] == 0, counters
