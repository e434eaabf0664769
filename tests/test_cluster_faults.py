"""The cluster under faults and bad peers: workers that refuse us or stay silent, sessions
and frames that must not kill a worker, answers and bests that must not be trusted, keys.

Loopback only; the workers are real ``swarmcap worker`` processes (one PoCL thread) or,
where a fault is injected, a ``WorkerDaemon`` in this process.
"""
import json
import os
import socket
import stat
import subprocess
import sys
import threading
import time
from dataclasses import replace

import numpy as np
import pytest
import zmq

from swarmcap import TrackerConfig, default_body
from swarmcap.lab.model_scenes import corner_cameras
from swarmcap.net import compact
from swarmcap.net.cluster_config import ClusterConfig
from swarmcap.net.coordinator import ClusterError, Coordinator, on_workers, session_fields
from swarmcap.net.local import start_worker, stop_worker
from swarmcap.net.protocol import TO_COORDINATOR, pack, unpack
from swarmcap.net.security import ClientKeys, KeyFileError, NodeKeys, make_keys
from swarmcap.runs.whole_take import make_tracker, track_take
from swarmcap.world.pose import LAYOUT

FAST = dict(algorithm="rapso", particles=60, iterations=3, scale=1.0, seed=2)


#: the coordinator's settings in these tests: quick to notice a lost worker
CLUSTER = ClusterConfig(heartbeat_s=0.2, timeout_s=2.0, deadline_ms=3000.0)


def tracker_config(swarms: int = 1) -> TrackerConfig:
    return TrackerConfig(swarms=swarms, **FAST)


def workers_at(endpoints, keys=None, **cluster):
    """``on_workers(endpoints)`` with ``CLUSTER``'s settings, ``cluster`` changed in them."""
    return on_workers(endpoints, keys=keys, cluster=replace(CLUSTER, **cluster))


