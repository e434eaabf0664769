"""swarmcap live: grouping by time, tracking without a missing view, OSC/VMC out, capture
from files and streams, and whole sessions on a lab take served as four live MJPEG
streams on loopback (poses out, a stalled camera survived, a slow tracker dropping
frames instead of lagging)."""
from __future__ import annotations

import json
import socket
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from swarmcap.live.grouping import Grouper

T = 0.04  # 25 fps


# ---------------------------------------------------------------- grouping, on a simulated clock

class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


class FakeCapture:
    """A camera whose frames arrive at given times on ``clock`` (no threads)."""

    def __init__(self, clock: Clock, times):
        self.clock, self.times = clock, sorted(times)

    def _seen(self) -> int:
        return int(np.searchsorted(self.times, self.clock.now, side="right"))

    @property
    def received(self) -> int:
        return self._seen()

    def latest(self):
        from swarmcap.live.capture import Frame

        n = self._seen()
        return None if n == 0 else Frame(image=None, time=self.times[n - 1], seq=n)

    def wait_newer(self, seq: int, deadline: float):
        if self._seen() > seq:
            return self.latest()
        if seq < len(self.times) and self.times[seq] <= deadline:
            self.clock.now = max(self.clock.now, self.times[seq])
            return self.latest()
        self.clock.now = max(self.clock.now, deadline)
        return None


def _cameras(clock, phases, seconds=2.0, gaps=()):
    """Free-running cameras with the given phases (in periods); ``gaps``: (camera, t0, t1)."""
    caps = []
    for k, ph in enumerate(phases):
        times = [(i + ph) * T for i in range(int(seconds / T))]
        for cam, a, b in gaps:
            if cam == k:
                times = [t for t in times if not a <= t < b]
        caps.append(FakeCapture(clock, times))
    return caps


def test_groups_hold_frames_within_half_a_period_of_their_time_and_never_reuse_one():
    clock = Clock()
    caps = _cameras(clock, (0.0, 0.3, 0.6, 0.9))
    g = Grouper(caps, T, stall_s=0.5, clock=clock)
    seen = set()
    groups = [g.next() for _ in range(30)]
    for grp in groups:
        assert len(grp.present) == 4, grp
        for k, f in enumerate(grp.frames):
            assert abs(f.time - grp.time) <= T / 2 + 1e-9
            assert (k, f.seq) not in seen
            seen.add((k, f.seq))
        assert grp.spread_ms <= T * 1e3 + 1e-6
    # a fast consumer takes every frame of every camera: none dropped
    assert max(g.dropped()) <= 1


def test_a_stalled_camera_is_reported_left_out_and_taken_back():
    clock = Clock()
    caps = _cameras(clock, (0.0, 0.1, 0.2, 0.3), seconds=3.0, gaps=[(2, 0.8, 1.9)])
    g = Grouper(caps, T, stall_s=0.3, clock=clock)
    groups = [g.next() for _ in range(65)]
    kinds = [(e.camera, e.kind) for e in g.drain_events()]
    assert kinds == [(2, "stalled"), (2, "back")]
    during = [grp for grp in groups if 1.2 < grp.time < 1.8]
    assert during and all(grp.missing == [2] and len(grp.present) == 3 for grp in during)
    # not waited on while stalled: groups keep coming a period apart
    assert np.median(np.diff([grp.time for grp in during])) == pytest.approx(T, abs=1e-6)
    assert groups[-1].missing == []


def test_a_slow_consumer_gets_the_newest_frames_and_the_rest_are_dropped():
    clock = Clock()
    caps = _cameras(clock, (0.0, 0.2, 0.4, 0.6), seconds=8.0)
    g = Grouper(caps, T, stall_s=0.5, clock=clock)
    ages = []
    for _ in range(30):
        grp = g.next()
        clock.now += 3.5 * T                     # a tracker three and a half times too slow
        ages.append(clock.now - grp.oldest)
    # latency stays bounded (no queue building up): the same at the end as at the start
    assert max(ages) < 3.5 * T + 1.5 * T
    assert np.mean(ages[-5:]) == pytest.approx(np.mean(ages[5:10]), abs=T)
    received = sum(c.received for c in caps)
    assert sum(g.dropped()) > 0.6 * received


# ---------------------------------------------------------------- a view left out

