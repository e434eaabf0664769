"""Workers on several "hosts": network namespaces joined by a bridge, one link slowed down.

Each worker runs in its own network namespace (``ip netns``) with a veth pair to a bridge
in the test's namespace, where the coordinator runs; the workers reach each other's
bests over the bridge. The kernel here has no ``tc netem``, so latency comes from a
delaying TCP proxy thread between the coordinator and one worker (every chunk is
forwarded ``DELAY_S`` after it arrived, both ways). Skipped, with the reason, where
namespaces cannot be made (not root, no ``ip``, no kernel support).
"""
import os
import queue
import random
import shutil
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from swarmcap import TrackerConfig, load_take
from swarmcap.net import ClusterConfig, on_workers
from swarmcap.net.local import start_worker, stop_worker
from swarmcap.net.security import ClientKeys, make_keys
from swarmcap.runs.whole_take import make_tracker, track_take

DELAY_S = 0.02
HOSTS = 3


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


def _namespaces_unavailable() -> str | None:
    if shutil.which("ip") is None:
        return "the `ip` command is not installed"
    if os.geteuid() != 0:
        return "making network namespaces needs root"
    name = f"scprobe{os.getpid()}"
    try:
        _ip("netns", "add", name)
    except (subprocess.CalledProcessError, OSError) as exc:
        return f"`ip netns add` failed: {getattr(exc, 'stderr', b'').decode(errors='replace').strip() or exc}"
    _ip("netns", "del", name)
    return None


@pytest.fixture(scope="module")
def namespaces():
    """Skips the module's tests, with the reason, where namespaces cannot be made (checked
    when a test runs, not while pytest collects)."""
    reason = _namespaces_unavailable()
    if reason is not None:
        pytest.skip(f"no network namespaces: {reason}")


class DelayProxy:
    """A TCP proxy on ``listen`` forwarding to ``target``; each chunk leaves ``delay`` s after it came."""

    def __init__(self, listen_host: str, target: tuple[str, int], delay: float):
        self.target, self.delay = target, delay
        self.server = socket.create_server((listen_host, 0))
        self.port = self.server.getsockname()[1]
        self._stop = threading.Event()
        self._sockets: list[socket.socket] = []
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                client, _ = self.server.accept()
            except OSError:
                return
            upstream = socket.create_connection(self.target, timeout=5)
            upstream.settimeout(None)
            self._sockets += [client, upstream]
            for a, b in ((client, upstream), (upstream, client)):
                q: queue.Queue = queue.Queue()
                threading.Thread(target=self._read, args=(a, q), daemon=True).start()
                threading.Thread(target=self._write, args=(b, q), daemon=True).start()

    def _read(self, src: socket.socket, q: queue.Queue) -> None:
        while True:
            try:
                data = src.recv(65536)
            except OSError:
                data = b""
            q.put((time.monotonic() + self.delay, data))
            if not data:
                return

    def _write(self, dst: socket.socket, q: queue.Queue) -> None:
        while True:
            due, data = q.get()
            wait = due - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            if not data:
                try:
                    dst.shutdown(socket.SHUT_WR)
                except OSError:
                    pass
                return
            try:
                dst.sendall(data)
            except OSError:
                return

    def close(self) -> None:
        self._stop.set()
        self.server.close()
        for s in self._sockets:
            try:
                s.close()
            except OSError:
                pass


