"""Takes as cameras deliver them (JPEG, mp4), read at the working scale, and the streamed pipeline."""
from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from swarmcap import TakeError, TrackerConfig, load_take
from swarmcap.lab.synth import _ViewWriter, build_parser, make_take
from swarmcap.mocap import bundled
from swarmcap.runs.stream import FrameFeed, serial_frames
from swarmcap.runs.whole_take import make_tracker, track_take
from swarmcap.vision.preprocess import Preprocessor

CMU = bundled("cmu_02_01/02_01.amc")
FAST = TrackerConfig(algorithm="rapso", particles=60, iterations=4, scale=0.5, seed=4)


@pytest.fixture(scope="module")
def takes(tmp_path_factory) -> dict[str, Path]:
    """The same four frames at 480x270 as PNG, and written again by synth's writers as JPEG,
    H.264 and MPEG-4 part 2 (rendered once: rendering is what costs)."""
    root = tmp_path_factory.mktemp("formats")
    png = make_take(CMU, root / "png", frames=4, path="diagonal", scale=0.25, seed=2, progress=False)
    source = load_take(png)
    out = {"png": png}
    for name, fmt, codec in (("jpeg", "jpeg", "h264"), ("h264", "mp4", "h264"), ("mpeg4", "mp4", "mpeg4")):
        out[name] = root / name
        shutil.copytree(png, out[name], ignore=shutil.ignore_patterns("views"))
        writers = [_ViewWriter(out[name], cam.name, fmt, cam.size, 25.0, codec) for cam in source.cameras]
        for i in range(source.frame_count):
            for writer, img in zip(writers, source.images(i)):
                writer.write(i, img)
        for writer in writers:
            writer.close()
    return out


def test_synth_defaults_to_the_rig_size_and_writes_each_format(takes, tmp_path):
    args = build_parser().parse_args(["--motion", "m.amc", "--out", "o"])
    assert args.size == 1.0 and args.format == "png" and args.codec == "h264"
    made = make_take(CMU, tmp_path / "mp4", frames=1, scale=0.25, seed=1, progress=False, image_format="mp4")
    assert sorted(p.name for p in (made / "views").iterdir()) == [f"cam{k}.mp4" for k in range(1, 5)]
    assert load_take(made).frame_count == 1
    with pytest.raises(ValueError, match="even width and height.*240x135"):
        make_take(CMU, tmp_path / "odd", frames=1, scale=0.125, progress=False, image_format="mp4")
    assert sorted(p.name for p in (takes["jpeg"] / "views" / "cam1").iterdir())[0] == "000000.jpg"
    with pytest.raises(ValueError, match="unknown image format 'gif'"):
        make_take(CMU, tmp_path / "gif", frames=1, scale=0.125, progress=False, image_format="gif")
    for name in takes:
        take = load_take(takes[name])
        assert take.frame_count == 4 and take.backgrounds() is not None and take.ground_truth is not None


@pytest.mark.parametrize("name", ["jpeg", "h264", "mpeg4"])
def test_reduced_reads_match_the_resized_lossless_frames(takes, name):
    png, take = load_take(takes["png"]), load_take(takes[name])
    for i in (0, 3, 1):                      # out of order: a video is reopened and decoded up to the frame
        full = take.images(i)
        assert all(im.shape == (270, 480, 3) for im in full)
        for scale, size in ((0.5, (240, 135)), (0.25, (120, 68))):
            small = take.images(i, scale=scale)
            assert all(im.shape == (size[1], size[0], 3) for im in small)
            truth = cv2.resize(png.images(i)[0], size, interpolation=cv2.INTER_AREA).astype(float)
            # lossy coding and the decoder's own scaling: a few grey levels, on average
            assert np.abs(small[0] - truth).mean() < 4.0
    take.close()


def test_preprocessor_takes_images_at_the_working_size(takes):
    take = load_take(takes["png"])
    pre = Preprocessor(take.cameras, scale=0.5, backgrounds=take.backgrounds())
    full = take.images(2)
    small = [cv2.resize(im, (240, 135), interpolation=cv2.INTER_AREA) for im in full]
    a, b = pre.observe(full), pre.observe(small)
    np.testing.assert_array_equal(a.silhouette, b.silhouette)
    np.testing.assert_array_equal(a.edge_distance, b.edge_distance)
    with pytest.raises(ValueError, match="or 240x135 at the working scale"):
        pre.observe([im[:100] for im in small])
    pre.close()


def test_streamed_and_serial_runs_give_the_same_poses(takes):
    take = load_take(takes["jpeg"])
    streamed = track_take(take, FAST, pipeline=True)
    serial = track_take(take, FAST, pipeline=False)
    np.testing.assert_array_equal(streamed.poses, serial.poses)
    s = streamed.summary()["ms_per_frame"]
    # every part was timed, and a frame's wall time holds its optimisation (the main thread's)
    assert 0 < s["read"] and 0 < s["observation"] and 0 < s["optimisation"] <= s["wall"]
    assert len(streamed.wall_ms) == 4 and np.all(np.isfinite(streamed.read_ms))
    # the same frames through the feed directly, in order, with the preprocessor's observations
    tracker = make_tracker(take, FAST)
    fed = list(FrameFeed(take, tracker.preprocessor, 1, 4))
    assert [f.index for f in fed] == [1, 2, 3]
    ref = list(serial_frames(take, tracker.preprocessor, 1, 4))
    for a, b in zip(fed, ref):
        np.testing.assert_array_equal(a.observation.silhouette, b.observation.silhouette)


def test_feed_raises_a_read_error_in_the_consumer_and_stops_early(takes, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(takes["jpeg"], broken)
    (broken / "views" / "cam3" / "000002.jpg").write_bytes(b"not a jpeg")
    take = load_take(broken)
    tracker = make_tracker(take, FAST)
    seen = []
    with pytest.raises(TakeError, match="000002.jpg: unreadable image"):
        for frame in FrameFeed(take, tracker.preprocessor, 0, 4):
            seen.append(frame.index)
    assert seen == [0, 1]
    feed = FrameFeed(take, tracker.preprocessor, 0, 2, depth=1)
    for frame in feed:
        break                                 # leaving early stops the thread
    assert not feed._thread.is_alive()