def test_a_left_out_view_leaves_the_fitness_a_monotone_function_of_the_others(take):
    """f with view k blanked = 1 - ((V-1)/V)^2 (1 - f over the other views): the swarm
    ranks poses as it would with those views alone."""
    from swarmcap.fitness.host import Fitness
    from swarmcap.live.missing_views import without_views
    from swarmcap.runs.whole_take import take_body
    from swarmcap.vision.observation import Observation, pack_bits
    from swarmcap.vision.preprocess import Preprocessor
    from swarmcap.world.cameras import CameraGroup
    from swarmcap.world.ik import inverse_kinematics
    from swarmcap.world.pose import LAYOUT

    body = take_body(take)
    pre = Preprocessor(take.cameras, scale=0.5, backgrounds=take.backgrounds())
    obs = pre.observe(take.images(3))
    pose = inverse_kinematics(take.ground_truth.as_model_joints()[3], body)
    rng = np.random.default_rng(0)
    poses = LAYOUT.clip(pose + rng.normal(0, 1, (40, LAYOUT.size)) * np.r_[[60.0] * 3, [0.15] * (LAYOUT.size - 3)])
    blanked = without_views(obs, [1])
    assert obs.silhouette_area[1] > 0, "without_views must not change its input"
    four = Fitness(take.cameras, body).evaluate(blanked, poses)
    keep = [0, 2, 3]
    sub = CameraGroup([take.cameras[k] for k in keep])
    sil = obs.silhouette[keep]
    three_obs = Observation(silhouette=sil, silhouette_bits=pack_bits(sil), silhouette_area=obs.silhouette_area[keep],
                            edge_distance=obs.edge_distance[keep], cameras=CameraGroup([obs.cameras[k] for k in keep]),
                            scale=obs.scale)
    three = Fitness(sub, body).evaluate(three_obs, poses)
    np.testing.assert_allclose(1 - four, (3 / 4) ** 2 * (1 - three), rtol=1e-4, atol=1e-6)
    # the f(x) reported for such a frame is the one over the three views present
    from swarmcap.live.missing_views import over_present_views
    from swarmcap.track.tracker import FrameEstimate

    est = FrameEstimate(3, poses[0], np.zeros((15, 3)), float(four[0]), 1.0, 1.0, 40,
                        overlap=np.full(4, 0.8), coverage=np.full(4, 0.7))
    back = over_present_views(est, [1], 4, 1.0, 1.0)
    assert back.fitness == pytest.approx(float(three[0]), abs=1e-4) and est.fitness == float(four[0])
    assert np.isnan(back.overlap[1]) and np.isnan(back.coverage[1]) and back.agreement is None
    assert np.all(back.overlap[[0, 2, 3]] == 0.8) and not np.isnan(est.overlap).any()
    assert over_present_views(est, [], 4, 1.0, 1.0) is est
    pre.close()


# ---------------------------------------------------------------- OSC and VMC

def test_osc_bundles_carry_every_joint_in_metres():
    from pythonosc.osc_bundle import OscBundle

    from swarmcap.live.osc import joints_bundle
    from swarmcap.world.pose import JOINT_NAMES

    joints = np.arange(45, dtype=float).reshape(15, 3) * 100.0
    b = OscBundle(joints_bundle(7, 1.5, 33.0, 0.2, 3, joints))
    msgs = [b.content(i) for i in range(b.num_contents)]
    assert msgs[0].address == "/swarmcap/frame" and msgs[0].params[0] == 7 and msgs[0].params[4] == 3
    named = {m.params[0]: m.params[1:] for m in msgs if m.address == "/swarmcap/joint"}
    assert list(named) == list(JOINT_NAMES)
    np.testing.assert_allclose(named[JOINT_NAMES[4]], joints[4] / 1000.0, rtol=1e-6)
    np.testing.assert_allclose(msgs[-1].params, joints.ravel() / 1000.0, rtol=1e-6)


def test_vmc_rotations_follow_the_model_in_unity_axes():
    from pythonosc.osc_bundle import OscBundle
    from scipy.spatial.transform import Rotation

    from swarmcap.live.vmc import TO_UNITY, bone_transforms, vmc_bundle
    from swarmcap.world.body import default_body
    from swarmcap.world.kinematics import forward_kinematics
    from swarmcap.world.pose import LAYOUT, JOINT_INDEX

    body = default_body()
    pose = LAYOUT.rest.copy()
    pose[:3] = (500.0, -200.0, 950.0)
    pose[3] = 0.7                                  # yaw
    bones = bone_transforms(pose, body)
    p, q = bones["Hips"]
    np.testing.assert_allclose(p, [0.5, 0.95, -0.2], atol=1e-9)     # Unity: y up, z the calibration's y
    # a T-pose rotation: each bone's Unity-rest direction turned by the chain of local
    # rotations lands on the model's segment (here the left forearm, T-pose along -x)
    chain = ["Hips", "Spine", "LeftUpperArm", "LeftLowerArm"]
    R = np.eye(3)
    for name in chain:
        R = R @ Rotation.from_quat(bones[name][1]).as_matrix()
    kin = forward_kinematics(pose, body)
    seg = kin.joints[0, JOINT_INDEX["wrist_l"]] - kin.joints[0, JOINT_INDEX["elbow_l"]]
    np.testing.assert_allclose(R @ np.array([-1.0, 0, 0]), TO_UNITY @ seg / np.linalg.norm(seg), atol=1e-6)
    b = OscBundle(vmc_bundle(2.0, pose, body))
    addresses = [b.content(i).address for i in range(b.num_contents)]
    assert addresses[:3] == ["/VMC/Ext/OK", "/VMC/Ext/T", "/VMC/Ext/Root/Pos"]
    assert addresses.count("/VMC/Ext/Bone/Pos") >= 11


