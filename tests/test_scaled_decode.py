"""Decoding at the working scale: JPEG files (libjpeg's scaled IDCT), MJPEG video files and
MJPEG streams (FFmpeg's lowres) give the image that decoding whole and resizing gives (area
averaging), within a few grey levels, at exactly the working size, odd sizes included.

The images are real: frames of the bundled Pose2Sim balancing videos, written as JPEG files
and MJPEG videos in a temporary folder."""
from pathlib import Path

import cv2
import numpy as np
import pytest

from swarmcap.live.stream_reader import StreamReader
from swarmcap.world.calibration import save_calibration
from swarmcap.world.cameras import Camera, CameraGroup
from swarmcap.world.recordings import bundled_recording
from swarmcap.world.scaled_decode import divisor_for, jpeg_header, reduction, working_size
from swarmcap.world.frame_sources import ImageSource, PyAVSource
from swarmcap.world.take import TakeError, load_take

SCALES = (0.5, 0.25, 0.125, 0.3)
#: mean |scaled decode - (whole decode + INTER_AREA resize)|, grey levels (measured: 0.2-0.4
#: for 1080 x 1920, 1.0-1.8 for the odd 1077 x 1913, whose resize path samples a 4.004-px grid)
MEAN_TOL = 2.5
#: MJPEG video at 1/8: FFmpeg's lowres 3 keeps each block's DC alone (measured 2.9)
VIDEO_MEAN_TOL = 4.0
#: sizes (W, H): the videos' own and an odd one, which libjpeg decodes one pixel larger
SIZES = ((1080, 1920), (1077, 1913))


@pytest.fixture(scope="module")
def frames():
    """Three real frames (1920, 1080, 3) uint8 BGR: cam01 frames 0 and 1, cam03 frame 0."""
    videos = bundled_recording("pose2sim_balancing") / "videos"
    out = []
    for name, n in (("cam01.mp4", 2), ("cam03.mp4", 1)):
        cap = cv2.VideoCapture(str(videos / name))
        for _ in range(n):
            ok, img = cap.read()
            assert ok, name
            out.append(img)
        cap.release()
    return out