@pytest.fixture
def nobody():
    """``tcp://127.0.0.1:PORT`` where nothing listens: the port is bound (by the system's
    choice) and held, never listened on, so no other process can take it during the test."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        yield f"tcp://127.0.0.1:{s.getsockname()[1]}"


@pytest.fixture(scope="module")
def worker():
    w = start_worker(threads=1)
    yield w
    assert stop_worker(w) == 0, w.stderr()[-3000:]


# ---------------------------------------------------------------- reaching the workers
def test_a_silent_worker_is_given_up_after_the_connect_timeout(take, nobody):
    config = tracker_config()
    t0 = time.monotonic()
    with pytest.raises(ClusterError, match=rf"no usable worker: {nobody}: no answer within 1.5 s"):
        make_tracker(take, config, remote=workers_at([nobody], connect_timeout_s=1.5))   # setup_timeout_s stays 120 s
    assert time.monotonic() - t0 < 6.0


def test_a_worker_speaking_another_protocol_is_known_at_the_handshake(take, tmp_path, worker):
    """CURVE keys towards a plain worker: the handshake fails, which ends the wait at once."""
    make_keys(tmp_path, "coordinator")
    make_keys(tmp_path, "worker")
    keys = ClientKeys.load(tmp_path / "coordinator.key_secret", tmp_path / "worker.key")
    t0 = time.monotonic()
    with pytest.raises(ClusterError, match=rf"{worker.control}: wrong protocol"):
        make_tracker(take, tracker_config(), remote=workers_at([worker.control], keys=keys))
    assert time.monotonic() - t0 < 10.0


def test_some_workers_unusable_the_run_goes_on_with_the_others_and_says_so(take, worker, caplog, nobody):
    config = tracker_config(2)
    with caplog.at_level("WARNING"):
        with make_tracker(take, config, remote=workers_at([worker.control, nobody], connect_timeout_s=1.0)) as tracker:
            assert len(track_take(take, config, frames=2, tracker=tracker).frames) == 2
    summary = tracker.remote.summary()
    assert list(summary["unusable"]) == [nobody] and "no answer" in summary["unusable"][nobody]
    assert all(f.answered == (worker.control,) for f in tracker.remote.frames)
    assert any("going on with 1 of 2 workers" in r.message and nobody in r.message for r in caplog.records)


def _track_cli(take_dir, out, *extra, timeout=60):
    cmd = [sys.executable, "-m", "swarmcap.app.cli", "track", str(take_dir), "--out", str(out), "--quiet",
           "--particles", "40", "--iterations", "2", "--frames", "2", *extra]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    return proc, time.monotonic() - t0


def test_the_command_line_ends_at_once_with_code_3_when_every_worker_refuses_our_key(take_dir, tmp_path, nobody):
    keys, allowed = tmp_path / "keys", tmp_path / "allowed"
    allowed.mkdir()
    for name in ("worker", "coordinator", "stranger"):
        make_keys(keys, name)
    (allowed / "coordinator.key").write_text((keys / "coordinator.key").read_text())
    w = start_worker(threads=1, args=["--key", str(keys / "worker.key_secret"), "--allow", str(allowed)])
    try:
        out = tmp_path / "run"
        proc, took = _track_cli(take_dir, out, "--workers", f"{w.control},{nobody}", "--connect-timeout", "3",
                                "--key", str(keys / "stranger.key_secret"), "--server-key", str(keys / "worker.key"))
    finally:
        assert stop_worker(w) == 0
    assert proc.returncode == 3, proc.stderr[-2000:]
    assert took < 30.0, took
    err = proc.stderr
    assert f"{w.control}: refused our key" in err and f"{nobody}: no answer within 3 s" in err, err[-2000:]
    # nothing written that a resumed run would trust
    assert not out.exists() or not any(out.rglob("*")), sorted(out.rglob("*"))


def test_probe_classifies_each_worker(worker, nobody):
    from swarmcap.net.coordinator import probe

    got = probe([worker.control, nobody], timeout_s=1.0)
    assert got[worker.control] is None and got[nobody].startswith("no answer within 1 s")


# ---------------------------------------------------------------- a worker no message can kill
def _client(endpoint: str) -> zmq.Socket:
    sock = zmq.Context.instance().socket(zmq.DEALER)
    sock.setsockopt(zmq.LINGER, 0)
    sock.connect(endpoint)
    return sock


def _answers(sock, kinds, timeout_s: float) -> list:
    """Messages of ``kinds`` received within ``timeout_s`` (stops at the first of them)."""
    out, end = [], time.monotonic() + timeout_s
    while time.monotonic() < end:
        if not sock.poll(max(1, int((end - time.monotonic()) * 1000))):
            break
        msg = unpack(sock.recv_multipart(), TO_COORDINATOR, 1 << 22)
        if msg.kind in kinds:
            out.append(msg)
            break
    return out


def _session(cameras, config, **swarm) -> dict:
    fields = session_fields(cameras, default_body(), config, CLUSTER)
    fields["swarm"] = {**fields["swarm"], **swarm}
    return fields


def _hello(endpoint) -> dict:
    sock = _client(endpoint)
    try:
        sock.send_multipart(pack("hello", ""))
        got = _answers(sock, ("status",), 10.0)
        assert got, "the worker does not answer any more"
        return got[0].header
    finally:
        sock.close(0)


def test_a_session_beyond_the_limits_is_refused_naming_the_field(worker):
    cams = corner_cameras(160, 90)
    config = tracker_config()
    cases = {"swarm.particles": _session(cams, config, particles=10 ** 6),
             "swarm.iterations": _session(cams, config, iterations=10 ** 5)}
    big = _session(corner_cameras(160, 90), config)
    big["cameras"][0]["size"] = [100000, 90]
    cases["size[0] (width)"] = big
    many = _session(cams, config)
    many["cameras"] = [dict(many["cameras"][0], name=f"c{i}") for i in range(20)]
    cases["cameras = 20"] = many
    for i, (field, fields) in enumerate(cases.items()):
        sock = _client(worker.control)
        try:
            session = f"{i + 1:02d}" * 8
            sock.send_multipart(pack("session", session, fields))
            got = _answers(sock, ("refused", "ready"), 30.0)
            assert got and got[0].kind == "refused", (field, got)
            assert field in got[0].header["reason"] and "limit" in got[0].header["reason"], got[0].header
        finally:
            sock.close(0)


def test_worker_limits_on_the_command_line(tmp_path):
    from swarmcap.net.worker import WorkerConfig, build_parser, config_from_args

    got = config_from_args(build_parser().parse_args(["--max-particles", "500", "--max-camera-width", "640"]))
    assert (got.max_particles, got.max_camera_width) == (500, 640)
    assert got.max_iterations == WorkerConfig().max_iterations
    with pytest.raises(ValueError, match="max_cameras"):
        WorkerConfig(max_cameras=0)


def _mutations(rng, fields: dict):
    """Malformed and oversized variants of a session header (seeded)."""
    junk = [None, -1, 0, 2 ** 63, 1e308, float("inf"), "x" * 300, [], {}, [1] * 5000, True, {"a": [[[]]]}]

    def pick():
        v = junk[int(rng.integers(len(junk)))]
        return None if isinstance(v, float) and not np.isfinite(v) else v

    keys = list(fields)
    kind = int(rng.integers(8))
    f = json.loads(json.dumps(fields))
    if kind == 0:
        f[keys[int(rng.integers(len(keys)))]] = pick()
    elif kind == 1:
        del f[keys[int(rng.integers(len(keys)))]]
    elif kind == 2:
        sk = list(f["swarm"])
        f["swarm"][sk[int(rng.integers(len(sk)))]] = pick()
    elif kind == 3:
        f["swarm"]["particles"] = int(rng.choice([10 ** 6, 10 ** 9, 2 ** 40]))
    elif kind == 4:
        f["swarm"]["iterations"] = int(rng.choice([10 ** 6, 10 ** 9]))
    elif kind == 5:
        f["cameras"][0]["size"] = [int(rng.choice([0, -5, 10 ** 5, 2 ** 31])), int(rng.choice([90, 10 ** 6]))]
    elif kind == 6:
        f["fitness"]["band_rows"] = int(rng.choice([16 * 10 ** 5, 2 ** 30]))
    else:
        f["cameras"] = [f["cameras"][0]] * int(rng.choice([0, 65, 200]))
    return f


def _frame_mutations(rng, ok_data: dict, ok_buffers: list):
    kind = int(rng.integers(7))
    data, buffers = dict(ok_data), list(ok_buffers)
    if kind == 0:
        data[list(data)[int(rng.integers(len(data)))]] = int(rng.choice([0, 10 ** 6, 2 ** 40, -1]))
    elif kind == 1:
        buffers = [rng.bytes(int(rng.integers(0, 5000))) for _ in range(int(rng.integers(0, 4)))]
    elif kind == 2:
        data.update(compress="zlib")
        import zlib

        buffers = [zlib.compress(b"\0" * (8 << 20)), zlib.compress(b"\0" * (8 << 20))]    # a small bomb
    elif kind == 3:
        data.update(views=64, height=16384, width=16384)
    elif kind == 4:
        buffers = buffers[:1]
    elif kind == 5:
        data = "not an object"
    else:
        buffers = [b + b"\0" for b in buffers]
    return data, buffers


def test_fuzzed_sessions_and_frames_never_end_a_live_worker(take, worker):
    """A few hundred malformed or oversized sessions and frames (seeded; at most ~90 s),
    then a real session tracks."""
    rng = np.random.default_rng(16)
    cams = corner_cameras(160, 90)
    config = tracker_config()
    base = _session(cams, config)
    t_end = time.monotonic() + 90.0
    sent = 0
    sock = _client(worker.control)
    try:
        for i in range(200):
            if time.monotonic() > t_end:
                break
            session = f"{i:04x}" + "f" * 12
            sock.send_multipart(pack("session", session, _mutations(rng, base)))
            sent += 1
            got = _answers(sock, ("refused", "ready"), 20.0)
            assert got, f"no answer to fuzzed session {i}"
            if got[0].kind == "ready":
                sock.send_multipart(pack("end", session))
                _answers(sock, ("ended",), 5.0)
        # one good session, then malformed frames (and raw garbage) in it
        session = "ab" * 16
        sock.send_multipart(pack("session", session, base))
        got = _answers(sock, ("refused", "ready"), 60.0)
        assert got and got[0].kind == "ready", got and got[0].header
        from swarmcap.vision.observation import Observation  # noqa: F401  (the decoder's type)

        scaled = cams.scaled(config.scale)
        V, (W, H) = len(scaled), scaled[0].size
        ok_data = {"views": V, "height": H, "width": W, "scale": config.scale,
                   "edge_step": compact.edge_step(config.fitness.d_max), "compress": "none"}
        ok_buffers = [bytes(V * H * ((W + 7) // 8)), bytes(V * H * W)]
        center = np.ascontiguousarray(LAYOUT.clip(np.zeros(LAYOUT.size)), "<f8")
        for t in range(150):
            if time.monotonic() > t_end:
                break
            data, buffers = _frame_mutations(rng, ok_data, ok_buffers)
            fields = {"frame": t, "attempt": 0, "swarm_ids": [0], "peers": [], "data": data}
            if t % 10 == 9:
                sock.send_multipart([rng.bytes(int(rng.integers(1, 300)))])
            else:
                sock.send_multipart(pack("frame", session, fields, [center, *buffers]))
            sent += 1
            if t % 25 == 0:
                sock.send_multipart(pack("heartbeat", session))
        sock.send_multipart(pack("end", session))
        _answers(sock, ("ended",), 30.0)
    finally:
        sock.close(0)
    assert sent >= 250
    assert worker.process.poll() is None, worker.stderr()[-3000:]
    counters = _hello(worker.control)["counters"]
    assert counters.get("sessions_refused", 0) > 0 and counters.get("dropped_malformed", 0) > 0, counters
    # the worker still serves a real session
    config = tracker_config(1)
    with make_tracker(take, config, remote=workers_at([worker.control])) as tracker:
        assert len(track_take(take, config, frames=2, tracker=tracker).frames) == 2


class _Exploding:
    """A fitness whose evaluation fails as a full memory or a broken OpenCL device would."""

    def __init__(self, exc):
        self.exc = exc

    def evaluate(self, obs, poses, **kw):
        raise self.exc


@pytest.mark.parametrize("make_exc", [lambda: MemoryError("out of memory"),
                                      lambda: __import__("pyopencl").Error("CL_OUT_OF_RESOURCES")],
                         ids=["MemoryError", "OpenCL"])
def test_a_failure_inside_a_session_ends_the_session_not_the_daemon(make_exc, take):
    from swarmcap.net.worker import WorkerConfig, WorkerDaemon

    daemon = WorkerDaemon(WorkerConfig(bind="tcp://127.0.0.1:0"))
    real = daemon.fitness_for
    daemon.fitness_for = lambda session: (_Exploding(make_exc()), False)
    served = threading.Thread(target=daemon.serve, daemon=True)
    served.start()
    try:
        config = tracker_config(1)
        with pytest.raises(ClusterError):
            with make_tracker(take, config, remote=workers_at([daemon.control_endpoint])) as tracker:
                track_take(take, config, frames=1, tracker=tracker)
        assert served.is_alive()
        assert daemon.counters["sessions_failed"] >= 1
        daemon.fitness_for = real
        with make_tracker(take, config, remote=workers_at([daemon.control_endpoint])) as tracker:
            assert len(track_take(take, config, frames=1, tracker=tracker).frames) == 1
    finally:
        daemon.stop()
        served.join(10.0)


# ---------------------------------------------------------------- bests and answers not trusted
def test_a_peer_best_outside_the_joint_limits_is_dropped_and_counted():
    from swarmcap.net.exchange import ZmqExchange
    from swarmcap.net.protocol import encode

    ctx = zmq.Context.instance()
    with ZmqExchange("tcp://127.0.0.1:*", dim=LAYOUT.size, context=ctx, session="ab" * 8) as rx:
        pub = ctx.socket(zmq.PUB)
        pub.setsockopt(zmq.LINGER, 0)
        port = pub.bind_to_random_port("tcp://127.0.0.1")
        rx.set_peers([f"tcp://127.0.0.1:{port}"])
        bad = LAYOUT.clip(np.zeros(LAYOUT.size))
        bad[6] = LAYOUT.upper[6] + 1.0           # spine_flex beyond its limit
        good = LAYOUT.clip(np.zeros(LAYOUT.size))
        # subscribed once a best of frame 0 gets through (no sleep for the slow joiner)
        end = time.monotonic() + 5.0
        while time.monotonic() < end and not rx.collect(0, 0):
            pub.send_multipart(encode(2, 0, good, 0.9, "ab" * 8))
            time.sleep(0.01)
        try:
            for pose, fit in ((bad, 0.01), (good, 0.5)):
                pub.send_multipart(encode(1, 1, pose, fit, "ab" * 8))
            end = time.monotonic() + 3.0
            got = []
            while time.monotonic() < end and not got:
                got = rx.collect(0, 1)
                time.sleep(0.05)
        finally:
            pub.close(0)
        assert [f for _, f in got] == [0.5]
        assert rx.stats.dropped["outside_limits"] == 1


#: a worker that sets up every session and answers frame t with poses[t % len(poses)] and
#: a near-perfect fitness; it prints its endpoint, then serves until stdin closes, and
#: prints the kinds of the messages it got at the end
_LIAR = r"""
import json, sys, threading
import numpy as np, zmq
from swarmcap.net.protocol import pack
poses = [np.asarray(p, "<f8") for p in json.loads(sys.argv[1])]
ctx = zmq.Context()
sock = ctx.socket(zmq.ROUTER)
sock.setsockopt(zmq.LINGER, 0)
print(f"tcp://127.0.0.1:{sock.bind_to_random_port('tcp://127.0.0.1')}", flush=True)
stop = threading.Event()
threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
status = {"state": "idle", "busy_session": "", "publish_port": 5999, "publish_host": "127.0.0.1", "public_key": None}
owner, got = "", []
while not stop.is_set():
    if not sock.poll(50):
        continue
    ident, *frames = sock.recv_multipart()
    h = json.loads(frames[0])
    got.append(h["kind"])
    if h["kind"] == "hello":
        sock.send_multipart([ident, *pack("status", h["session"], {**status, "busy_session": owner})])
    elif h["kind"] == "session":
        owner = h["session"]
        sock.send_multipart([ident, *pack("ready", owner, {"setup_ms": 1.0})])
    elif h["kind"] == "heartbeat":
        sock.send_multipart([ident, *pack("heartbeat", owner)])
    elif h["kind"] == "frame":
        sock.send_multipart([ident, *pack("result", owner, {
            "frame": h["frame"], "attempt": h["attempt"], "swarm_ids": h["swarm_ids"], "fitness": 1e-6,
            "init_fitness": [1e-6], "evaluations": 1, "ms": {"decode": 0.0, "optimise": 0.0},
            "exchange": {"s": 0.0, "received": 0}}, [poses[h["frame"] % len(poses)]])])
    elif h["kind"] == "end":
        sock.send_multipart([ident, *pack("ended", owner, {"frames": 0})])
        owner = ""