# ---------------------------------------------------------------- capture

def test_a_file_is_played_at_its_own_frame_rate_and_ends(tmp_path):
    from swarmcap.live.capture import ENDED, CameraCapture

    path = tmp_path / "cam.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (64, 48))
    for i in range(20):
        w.write(np.full((48, 64, 3), i * 10, np.uint8))
    w.release()
    cap = CameraCapture("cam1", str(path), (128, 96), (32, 24)).start()
    t0 = time.monotonic()
    while cap.state != ENDED and time.monotonic() - t0 < 5:
        time.sleep(0.01)
    took = time.monotonic() - t0
    cap.stop()
    assert cap.received == 20
    assert cap.latest().image.shape == (24, 32, 3)
    assert 0.6 < took < 2.0, f"20 frames at 25 fps took {took:.2f} s"


def test_a_source_of_another_shape_is_refused_naming_both_sizes(tmp_path):
    from swarmcap.live.capture import ENDED, CameraCapture

    path = tmp_path / "cam.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (64, 64))
    for _ in range(3):
        w.write(np.zeros((64, 64, 3), np.uint8))
    w.release()
    cap = CameraCapture("cam1", str(path), (128, 96), (32, 24)).start()
    t0 = time.monotonic()
    while cap.state != ENDED and time.monotonic() - t0 < 5:
        time.sleep(0.01)
    cap.stop()
    assert cap.received == 0 and "64x64" in cap.error and "128x96" in cap.error


# ---------------------------------------------------------------- whole sessions on live streams

LIVE_TOML = """
[tracker]
particles = 60
iterations = 8
scale = 0.5
[init]
headings = 8
hypotheses = 2
rounds = 1
particles = 100
iterations = 10
resolve_frames = 2
voxel = 100.0
[background]
samples = 12
hull_passes = 0
model_passes = 0
[recovery]
swaps = []
[live]
plate_seconds = 1.0
stall_s = 0.3
view_fps = 4.0
"""


@pytest.fixture(scope="module")
def live_take(tmp_path_factory):
    """25 frames (1 s) of the CMU walk, 240x135, with its empty-scene plates."""
    from swarmcap import load_take
    from swarmcap.lab import make_take
    from swarmcap.mocap import bundled

    out = tmp_path_factory.mktemp("live") / "walk"
    make_take(bundled("cmu_02_01/02_01.amc"), out, frames=25, path="straight", scale=0.125, seed=3, progress=False)
    return load_take(out)


def _session(live_take, tmp_path, **kw):
    from swarmcap.app.live_cmd import load_settings

    (tmp_path / "live.toml").write_text(LIVE_TOML)
    config, live = load_settings(tmp_path / "live.toml")
    from dataclasses import replace

    config = config.with_(evidence=replace(config.evidence, kind="background"))
    return config, live


class UdpInbox:
    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.datagrams = []
        self._halt = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._halt:
            try:
                self.datagrams.append(self.sock.recv(65536))
            except socket.timeout:
                pass

    def close(self):
        self._halt = True
        self._thread.join()
        self.sock.close()


class PageClient:
    """A WebSocket client of the live page, collecting its messages."""

    def __init__(self, url):
        self.url, self.texts, self.binary = url, [], 0
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._halt = False
        self._thread.start()

    def _run(self):
        from websockets.exceptions import ConnectionClosed
        from websockets.sync.client import connect

        for _ in range(100):
            try:
                with connect(self.url, open_timeout=2) as ws:
                    while not self._halt:
                        try:
                            m = ws.recv(timeout=0.2)
                        except TimeoutError:
                            continue
                        except ConnectionClosed:
                            return
                        if isinstance(m, str):
                            self.texts.append(json.loads(m))
                        else:
                            self.binary += 1
                    return
            except OSError:
                time.sleep(0.1)

    def close(self):
        self._halt = True
        self._thread.join(3)


@pytest.fixture(scope="module")
def live_run(live_take, tmp_path_factory):
    """One live session of 4.5 s over four MJPEG streams of the lab walk: camera 2 hangs for
    1.2 s after a second of tracking, the plates are re-learnt after 80 frames; poses go to
    OSC, VMC and the page's WebSocket (a script client on loopback). What every test below
    reads of it."""
    from swarmcap.lab.mjpeg_server import MjpegServer
    from swarmcap.live.session import LiveSession
    from swarmcap.runs.whole_take import take_body

    tmp_path = tmp_path_factory.mktemp("live_run")
    config, live = _session(live_take, tmp_path)
    server = MjpegServer.from_take(live_take, lead_in_s=1.0).start()
    osc, vmc = UdpInbox(), UdpInbox()
    live = live.with_(osc=f"127.0.0.1:{osc.port}", vmc=f"127.0.0.1:{vmc.port}", http_port=0)
    got, stalled, client = [], {}, {}

    def on_estimate(est, info):
        got.append((est, info))
        if len(got) == 25:                        # one second in: camera 2 hangs for 1.2 s
            server.stall("cam2", 1.2)
            stalled["at"] = len(got)
        if len(got) == 80:                        # then the plates re-learnt, as the key or signal asks
            stalled["plates"] = [p.copy() for p in session.plates]
            session.relearn()
            stalled["relearn"] = len(got)

    session = LiveSession(live_take.cameras, server.urls, config, live, tmp_path / "run", on_estimate=on_estimate,
                          body=take_body(live_take))

    def connect_page():
        while session.server is None:
            time.sleep(0.02)
        client["c"] = PageClient(f"ws://127.0.0.1:{session.server.port}/ws")

    threading.Thread(target=connect_page, daemon=True).start()
    try:
        figures = session.run(duration_s=4.5)
    finally:
        server.close()
        osc.close()
        vmc.close()
        if "c" in client:
            client["c"].close()
    return {"figures": figures, "got": got, "stalled": stalled, "osc": osc, "vmc": vmc, "page": client.get("c"),
            "plates": session.plates, "out": tmp_path / "run",
            "messages": [e["message"] for e in figures["events"]]}