def _jpeg_folder(root: Path, images, size, grey=False) -> Path:
    root.mkdir(parents=True)
    for i, img in enumerate(images):
        img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
        if grey:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        assert cv2.imwrite(str(root / f"{i:06d}.jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, 92])
    return root


def _mean_diff(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(np.int16) - b.astype(np.int16)).mean())


@pytest.mark.parametrize("size", SIZES)
def test_jpeg_files_decode_at_the_working_size(tmp_path, frames, size):
    folder = _jpeg_folder(tmp_path / "cam", frames, size)
    src = ImageSource(folder)
    assert src.size == size and src.jpeg
    for i in range(len(frames)):
        whole = cv2.imread(str(folder / f"{i:06d}.jpg"))
        for scale in SCALES:
            want = working_size(size, scale)
            assert src.reduces(scale)
            got = src.read(i, scale)
            assert (got.shape[1], got.shape[0]) == want and got.dtype == np.uint8 and got.shape[2] == 3
            ref = cv2.resize(whole, want, interpolation=cv2.INTER_AREA)
            assert _mean_diff(got, ref) < MEAN_TOL, (i, scale)
    assert not src.reduces(None) and not src.reduces(1.0)
    assert src.read(0).shape == (size[1], size[0], 3)


def test_grey_jpeg_files_stay_grey(tmp_path, frames):
    folder = _jpeg_folder(tmp_path / "cam", frames[:1], SIZES[1], grey=True)
    src = ImageSource(folder)
    got = src.read(0, 0.25)
    ref = cv2.resize(cv2.imread(str(folder / "000000.jpg"), cv2.IMREAD_GRAYSCALE), working_size(SIZES[1], 0.25),
                     interpolation=cv2.INTER_AREA)
    assert got.shape == ref.shape and _mean_diff(got, ref) < MEAN_TOL


def test_jpeg_header_and_divisors(tmp_path, frames):
    ok, buf = cv2.imencode(".jpg", cv2.resize(frames[0], (1077, 1913)))
    assert jpeg_header(buf.tobytes()) == (1077, 1913, 3)
    assert jpeg_header(b"\x89PNG\r\n\x1a\n" + bytes(40)) is None
    assert [reduction(s) for s in (None, 1.0, 0.6, 0.5, 0.3, 0.25, 0.2, 0.125, 0.05)] == [1, 1, 1, 2, 2, 4, 4, 8, 8]
    assert divisor_for((1920, 1080), (480, 270)) == 4 and divisor_for((1920, 1080), (481, 270)) == 2


def test_a_take_of_odd_sized_jpegs_reads_at_the_working_size(tmp_path, frames):
    size = SIZES[1]
    root = tmp_path / "take"
    names = ("c0", "c1")
    for k, name in enumerate(names):
        _jpeg_folder(root / "views" / name, frames[k:k + 2], size)
    K = np.array([[1500.0, 0, size[0] / 2], [0, 1500.0, size[1] / 2], [0, 0, 1]])
    cams = CameraGroup([Camera(name, size, K, tvec=np.array([0.0, 0.0, 4000.0 + 100 * k]))
                        for k, name in enumerate(names)])
    save_calibration(cams, root / "calibration.toml")
    take = load_take(root)
    for scale in (0.25, 0.125, 0.3):
        images = take.images(1, scale=scale)
        for img, cam in zip(images, take.cameras.scaled(scale)):
            assert (img.shape[1], img.shape[0]) == cam.size


@pytest.fixture(scope="module")
def mjpeg(tmp_path_factory, frames):
    """An MJPEG AVI of odd size (FFmpeg's encoder makes it 1076 x 1918) from real frames."""
    path = tmp_path_factory.mktemp("mjpeg") / "cam.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25, SIZES[1])
    assert writer.isOpened()
    for img in frames:
        writer.write(cv2.resize(img, SIZES[1], interpolation=cv2.INTER_AREA))
    writer.release()
    return path


def test_mjpeg_video_decodes_at_the_working_size(mjpeg):
    src = PyAVSource(mjpeg)
    assert src.codec == "mjpeg"
    whole = [src.read(i) for i in range(len(src))]
    for scale in SCALES:
        want = working_size(src.size, scale)
        for i in range(len(src)):
            got = src.read(i, scale)
            assert src._reduced_by == reduction(scale, src.size) > 1        # FFmpeg decoded it reduced
            assert (got.shape[1], got.shape[0]) == want
            ref = cv2.resize(whole[i], want, interpolation=cv2.INTER_AREA)
            assert _mean_diff(got, ref) < (VIDEO_MEAN_TOL if scale == 0.125 else MEAN_TOL), (i, scale)
    src.close()


def test_mjpeg_stream_decodes_near_the_working_size(mjpeg):
    whole = StreamReader(str(mjpeg), 5.0, 3.0)
    assert whole.isOpened() and whole.reduced_by == 1
    W, H = whole.size
    for work, d in (((W // 4, H // 4), 4), ((W // 3, H // 3), 2), ((W, H), 1)):
        small = StreamReader(str(mjpeg), 5.0, 3.0, work_size=work)
        assert small.isOpened() and small.reduced_by == d
        for _ in range(3):
            ok, a = whole.read() if d == 4 else (True, None)
            ok2, b = small.read()
            assert ok2 and b.shape == (round(H / d), round(W / d), 3)
            if a is not None:
                ref = cv2.resize(a, (b.shape[1], b.shape[0]), interpolation=cv2.INTER_AREA)
                assert _mean_diff(b, ref) < MEAN_TOL
        small.release()
    whole.release()


def test_a_live_mjpeg_camera_is_decoded_reduced_to_the_working_size(monkeypatch, frames):
    """``swarmcap live``'s capture of an MJPEG stream over HTTP (real frames, odd size): FFmpeg
    decodes at 1/4 and the capture hands over the working size, close to decode + resize."""
    import time

    from swarmcap.live import capture
    from swarmcap.lab.mjpeg_server import MjpegServer

    readers = []

    class Recorded(capture.StreamReader):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            readers.append(self)

    monkeypatch.setattr(capture, "StreamReader", Recorded)
    size = SIZES[1]
    jpegs = [cv2.imencode(".jpg", cv2.resize(f, size, interpolation=cv2.INTER_AREA))[1].tobytes() for f in frames]
    work = working_size(size, 0.25)
    server = MjpegServer([jpegs], ["cam1"], fps=25.0).start()
    try:
        cap = capture.CameraCapture("cam1", server.url("cam1"), size, work).start()
        t0 = time.monotonic()
        while cap.received < 5 and time.monotonic() - t0 < 15:
            time.sleep(0.02)
        latest = cap.latest()
        cap.stop()
    finally:
        server.close()
    assert cap.received >= 5, cap.error
    assert readers and readers[0].reduced_by == 4 and readers[0].size == size
    img = latest.image
    assert (img.shape[1], img.shape[0]) == work
    refs = [cv2.resize(cv2.imdecode(np.frombuffer(j, np.uint8), cv2.IMREAD_COLOR), work, interpolation=cv2.INTER_AREA)
            for j in jpegs]
    assert min(_mean_diff(img, r) for r in refs) < MEAN_TOL


def test_a_jpeg_of_another_size_is_refused_not_resized(tmp_path, frames):
    folder = _jpeg_folder(tmp_path / "cam", frames[:1], SIZES[0])
    cv2.imwrite(str(folder / "000001.jpg"), cv2.resize(frames[1], (720, 1280)))
    src = ImageSource(folder)
    assert src.read(0, 0.25).shape == (480, 270, 3)
    with pytest.raises(TakeError, match=r"000001.jpg: decoded 180x320 at 1/4.*not 1080x1920.*000000.jpg"):
        src.read(1, 0.25)
