"""The wire: best and control messages, the ZeroMQ exchange, compact observations, keys."""
import json
import time
import zlib

import numpy as np
import pytest
import zmq

from swarmcap.world.pose import LAYOUT

from swarmcap.net import compact
from swarmcap.net.exchange import ZmqExchange
from swarmcap.net.protocol import (BEST_TOPIC, TO_WORKER, VERSION, ProtocolError, decode, encode, pack,
                                   pose_layout_id, unpack)
from swarmcap.net.security import KeyFileError, check_bind, is_loopback, make_keys, NodeKeys
from swarmcap.swarm import SubSwarms, SwarmConfig

D = 27
SESSION = "0123456789abcdef"


def test_best_message_round_trip_is_raw_float64():
    pose = np.linspace(-1, 1, D)
    frames = encode(3, 17, pose, 0.25, session=SESSION, sent=12.5)
    assert frames[0] == BEST_TOPIC and len(frames[2]) == 8 * D
    msg = decode(frames, D)
    assert (msg.swarm, msg.frame, msg.fitness, msg.session, msg.sent) == (3, 17, 0.25, SESSION, 12.5)
    np.testing.assert_array_equal(msg.pose, pose)


def _header(**changes):
    h = {"v": VERSION, "kind": "best", "session": SESSION, "swarm": 0, "frame": 0, "fitness": 0.5,
         "round": 0, "layout": pose_layout_id(), "t": 1.0, "dtype": "<f8", "shape": [D]}
    h.update(changes)
    return json.dumps(h).encode()


GOOD_PAYLOAD = np.zeros(D).tobytes()


@pytest.mark.parametrize("frames, reason, message", [
    ([BEST_TOPIC, _header()], "malformed", "expected 3 frames"),
    ([b"other", _header(), GOOD_PAYLOAD], "malformed", "unknown topic"),
    ([BEST_TOPIC, b"\xff\xfe", GOOD_PAYLOAD], "malformed", "not UTF-8 JSON"),
    ([BEST_TOPIC, b"[1, 2]", GOOD_PAYLOAD], "malformed", "JSON object"),
    ([BEST_TOPIC, _header(v=1), GOOD_PAYLOAD], "version", "protocol version 1"),
    ([BEST_TOPIC, _header(extra=1), GOOD_PAYLOAD], "malformed", "exactly the keys"),
    ([BEST_TOPIC, _header(dtype="<f4"), GOOD_PAYLOAD], "malformed", "dtype"),
    ([BEST_TOPIC, _header(layout="000000000000"), GOOD_PAYLOAD], "layout", "pose layout"),
    ([BEST_TOPIC, _header(shape=[26]), GOOD_PAYLOAD], "layout", r"shape must be \[27\]"),
    ([BEST_TOPIC, _header(fitness="0.1"), GOOD_PAYLOAD], "malformed", "'fitness' must be a finite number"),
    ([BEST_TOPIC, _header(fitness=float("nan")), GOOD_PAYLOAD], "malformed", "'fitness' must be a finite number"),
    ([BEST_TOPIC, _header(frame=-1), GOOD_PAYLOAD], "malformed", "'frame' must be an integer"),
    ([BEST_TOPIC, _header(), GOOD_PAYLOAD[:-8]], "malformed", "pose: 208 bytes"),
    ([BEST_TOPIC, _header(), np.full(D, np.inf).tobytes()], "malformed", "non-finite"),
    ([BEST_TOPIC, b"{" + b" " * 2000 + b"}", GOOD_PAYLOAD], "oversized", "exceeds"),
])
def test_malformed_bests_are_rejected_with_a_reason(frames, reason, message):
    with pytest.raises(ProtocolError, match=message) as info:
        decode(frames, D)
    assert info.value.reason == reason


def test_control_messages_carry_version_kind_session_and_raw_buffers():
    arr = np.arange(6, dtype="<f8")
    frames = pack("frame", SESSION, {"frame": 4}, [arr, b"xyz"])
    msg = unpack([bytes(f) for f in frames], TO_WORKER, 1 << 20)
    assert (msg.kind, msg.session, msg.header["frame"]) == ("frame", SESSION, 4)
    assert msg.buffers == (arr.tobytes(), b"xyz")
    cases = [
        ([b"{}"], "version"),
        ([json.dumps({"v": VERSION, "kind": "frame", "session": "NOT-HEX"}).encode()], "malformed"),
        ([json.dumps({"v": VERSION, "kind": "result", "session": SESSION}).encode()], "malformed"),  # wrong direction
        ([b"\x80\x03cos\nsystem\n"], "malformed"),                                                      # a pickle
        ([frames[0], b"x" * 2000], "oversized"),
        ([], "malformed"),
    ]
    for bad, reason in cases:
        with pytest.raises(ProtocolError) as info:
            unpack(bad, TO_WORKER, 1000)
        assert info.value.reason == reason, bad