def test_live_poses_come_out_at_the_cameras_rate_and_fit_the_person(live_run):
    figures, got, stalled = live_run["figures"], live_run["got"], live_run["stalled"]
    assert figures["frames_tracked"] >= 60, figures
    assert figures["fps_held"] > 15
    # (until the re-learning: its plates come from a second of the person walking)
    fits = np.array([e.fitness for e, _ in got[:stalled["relearn"]]])
    assert np.median(fits) < 0.5, np.median(fits)
    # MJPEG declares no frame rate: it was measured over the plates' second
    assert any(m.startswith("the streams declare no frame rate: 25 fps measured") for m in live_run["messages"])


def test_a_stalled_camera_is_reported_tracked_without_and_taken_back(live_run):
    got, stalled, messages = live_run["got"], live_run["stalled"], live_run["messages"]
    assert any("cam2 stalled" in m for m in messages) and any("cam2 is back" in m for m in messages), messages
    without = [info for _, info in got[stalled["at"]:] if info["missing"] == ["cam2"]]
    assert len(without) >= 15, "tracking went on with three views"
    # and its f(x) there is over the views present: as good a fit as with four
    fits_without = [e.fitness for e, info in got[stalled["at"]:stalled["relearn"]] if info["missing"] == ["cam2"]]
    assert np.median(fits_without) < 0.4, fits_without
    # (taken back: cam2 is in the groups after the re-learning; right after one, frames
    # that came late leave a camera out of some groups on a busy two-core machine)
    after = [info["missing"] for _, info in got[stalled["relearn"]:]]
    assert sum("cam2" not in m for m in after) >= 0.7 * len(after), after
    assert sum(m == [] for m in after) >= 0.5 * len(after), after


def test_relearning_learns_plates_from_new_frames_and_tracking_goes_on(live_run):
    figures, got, stalled = live_run["figures"], live_run["got"], live_run["stalled"]
    assert figures["relearned"] == 1 and len(got) - stalled["relearn"] >= 10
    assert any(m.startswith("learning the plates") for m in live_run["messages"][2:])
    assert any("plates and start learned in" in m for m in live_run["messages"])
    # from the new frames (the person walking through them), not the first plates again
    assert any(np.abs(a.astype(int) - b).mean() > 1.0 for a, b in zip(stalled["plates"], live_run["plates"]))


def test_live_poses_reach_osc_vmc_and_the_page(live_run):
    from pythonosc.osc_bundle import OscBundle

    got, osc, vmc = live_run["got"], live_run["osc"], live_run["vmc"]
    assert len(osc.datagrams) >= 0.9 * len(got) and len(vmc.datagrams) >= 0.9 * len(got)
    assert OscBundle(osc.datagrams[-1]).content(0).address == "/swarmcap/frame"
    texts = live_run["page"].texts
    assert texts[0]["type"] == "hello" and len(texts[0]["cameras"]) == 4
    frames = [m for m in texts if m["type"] == "frame"]
    assert len(frames) >= 0.8 * len(got) and len(frames[-1]["joints"]) == 15
    assert live_run["page"].binary >= 4


def test_a_live_run_folder_is_what_export_and_report_read(live_run):
    from swarmcap import load_take
    from swarmcap.export.run import load_run

    figures, out = live_run["figures"], live_run["out"]
    run = load_run(out)
    assert len(run.frames) == figures["frames_tracked"] and run.poses is not None
    summary = json.loads((out / "summary.json").read_text())
    assert summary["live"]["frames_dropped"] == figures["frames_dropped"] and summary["complete"]
    # the page's counters: the test's client (a script on loopback, no Origin) was let in
    frames = [m for m in live_run["page"].texts if m["type"] == "frame"]
    page = summary["live"]["page"]
    assert page["sent"] >= len(frames) and page["requests_refused"] == {} and page["token"] is False
    again = load_take(out / "take")
    assert again.frame_count == figures["frames_tracked"] and again.backgrounds() is not None
    rows = (out / "live.csv").read_text().splitlines()
    assert len(rows) == figures["frames_tracked"] + 1