@pytest.fixture
def hosts(namespaces):
    """``HOSTS`` namespaces on a bridge; yields (bridge address, [(namespace, address)])."""
    tag = f"{os.getpid() % 100000}{random.randrange(100):02d}"[-6:]
    net = f"10.{random.randrange(100, 250)}.{random.randrange(1, 250)}"
    bridge = f"scb{tag}"
    made_ns, made_links = [], []
    try:
        _ip("link", "add", bridge, "type", "bridge")
        made_links.append(bridge)
        _ip("addr", "add", f"{net}.1/24", "dev", bridge)
        _ip("link", "set", bridge, "up")
        out = []
        for i in range(HOSTS):
            ns, veth, peer = f"sc{tag}h{i}", f"scv{tag}{i}", f"scp{tag}{i}"
            _ip("netns", "add", ns)
            made_ns.append(ns)
            _ip("link", "add", veth, "type", "veth", "peer", "name", peer)
            made_links.append(veth)
            _ip("link", "set", peer, "netns", ns)
            _ip("link", "set", veth, "master", bridge)
            _ip("link", "set", veth, "up")
            _ip("netns", "exec", ns, "ip", "addr", "add", f"{net}.{i + 2}/24", "dev", peer)
            _ip("netns", "exec", ns, "ip", "link", "set", peer, "up")
            _ip("netns", "exec", ns, "ip", "link", "set", "lo", "up")
            out.append((ns, f"{net}.{i + 2}"))
        yield f"{net}.1", out
    finally:
        for ns in made_ns:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)
        for link in made_links:
            subprocess.run(["ip", "link", "del", link], capture_output=True, timeout=10)


def test_workers_on_three_hosts_with_keys_and_a_slow_link(hosts, lab_walk_dir, tmp_path):
    bridge_ip, nodes = hosts
    keys, allowed = tmp_path / "keys", tmp_path / "allowed"
    allowed.mkdir()
    for name in ("worker", "coordinator"):
        make_keys(keys, name)
        (allowed / f"{name}.key").write_text((keys / f"{name}.key").read_text())
    args = ["--key", str(keys / "worker.key_secret"), "--allow", str(allowed)]
    workers = []
    proxy = None
    try:
        for ns, address in nodes:
            workers.append(start_worker(threads=1, bind=f"tcp://{address}:5601", args=args,
                                        command=["ip", "netns", "exec", ns, sys.executable, "-m",
                                                 "swarmcap.net.worker"]))
        # the coordinator reaches the last host through the delaying proxy
        proxy = DelayProxy(bridge_ip, (nodes[-1][1], 5601), DELAY_S)
        endpoints = [f"tcp://{a}:5601" for _, a in nodes[:-1]] + [f"tcp://{bridge_ip}:{proxy.port}"]
        take = load_take(lab_walk_dir)
        config = TrackerConfig(algorithm="rapso", particles=90, iterations=6, scale=1.0, swarms=3, seed=1)
        cluster = ClusterConfig(heartbeat_s=0.2, timeout_s=3.0, deadline_ms=4000.0)
        client = ClientKeys.load(keys / "coordinator.key_secret", keys / "worker.key")
        with make_tracker(take, config, remote=on_workers(endpoints, keys=client, cluster=cluster)) as tracker:
            result = track_take(take, config, frames=4, tracker=tracker)
            reports = tracker.remote.frames
        summary = tracker.remote.summary()
        assert len(result.frames) == 4 and np.all(np.isfinite(result.errors))
        for r in reports:
            assert set(r.answered) == set(endpoints)
            assert r.wait_ms >= 2 * DELAY_S * 1e3       # the frame and the answer each crossed the slow link
        for endpoint, info in summary["per_worker"].items():
            assert info["worker"]["exchange"]["received"] > 0, (endpoint, info)   # bests over the bridge
    finally:
        if proxy is not None:
            proxy.close()
        codes = [stop_worker(w) for w in workers]
    assert codes == [0] * HOSTS, [w.stderr()[-1500:] for w in workers]


def test_collecting_this_module_makes_no_namespace(tmp_path):
    """pytest collecting the module runs no ``ip`` command: namespaces are made by fixtures."""
    calls = tmp_path / "calls"
    spy = tmp_path / "ip"
    spy.write_text(f'#!/bin/sh\necho "$@" >> {calls}\nexit 1\n')
    spy.chmod(0o755)
    env = {**os.environ, "PATH": f"{tmp_path}{os.pathsep}{os.environ.get('PATH', '')}"}
    proc = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider", __file__],
                          env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert not calls.exists(), calls.read_text()