def _wait_for(predicate, timeout=3.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def test_exchange_keeps_its_session_layout_and_window_and_counts_the_rest():
    ctx = zmq.Context()
    a = ZmqExchange("tcp://127.0.0.1:*", [], dim=D, context=ctx, session=SESSION, window=2)
    b = ZmqExchange("tcp://127.0.0.1:*", [a.endpoint], dim=D, context=ctx, session=SESSION, window=2)
    rogue = ctx.socket(zmq.PUB)
    rogue.setsockopt(zmq.LINGER, 0)
    rogue_port = rogue.bind_to_random_port("tcp://127.0.0.1")
    b.connect(f"tcp://127.0.0.1:{rogue_port}")
    try:
        pose = LAYOUT.clip(np.arange(D, dtype=float))          # inside the joint limits (others are dropped)
        # PUB/SUB joins asynchronously: publish until the subscription is live
        assert _wait_for(lambda: (a.publish(0, 5, pose, 0.3), b.collect(1, 5))[1] != [])
        got = b.collect(1, 5)
        assert len(got) == 1 and got[0][1] == 0.3
        np.testing.assert_array_equal(got[0][0], pose)
        assert b.collect(0, 5) == []            # a swarm never receives its own best back
        assert b.stats.ages_ms and min(b.stats.ages_ms) >= 0
        # garbage and bests of other sessions, layouts and frames are dropped, each under its reason
        junk = [[BEST_TOPIC, b"nonsense", b"x"], [BEST_TOPIC],
                encode(0, 5, pose, 0.1, session="fedcba9876543210"),
                encode(0, 5, pose, 0.1, session=SESSION, layout="ffffffffffff"),
                encode(0, 9, pose, 0.1, session=SESSION),       # beyond the window of 2 frames
                encode(0, 4, pose, 0.1, session=SESSION),       # an older frame: late
                [BEST_TOPIC, _header(v=7), GOOD_PAYLOAD]]
        for frames in junk:
            rogue.send_multipart(frames)
        expected = {"malformed": 2, "wrong_session": 1, "layout": 1, "outside_window": 1, "late": 1, "version": 1}
        assert _wait_for(lambda: (b.collect(1, 5), dict(b.stats.dropped))[1] == expected), dict(b.stats.dropped)
        assert b.collect(1, 5)[0][1] == 0.3      # none of them replaced the good best
        rogue.send_multipart(encode(0, 6, pose * 0, 0.1, session=SESSION))   # a frame ahead is kept for later
        assert _wait_for(lambda: b.collect(1, 6) != [])
        assert b.collect(1, 5) == []              # frame 5 is over once this node is on frame 6
        # a new session forgets the old one's bests and peers
        b.start_session("abcdefabcdefabcd", [a.endpoint])
        assert b.collect(1, 6) == [] and b.stats.received == 0
    finally:
        rogue.close(0)
        a.close()
        b.close()
        ctx.term()


def test_subswarms_on_two_nodes_adopt_each_others_best():
    """Node B's swarm cannot find the optimum's far half alone; it learns it from node A."""
    ctx = zmq.Context()
    a = ZmqExchange("tcp://127.0.0.1:*", [], dim=2, context=ctx, layout="xy")
    b = ZmqExchange("tcp://127.0.0.1:*", [a.endpoint], dim=2, context=ctx, layout="xy")
    try:
        assert _wait_for(lambda: (a.publish(9, 0, np.zeros(2), 1e9), b.collect(0, 0))[1] != [])
        cfg = SwarmConfig(algorithm="pso", particles=20, iterations=5, swarms=1)
        lo, hi = np.full(2, -10.0), np.full(2, 10.0)
        node_a = SubSwarms(cfg, 1, a, dim=2, lower=lo, upper=hi, swarm_ids=[0])
        node_b = SubSwarms(cfg, 1, b, dim=2, lower=lo, upper=hi, swarm_ids=[1])
        target = np.array([3.0, -2.0])
        sphere = lambda x: np.sum((x - target) ** 2, axis=1)
        rng = np.random.default_rng(0)
        res_a = node_a.step(sphere, target + 0.01, np.full(2, 0.01), rng)   # A starts right at the optimum
        time.sleep(0.2)
        res_b = node_b.step(sphere, np.array([-8.0, 8.0]), np.full(2, 0.01), rng)   # B far away, tiny spread
        assert res_a.best_fitness < 1e-3
        assert node_b.adoptions[0] >= 1
        assert res_b.best_fitness <= res_a.best_fitness + 1e-12
    finally:
        a.close()
        b.close()
        ctx.term()


# ---------------------------------------------------------------- compact observations
@pytest.fixture(scope="module")
def lab_observation():
    from swarmcap.lab.model_scenes import corner_cameras, model_observation
    from swarmcap.world.body import default_body
    from swarmcap.world.kinematics import rest_pose

    cams = corner_cameras(480, 270)
    body = default_body()
    pose = rest_pose(body)
    return cams, body, pose, model_observation(cams, 1.0, pose, body)


def test_compact_observation_scores_as_the_original(lab_observation):
    from swarmcap.fitness.host import Fitness
    from swarmcap.lab.model_scenes import perturbed_poses

    cams, body, pose, obs = lab_observation
    for compress in ("none", "zlib"):
        fields, buffers = compact.encode_observation(obs, d_max=12.0, compress=compress)
        raw = obs.silhouette.size // 8 + obs.edge_distance.size     # 1 bit + 1 byte a pixel
        assert sum(len(b) for b in buffers) <= raw
        back = compact.decode_observation(json.loads(json.dumps(fields)), buffers, cams, 12.0)
        np.testing.assert_array_equal(back.silhouette, obs.silhouette)
        np.testing.assert_array_equal(back.silhouette_bits, obs.silhouette_bits)
        np.testing.assert_array_equal(back.silhouette_area, obs.silhouette_area)
        near = obs.edge_distance < 12.0
        step = compact.edge_step(12.0)
        assert np.abs(back.edge_distance[near] - obs.edge_distance[near]).max() <= step / 2 + 1e-6
    fitness = Fitness(cams, body)
    poses = np.vstack([pose, perturbed_poses(pose, 40, seed=2)])
    a, b = fitness.evaluate(obs, poses), fitness.evaluate(back, poses)
    assert np.abs(a - b).max() < 2e-3          # edge samples move by < 0.03 px
    assert np.argsort(a)[:5].tolist() == np.argsort(b)[:5].tolist()


def test_compact_observation_refuses_bad_buffers(lab_observation):
    cams, _, _, obs = lab_observation
    fields, (bits, edges) = compact.encode_observation(obs, d_max=12.0, compress="zlib")
    bomb = zlib.compress(b"\0" * (len(zlib.decompress(edges)) * 4), 1)
    for f, bufs, message in [
        (fields, [bits], "2 buffers"),
        ({**fields, "width": 240}, [bits, edges], "cameras at scale"),
        ({**fields, "edge_step": 1.0}, [bits, edges], "d_max"),
        (fields, [bits, bomb], "inflates to a size"),
        (fields, [bits, b"not zlib"], "not a zlib stream"),
        ({**fields, "compress": "none"}, [bits, edges], "bytes, expected"),
        ({**fields, "views": "4"}, [bits, edges], "'views' must be an integer"),
    ]:
        with pytest.raises(ProtocolError, match=message):
            compact.decode_observation(f, bufs, cams, 12.0)


def test_images_and_rig_round_trip(lab_observation):
    cams, body, _, obs = lab_observation
    images = [np.dstack([s * 200] * 3).astype(np.uint8) for s in obs.silhouette]
    fields, bufs = compact.encode_images(images)
    back, masks = compact.decode_images(fields, bufs, cams)
    assert masks is None and all(np.array_equal(a, b) for a, b in zip(images, back))
    with pytest.raises(ProtocolError, match="is 480x270, the camera is"):
        compact.decode_images(fields, bufs, cams.scaled(0.5))
    rig = json.loads(json.dumps(compact.rig_fields(cams, body)))
    cams2, body2 = compact.cameras_from(rig), compact.body_from(rig)
    for c, c2 in zip(cams, cams2):
        assert c.size == c2.size and np.array_equal(c.matrix, c2.matrix) and np.array_equal(c.rvec, c2.rvec)
        assert np.array_equal(c.tvec, c2.tvec) and np.array_equal(c.dist, c2.dist)
    assert body2 == body
    rig["cameras"][0]["matrix"] = [[0, 0, 0]] * 3
    with pytest.raises(ProtocolError, match="camera 0"):
        compact.cameras_from(rig)


# ---------------------------------------------------------------- keys and binding rules
def test_keys_and_bind_rules(tmp_path):
    public, secret = make_keys(tmp_path, "node1")
    keys = NodeKeys.load(secret)
    assert len(keys.public) == 40 and keys.public.decode() in public.read_text()
    assert (secret.stat().st_mode & 0o077) == 0          # the secret file is private
    with pytest.raises(KeyFileError, match="exists"):
        make_keys(tmp_path, "node1")
    with pytest.raises(KeyFileError, match="no secret key"):
        NodeKeys.load(public)
    assert is_loopback("tcp://127.0.0.1:5601") and is_loopback("tcp://localhost:0") and is_loopback("ipc:///tmp/x")
    assert not is_loopback("tcp://0.0.0.0:5601") and not is_loopback("tcp://*:5601")
    assert not is_loopback("tcp://10.1.2.3:5601")
    check_bind("tcp://127.0.0.1:5601", None, None, insecure=False)
    check_bind("tcp://0.0.0.0:5601", None, None, insecure=True)
    check_bind("tcp://0.0.0.0:5601", keys, tmp_path, insecure=False)
    with pytest.raises(KeyFileError, match="--insecure"):
        check_bind("tcp://0.0.0.0:5601", None, None, insecure=False)
    with pytest.raises(KeyFileError, match="--key needs --allow"):
        check_bind("tcp://127.0.0.1:5601", keys, None, insecure=False)


def test_as_received_is_the_observation_a_worker_decodes(four_cameras):
    """The coordinator re-scores answers on ``as_received(obs)``: it must equal the decoded one exactly."""
    from swarmcap.vision.observation import Observation
    from swarmcap.vision.preprocess import pack_bits_fast

    rng = np.random.default_rng(3)
    cams = four_cameras.scaled(0.25)
    W, H = cams[0].size
    sil = (rng.random((4, H, W)) < 0.3).astype(np.uint8)
    edt = (rng.random((4, H, W)) * 20).astype(np.float32)
    obs = Observation(silhouette=sil, silhouette_bits=pack_bits_fast(sil),
                      silhouette_area=np.count_nonzero(sil.reshape(4, -1), axis=1).astype(np.int64),
                      edge_distance=edt, cameras=cams, scale=0.25)
    data, bufs = compact.encode_observation(obs, 12.0, "zlib")
    got = compact.decode_observation(data, bufs, four_cameras, 12.0)
    mine = compact.as_received(obs, 12.0)
    assert np.array_equal(mine.edge_distance, got.edge_distance) and mine.edge_distance.dtype == np.float32
    assert np.array_equal(mine.silhouette, got.silhouette)
    assert np.array_equal(mine.silhouette_bits, got.silhouette_bits)
    assert np.array_equal(mine.silhouette_area, got.silhouette_area)


def test_the_compact_observation_carries_the_landmarks_exactly_and_refuses_bad_ones():
    from swarmcap.lab.model_scenes import corner_cameras, model_observation
    from swarmcap import LAYOUT, default_body

    cams = corner_cameras(480, 270)
    obs = model_observation(cams, 1.0, LAYOUT.rest, default_body())
    rng = np.random.default_rng(0)
    kp = rng.uniform(0, 400, (4, 12, 2)).astype(np.float32)
    w = rng.uniform(0, 1, (4, 12)).astype(np.float32)
    w[1, 3] = 0.0
    obs = obs.with_keypoints(kp, w)
    for compress in ("none", "zlib"):
        fields, buffers = compact.encode_observation(obs, d_max=12.0, compress=compress)
        assert fields["keypoints"] == 12 and len(buffers) == 4
        back = compact.decode_observation(json.loads(json.dumps(fields)), buffers, cams, 12.0)
        np.testing.assert_array_equal(back.keypoints, obs.keypoints)
        np.testing.assert_array_equal(back.keypoint_weight, obs.keypoint_weight)
    # without landmarks: two buffers, none decoded
    plain, bufs = compact.encode_observation(obs.with_keypoints(None, None), d_max=12.0)
    assert plain["keypoints"] == 0 and len(bufs) == 2
    assert compact.decode_observation(plain, bufs, cams, 12.0).keypoints is None
    # a landmark that is not a number where it counts, a negative weight, a missing buffer
    fields, buffers = compact.encode_observation(obs, d_max=12.0)
    bad = kp.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ProtocolError, match="keypoints must be finite"):
        compact.decode_observation(fields, [*buffers[:2], bad.astype("<f4").tobytes(), buffers[3]], cams, 12.0)
    neg = w.copy()
    neg[2, 2] = -1.0
    with pytest.raises(ProtocolError, match="keypoint_weight"):
        compact.decode_observation(fields, [*buffers[:3], neg.astype("<f4").tobytes()], cams, 12.0)
    with pytest.raises(ProtocolError, match="has 4 buffers"):
        compact.decode_observation(fields, buffers[:3], cams, 12.0)
    with pytest.raises(ProtocolError, match="keypoints"):
        compact.decode_observation({**fields, "keypoints": 10_000}, buffers, cams, 12.0)