def test_a_slow_tracker_drops_frames_instead_of_lagging(live_take, tmp_path):
    from swarmcap.lab.mjpeg_server import MjpegServer
    from swarmcap.live.session import LiveSession

    config, live = _session(live_take, tmp_path)
    server = MjpegServer.from_take(live_take, lead_in_s=1.0).start()
    live = live.with_(http_port=-1)
    latencies = []

    def slow(est, info):
        latencies.append(info["latency_ms"])
        time.sleep(0.1)                            # 100 ms more per frame: 4 frames' time at 25 fps

    session = LiveSession(live_take.cameras, server.urls, config, live, None, on_estimate=slow)
    try:
        figures = session.run(duration_s=3.0)
    finally:
        server.close()
    assert figures["frames_tracked"] < 0.5 * 25 * 3.0
    assert figures["dropped_pct"] > 50, figures
    # latency bounded: the frames tracked are the newest, at the end as at the start
    late = np.median(latencies[-5:])
    assert late < 200, latencies
    assert late < np.median(latencies[2:7]) + 60, latencies


# ---------------------------------------------------------------- the command line

def test_live_refuses_a_wrong_number_of_cameras_naming_them(take_dir, tmp_path, capsys):
    from swarmcap.app.cli import main

    rc = main(["live", "--calibration", str(take_dir / "calibration.toml"), "--cameras", "a.mp4,b.mp4",
               "--out", str(tmp_path / "run")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "2 sources" in err and "cam1, cam2, cam3, cam4" in err


def test_live_settings_reject_an_unknown_key_naming_the_file(tmp_path):
    from swarmcap.app.live_cmd import load_settings

    (tmp_path / "bad.toml").write_text("[live]\nplate_secs = 2\n")
    with pytest.raises(ValueError, match=r"bad.toml.*plate_secs"):
        load_settings(tmp_path / "bad.toml")
    (tmp_path / "ok.toml").write_text("[live]\nplate_seconds = 2\nvmc = \"127.0.0.1:39539\"\n[tracker]\nparticles = 50\n")
    config, live = load_settings(tmp_path / "ok.toml")
    assert live.plate_seconds == 2 and live.vmc == "127.0.0.1:39539" and config.particles == 50


# ---------------------------------------------------------------- the page, in a real headless browser

CHROMIUM = Path("/usr/bin/chromium")


class Browser:
    """Headless Chromium driven over the DevTools protocol (a WebSocket)."""

    def __init__(self, profile: Path):
        import re
        import subprocess

        self.proc = subprocess.Popen(
            [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
             "--disable-component-update", "--disable-sync", "--no-first-run", f"--user-data-dir={profile}",
             "--remote-debugging-port=0", "about:blank"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        self.port = None
        t0 = time.monotonic()
        while self.port is None and time.monotonic() - t0 < 30:
            line = self.proc.stderr.readline()
            m = re.search(r"DevTools listening on ws://127\.0\.0\.1:(\d+)/", line)
            if m:
                self.port = int(m.group(1))
        assert self.port, "chromium did not start its DevTools endpoint"
        self._id = 0

    def open(self, url: str):
        import urllib.request

        from websockets.sync.client import connect

        req = urllib.request.Request(f"http://127.0.0.1:{self.port}/json/new?{url}", method="PUT")
        target = json.loads(urllib.request.urlopen(req, timeout=10).read())
        self._connection = connect(target["webSocketDebuggerUrl"], max_size=None)
        self.ws = self._connection.__enter__()

    def eval(self, expression: str):
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": "Runtime.evaluate",
                                 "params": {"expression": expression, "returnByValue": True}}))
        while True:
            msg = json.loads(self.ws.recv(timeout=10))
            if msg.get("id") == self._id:
                return msg["result"]["result"].get("value")

    def close(self):
        if hasattr(self, "_connection"):
            self._connection.__exit__(None, None, None)
        self.proc.terminate()
        self.proc.wait(10)


class ForeignSite:
    """Another web site (another port of 127.0.0.1 is another origin) whose page tries to read
    the live socket at ``target`` and to send it ``relearn``; ``window.R`` tells what it got."""

    PAGE = """<!DOCTYPE html><title>elsewhere</title><script>
      window.R = {opened: false, messages: 0, closed: false};
      const s = new WebSocket("TARGET");
      s.onopen = () => { R.opened = true; s.send(JSON.stringify({command: "relearn"})); };
      s.onmessage = () => { R.messages += 1; };
      s.onclose = () => { R.closed = true; };
    </script>"""

    def __init__(self, target: str):
        import http.server

        body = self.PAGE.replace("TARGET", target).encode()

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self):
                self.send_response(200)
                self.send_header("Content-Type", "text/html")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, *args):
                pass

        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()