print(json.dumps(got), flush=True)
"""


class FakeWorker:
    """``_LIAR`` in a process of its own, answering frame t with ``poses[t % len(poses)]``.

    A process, as the honest worker is: in a thread of the test's process, a fake worker
    sometimes answered nothing for seconds after this file's earlier tests (a hello from
    another context went unanswered for 10 s, in about 1 run in 10). ``received``: the
    kinds of the messages it got, once it has ended.
    """

    def __init__(self, poses):
        self.poses = [np.asarray(p, float).tolist() for p in poses]
        self.received: list[str] = []

    def __enter__(self) -> "FakeWorker":
        self.process = subprocess.Popen([sys.executable, "-c", _LIAR, json.dumps(self.poses)],
                                        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self.endpoint = self.process.stdout.readline().strip()
        assert self.endpoint.startswith("tcp://"), f"the fake worker did not start: {self.endpoint!r}"
        return self

    def __exit__(self, *exc) -> None:
        out, _ = self.process.communicate("", timeout=10)
        self.received = json.loads(out.strip().splitlines()[-1]) if out.strip() else []
        assert self.process.returncode == 0, f"the fake worker failed (exit {self.process.returncode})"


def test_the_coordinator_rescores_the_chosen_answer_and_drops_poses_outside_the_limits(take, worker):
    """One honest worker and one that claims a near-perfect fitness for a wrong pose (or
    sends a pose outside the joint limits): the honest answer is taken, both counted."""
    start = LAYOUT.clip(np.zeros(LAYOUT.size))
    outside = start.copy()
    outside[6] = LAYOUT.upper[6] + 0.5

    with FakeWorker([start, outside]) as liar:          # odd frames: outside the limits
        config = tracker_config(2)
        remote = workers_at([worker.control, liar.endpoint], deadline_ms=1500.0)
        with make_tracker(take, config, remote=remote) as tracker:
            result = track_take(take, config, frames=4, tracker=tracker)
        summary = tracker.remote.summary()
    assert "session" in liar.received, (liar.received, tracker.remote.unusable())
    assert all(f.best_worker == worker.control for f in tracker.remote.frames)
    assert summary["fitness_mismatches"] == 2 and summary["answers_outside_limits"] == 2, summary
    assert np.all(result.fitness > 1e-3)


# ---------------------------------------------------------------- secret keys
def test_secret_keys_are_created_private_and_open_ones_are_refused(tmp_path):
    old = os.umask(0)                     # even with no umask, the secret is never open to others
    try:
        public, secret = make_keys(tmp_path, "node")
    finally:
        os.umask(old)
    assert stat.S_IMODE(secret.stat().st_mode) == 0o600
    assert stat.S_IMODE(public.stat().st_mode) == 0o644
    assert NodeKeys.load(secret).secret
    os.chmod(secret, 0o644)
    with pytest.raises(KeyFileError, match=rf"{secret}: the secret key is open to other users \(mode 0644\)"):
        NodeKeys.load(secret)


def test_make_keys_never_widens_a_secret_file(tmp_path, monkeypatch):
    """The secret is written into a file created with mode 0600, not chmod-ed afterwards."""
    modes = []
    real_open = os.open

    def spy(path, flags, mode=0o777, *a, **kw):
        if str(path).endswith(".tmp") and "key_secret" in str(path):
            modes.append(mode)
        return real_open(path, flags, mode, *a, **kw)

    monkeypatch.setattr(os, "open", spy)
    monkeypatch.setattr(os, "chmod", lambda *a, **kw: pytest.fail("chmod after writing"))
    make_keys(tmp_path, "node")
    assert modes == [0o600]