def _feed(server, halt):
    """Frames and pictures to ``server`` until ``halt`` is set, as a session sends them."""
    from swarmcap.world.body import default_body
    from swarmcap.world.kinematics import forward_kinematics
    from swarmcap.world.pose import LAYOUT

    ok, jpeg = cv2.imencode(".jpg", np.full((90, 160, 3), 120, np.uint8))
    k = 0
    while not halt.is_set():
        pose = LAYOUT.rest.copy()
        pose[0] = 10.0 * k
        joints = forward_kinematics(pose, default_body()).joints[0]
        server.send_json({"type": "frame", "frame": k, "t": k / 25, "joints": joints.round(1).tolist(),
                          "fitness": 0.25, "views": ["cam1", "cam2", "cam3"], "missing": ["cam4"],
                          "stats": {"ms_per_frame": 31.5, "latency_ms": 42.25, "latency_p95_ms": 61.0,
                                    "fps_held": 24.75, "dropped": 3, "dropped_pct": 1.5}})
        if k % 5 == 0:
            server.send_binary(jpeg.tobytes())
        k += 1
        halt.wait(0.04)


def _page_server(host: str, commands: list):
    from importlib import resources

    from swarmcap.live.view import EDGES
    from swarmcap.live.websocket import LiveServer
    from swarmcap.world.pose import JOINT_NAMES

    page = resources.files("swarmcap").joinpath("data/live_page.html").read_bytes()
    return LiveServer(host, 0, page, {"joints": list(JOINT_NAMES), "edges": [list(e) for e in EDGES],
                                      "cameras": [{"name": "cam1", "position": [3000, 3000, 2500]}],
                                      "centre": [0, 0, 900]}, on_command=commands.append).start()


def _wait(condition, seconds: float) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds and not condition():
        time.sleep(0.1)


NEEDS_CHROMIUM = pytest.mark.skipif(not CHROMIUM.exists(), reason="needs Debian's chromium at /usr/bin/chromium "
                                    "(apt-get install chromium) for the headless-browser check")


@NEEDS_CHROMIUM
def test_the_page_connects_draws_the_model_and_shows_the_figures(tmp_path):
    commands = []
    server = _page_server("127.0.0.1", commands)
    halt = threading.Event()
    threading.Thread(target=_feed, args=(server, halt), daemon=True).start()
    browser = Browser(tmp_path / "profile")
    foreign = ForeignSite(f"ws://127.0.0.1:{server.port}/ws")
    try:
        browser.open(server.url)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 20 and int(browser.eval("document.body.dataset.drawn || 0") or 0) < 10:
            time.sleep(0.2)
        assert browser.eval("document.body.dataset.connected") == "1"
        assert int(browser.eval("document.body.dataset.drawn")) >= 10, "the page drew no frames"
        shown = browser.eval("['ms','latency','latency95','fps','dropped','droppedpct','views']"
                             ".map(id => document.getElementById(id).textContent)")
        assert shown == ["31.5", "42.3", "61.0", "24.8", "3", "1.5", "cam1 cam2 cam3"], shown
        # the skeleton is on the canvas in its colour (#ffb347), and the view's picture arrived
        orange = browser.eval("""(() => { const c = document.getElementById('scene');
            const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data; let n = 0;
            for (let i = 0; i < d.length; i += 4) if (d[i] > 200 && d[i+1] > 140 && d[i+1] < 220 && d[i+2] < 120) n++;
            return n; })()""")
        assert orange > 100, f"{orange} skeleton pixels"
        assert browser.eval("document.getElementById('view').naturalWidth") == 160
        browser.eval("document.getElementById('relearn').click()")
        t0 = time.monotonic()
        while not commands and time.monotonic() - t0 < 5:
            time.sleep(0.05)
        assert commands == ["relearn"]
        assert server.stats()["requests_refused"] == {}
        # another site's page in the same browser reads nothing and re-learns nothing
        browser.open(foreign.url)
        _wait(lambda: browser.eval("window.R && window.R.closed"), 10)
        got = browser.eval("window.R")
        assert got == {"opened": False, "messages": 0, "closed": True}, got
        assert server.stats()["origins_refused"] == {foreign.url.rstrip("/"): 1}
        time.sleep(0.3)
        assert commands == ["relearn"]
    finally:
        halt.set()
        foreign.close()
        browser.close()
        server.close()


@NEEDS_CHROMIUM
def test_off_loopback_the_page_works_from_its_url_with_the_token_only(tmp_path):
    commands = []
    server = _page_server("0.0.0.0", commands)
    halt = threading.Event()
    threading.Thread(target=_feed, args=(server, halt), daemon=True).start()
    browser = Browser(tmp_path / "profile")
    try:
        assert server.token
        browser.open(f"http://127.0.0.1:{server.port}/")            # without the token
        _wait(lambda: "forbidden" in (browser.eval("document.body && document.body.innerText") or ""), 10)
        assert "forbidden" in browser.eval("document.body.innerText")
        browser.open(f"http://127.0.0.1:{server.port}/?token={server.token}")
        _wait(lambda: int(browser.eval("document.body.dataset.drawn || 0") or 0) >= 5, 20)
        assert browser.eval("document.body.dataset.connected") == "1"
        assert int(browser.eval("document.body.dataset.drawn")) >= 5, "the page drew no frames"
        browser.eval("document.getElementById('relearn').click()")
        _wait(lambda: bool(commands), 5)
        assert commands == ["relearn"]
        assert set(server.stats()["requests_refused"]) == {"token"}     # the page and its favicon, without it
    finally:
        halt.set()
        browser.close()
        server.close()


# ---------------------------------------------------------------- RTSP (H.264 over RTP), as IP cameras send

def _rtsp_request(port, text):
    with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
        s.sendall(text.encode())
        return s.recv(4096).decode("latin-1")


def test_rtsp_frames_arrive_at_the_take_rate_and_look_like_it(live_take):
    from swarmcap.live.capture import CameraCapture
    from swarmcap.lab.rtsp_server import RtspServer

    with pytest.raises(ValueError, match="even width and height.*240x135"):
        RtspServer.from_take(live_take, frames=5)
    server = RtspServer.from_take(live_take, scale=2 / 3).start()       # 160x90, same aspect
    try:
        url = server.urls[1]
        # what it refuses, and a peer that sends garbage, do not end it
        assert " 404 " in _rtsp_request(server.port, f"DESCRIBE rtsp://127.0.0.1:{server.port}/nobody RTSP/1.0\r\n"
                                                      "CSeq: 1\r\n\r\n")
        assert " 461 " in _rtsp_request(server.port, f"SETUP {url}/track1 RTSP/1.0\r\nCSeq: 2\r\n"
                                                      "Transport: RTP/AVP;unicast;client_port=5000-5001\r\n\r\n")
        with socket.create_connection(("127.0.0.1", server.port), timeout=5) as s:
            s.sendall(b"x" * 20000)
        cam = live_take.cameras[1]
        cap = CameraCapture(cam.name, url, cam.size, cam.size).start()
        t0 = time.monotonic()
        while cap.received < 60 and time.monotonic() - t0 < 15:
            time.sleep(0.01)
        n0, ta = cap.received, time.monotonic()
        time.sleep(1.0)
        rate = (cap.received - n0) / (time.monotonic() - ta)
        img = cap.latest().image
        cap.stop()
    finally:
        server.close()
    assert n0 >= 60, f"{n0} frames in 15 s"
    assert 20 < rate < 30, rate
    assert img.shape == (135, 240, 3)
    best = max(cv2.PSNR(img, live_take.images(i)[1]) for i in range(live_take.frame_count))
    assert best > 28, best


def test_a_live_start_with_the_person_in_view_masks_them_out_of_the_plates(live_take, tmp_path):
    """An empty scene gives its plates as they are; a window the person is in from the
    start gets a recording's model passes: the model masks them out of the plates."""
    from dataclasses import replace

    from swarmcap.live.start import PERSON_SEEN, learn_start
    from swarmcap.runs.whole_take import take_body

    config, _ = _session(live_take, tmp_path)
    config = config.with_(background=replace(config.background, samples=12, hull_passes=1, model_passes=1))
    size = (round(live_take.cameras[0].size[0] * config.scale), round(live_take.cameras[0].size[1] * config.scale))
    truth = [cv2.resize(b, size, interpolation=cv2.INTER_AREA) for b in live_take.backgrounds()]
    body = take_body(live_take)

    empty = learn_start(live_take.cameras, [truth] * 12, config, 25.0, tmp_path / "a", body=body)
    assert empty.report["person_in_window"] == 0.0
    assert [p["source"] for p in empty.report["background"]["passes"]] == ["median", "hull pass 1"]

    # the subject stands in view (the take's first frames over and over): the median keeps them
    window = [[cv2.resize(img, size, interpolation=cv2.INTER_AREA) for img in live_take.images(i % 12)]
              for i in range(24)]
    ls = learn_start(live_take.cameras, window, config, 25.0, tmp_path / "b", body=body)
    assert ls.report["person_in_window"] >= PERSON_SEEN
    assert [p["source"] for p in ls.report["background"]["passes"]] == ["median", "hull pass 1", "model pass 1"]
    assert ls.start.pose is None and ls.start.always is not None
    # the pixels the person never left count as foreground: within where they were, not elsewhere
    def off(img, t):
        return np.abs(img.astype(int) - t).max(axis=2) > 25

    kernel = np.ones((5, 5), np.uint8)
    for k, always in enumerate(ls.start.always):
        where = np.any([off(g[k], truth[k]) for g in window], axis=0)
        near = cv2.dilate(where.astype(np.uint8), kernel) > 0
        assert always.shape == where.shape and always[where].any()
        assert always[~near].mean() < 0.01, (k, always[~near].mean())


def test_four_rtsp_cameras_open_together(live_take):
    """Each open waits about 1.2 s for a key frame; OpenCV's FFmpeg back end opens one
    stream at a time (4.6 s for four), the PyAV reader opens them in parallel."""
    from swarmcap.live.capture import CameraCapture
    from swarmcap.lab.rtsp_server import RtspServer

    server = RtspServer.from_take(live_take, scale=2 / 3).start()
    caps = []
    try:
        t0 = time.monotonic()
        caps = [CameraCapture(c.name, url, c.size, c.size).start() for c, url in zip(live_take.cameras, server.urls)]
        first = [None] * len(caps)
        while None in first and time.monotonic() - t0 < 15:
            for k, cap in enumerate(caps):
                if first[k] is None and cap.received:
                    first[k] = time.monotonic() - t0
            time.sleep(0.01)
    finally:
        for cap in caps:
            cap.stop()
        server.close()
    assert None not in first, first
    assert max(first) < 3.0, f"the four streams delivered after {first} s"
    assert max(first) - min(first) < 1.0, first


def test_a_stream_that_cannot_be_opened_says_why_and_is_retried(tmp_path):
    from swarmcap.live.capture import LOST, CameraCapture

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cap = CameraCapture("cam1", f"rtsp://127.0.0.1:{port}/cam1", (160, 90), (160, 90), reconnect_s=0.1).start()
    try:
        t0 = time.monotonic()
        while cap.opens == 0 and cap.error == "" and time.monotonic() - t0 < 10:
            time.sleep(0.02)
        time.sleep(0.5)
        assert cap.state == LOST and cap.received == 0
        assert cap.error.startswith(f"camera cam1: cannot open rtsp://127.0.0.1:{port}/cam1: "), cap.error
        assert "refused" in cap.error.lower(), cap.error
        assert cap._thread.is_alive()        # a stream is retried until stopped
    finally:
        cap.stop()
    assert not cap._thread.is_alive()


def test_a_stream_that_declares_no_frame_rate_is_measured(live_take):
    """MJPEG over HTTP declares no rate (FFmpeg guesses 25 whatever comes): a 50 fps
    stream is measured as 50, and an RTSP stream's declared rate is taken as it is."""
    from swarmcap.live.capture import CameraCapture, arrival_rate
    from swarmcap.lab.mjpeg_server import MjpegServer
    from swarmcap.lab.rtsp_server import RtspServer

    for server_class, scale in ((MjpegServer, None), (RtspServer, 2 / 3)):
        server = server_class.from_take(live_take, scale=scale)
        server.fps = 50.0
        server.start()
        caps = [CameraCapture(c.name, u, c.size, c.size).start() for c, u in zip(live_take.cameras, server.urls)]
        try:
            end = time.monotonic() + 10
            while not all(c.received for c in caps) and time.monotonic() < end:
                time.sleep(0.02)
            declared = [c.fps for c in caps]
            time.sleep(0.5)                 # what a stream buffered while opening comes first
            first = [c.latest() for c in caps]
            time.sleep(1.5)
            rate = arrival_rate(caps, first)
        finally:
            for c in caps:
                c.stop()
            server.close()
        assert rate == 50.0, (server_class.__name__, rate)
        assert declared == ([None] * 4 if server_class is MjpegServer else [50.0] * 4), declared


def test_a_stream_that_drops_out_is_reopened_when_it_returns(live_take):
    from swarmcap.live.capture import LIVE, LOST, CameraCapture
    from swarmcap.lab.mjpeg_server import MjpegServer

    cam = live_take.cameras[0]

    def wait(cond, seconds):
        end = time.monotonic() + seconds
        while not cond() and time.monotonic() < end:
            time.sleep(0.02)
        return cond()

    server = MjpegServer.from_take(live_take).start()
    port = server.port
    cap = CameraCapture(cam.name, server.urls[0], cam.size, cam.size, reconnect_s=0.2).start()
    try:
        assert wait(lambda: cap.received >= 10, 10), cap.received
        server.close()                                # the camera goes away
        assert wait(lambda: cap.state == LOST, 10), cap.state
        n = cap.received
        time.sleep(0.5)
        assert cap.received == n and cap._thread.is_alive()
        server = MjpegServer.from_take(live_take, port=port).start()     # and comes back
        assert wait(lambda: cap.received >= n + 10, 10), (cap.received, cap.error)
        assert cap.state == LIVE and cap.opens >= 2
    finally:
        cap.stop()
        server.close()


def test_live_on_rtsp_streams_tracks_the_person(live_take, tmp_path):
    from swarmcap.lab.rtsp_server import RtspServer
    from swarmcap.live.session import LiveSession
    from swarmcap.runs.whole_take import take_body

    config, live = _session(live_take, tmp_path)
    # each stream's open waits for a key frame (about 1.2 s here, the four together): the
    # empty scene lasts until all four are open and the plates' second is over, with room
    server = RtspServer.from_take(live_take, scale=2 / 3, lead_in_s=5.0, bounce=True).start()
    got = []
    session = LiveSession(live_take.cameras, server.urls, config, live.with_(http_port=-1), tmp_path / "run",
                          on_estimate=lambda est, info: got.append(est), body=take_body(live_take))
    try:
        figures = session.run(duration_s=3.0)
    finally:
        server.close()
    assert figures["frames_tracked"] >= 30, figures
    assert np.median([e.fitness for e in got]) < 0.35, np.median([e.fitness for e in got])
