"""The observation pipeline: silhouettes, edges, scales, validation, PARSEC real frames."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from swarmcap.lab import layout
from swarmcap.lab.synth import prepare_lab
from swarmcap.mocap import bundled
from swarmcap.vision.observation import pack_bits
from swarmcap.vision.preprocess import PreprocessConfig, Preprocessor, pack_bits_fast
from swarmcap.world.take import bundled_parsec, load_take


def _iou(a, b) -> float:
    return np.count_nonzero(a & b) / max(1, np.count_nonzero(a | b))


@pytest.fixture(scope="module")
def lab():
    """Three frames of the lab at 960x540 (so scale 0.5 works at 1/4 of the full rig)."""
    renderer, *_ = prepare_lab(bundled("cmu_02_01/02_01.amc"), frames=40, path="diagonal", scale=0.5, seed=2)
    frames = [renderer.frame(i) for i in (0, 20, 39)]
    return renderer.cameras, renderer.plates(), frames


def test_pack_bits_fast_matches_reference():
    rng = np.random.default_rng(0)
    for w in (45, 64, 100, 240):
        sil = (rng.random((3, 17, w)) > 0.6).astype(np.uint8)
        np.testing.assert_array_equal(pack_bits_fast(sil), pack_bits(sil))


def test_lab_silhouettes_match_true_masks(lab):
    cams, plates, frames = lab
    pre = Preprocessor(cams, scale=0.5, backgrounds=plates)
    for images, masks in frames:
        obs = pre.observe(images)
        assert obs.shape == (270, 480) and obs.scale == 0.5 and obs.cameras[0].size == (480, 270)
        np.testing.assert_array_equal(obs.silhouette_bits, pack_bits(obs.silhouette))
        np.testing.assert_array_equal(obs.silhouette_area, obs.silhouette.reshape(4, -1).sum(axis=1))
        for k, m in enumerate(masks):
            truth = cv2.resize(m, (480, 270), interpolation=cv2.INTER_AREA) > 127
            assert _iou(obs.silhouette[k] > 0, truth) >= 0.8, f"view {k}"
    pre.close()


def test_shadow_test_removes_the_floor_shadow(lab):
    cams, plates, frames = lab
    images, masks = frames[1]
    on = Preprocessor(cams, 0.5, plates).observe(images)
    off = Preprocessor(cams, 0.5, plates, PreprocessConfig(shadow_low=1.4, shadow_high=1.5)).observe(images)
    false_on = false_off = 0
    for k, m in enumerate(masks):
        truth = cv2.resize(m, (480, 270), interpolation=cv2.INTER_AREA) > 127
        far = cv2.dilate(truth.astype(np.uint8), np.ones((5, 5), np.uint8)) == 0
        false_on += np.count_nonzero(on.silhouette[k][far])
        false_off += np.count_nonzero(off.silhouette[k][far])
    assert false_off > 3 * max(false_on, 1) and false_off > 200


def test_serial_and_threaded_agree(lab):
    cams, plates, frames = lab
    images, _ = frames[0]
    a = Preprocessor(cams, 0.5, plates, PreprocessConfig(threads=1)).observe(images)
    b = Preprocessor(cams, 0.5, plates, PreprocessConfig(threads=2)).observe(images)
    np.testing.assert_array_equal(a.silhouette, b.silhouette)
    np.testing.assert_array_equal(a.edge_distance, b.edge_distance)


def test_edges_and_distance_transform(lab):
    """Checked against independent computations, not the pipeline's own calls: edge pixels
    have a strong gradient (scipy's Sobel, L1 as Canny uses it), the person's true outline
    lies on edges, and the edge distances are Euclidean distances to the nearest edge
    pixel (scipy's exact transform; OpenCV's 3x3 mask is within 5 %)."""
    from scipy import ndimage

    cams, plates, frames = lab
    images, masks = frames[2]
    cfg = PreprocessConfig(edge_band_px=0.0)                  # the whole image's edges
    obs = Preprocessor(cams, 0.5, plates, cfg).observe(images)
    assert obs.edge_distance.dtype == np.float32
    for k, img in enumerate(images):
        dist = obs.edge_distance[k]
        edges = dist == 0
        assert 0.005 < edges.mean() < 0.3
        small = cv2.resize(img, (480, 270), interpolation=cv2.INTER_AREA).astype(np.float64)
        grey = small @ [0.114, 0.587, 0.299]                            # BGR -> luma
        grad = np.abs(ndimage.sobel(grey, axis=1)) + np.abs(ndimage.sobel(grey, axis=0))
        inner = np.zeros_like(edges)
        inner[1:-1, 1:-1] = True
        assert np.all(grad[edges & inner] >= 0.9 * cfg.canny_low)
        truth = cv2.resize(masks[k], (480, 270), interpolation=cv2.INTER_AREA) > 127
        outline = truth & ~ndimage.binary_erosion(truth)
        assert np.median(dist[outline]) <= 2.0
        exact = ndimage.distance_transform_edt(~edges)
        assert np.all(np.abs(dist - exact) <= 0.05 * exact + 0.05)


def test_edge_band_keeps_only_edges_near_the_silhouette(lab):
    from swarmcap.vision.preprocess import EDGE_MARGIN

    cams, plates, frames = lab
    images, _ = frames[1]
    whole = Preprocessor(cams, 0.5, plates, PreprocessConfig(edge_band_px=0.0)).observe(images)
    banded = Preprocessor(cams, 0.5, plates, PreprocessConfig(edge_band_px=40.0)).observe(images)  # 10 px here
    np.testing.assert_array_equal(whole.silhouette, banded.silhouette)
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (21, 21))
    for k in range(len(cams)):
        sil = whole.silhouette[k]
        near = cv2.dilate(sil, disk) > 0
        kept, all_edges = banded.edge_distance[k] == 0, whole.edge_distance[k] == 0
        assert kept.any() and np.all(kept <= (all_edges & near))            # a subset, inside the band
        assert np.count_nonzero(all_edges & ~near) > 10 * np.count_nonzero(kept & ~near)
        # edges of the silhouette's own outline survive: the same distances on it
        outline = (sil > 0) & ~(cv2.erode(sil, np.ones((3, 3), np.uint8)) > 0)
        close = outline & (whole.edge_distance[k] < 1.0)
        np.testing.assert_allclose(banded.edge_distance[k][close], whole.edge_distance[k][close])
        exact = banded.edge_distance[k] < EDGE_MARGIN                        # beyond: given as the margin
        assert np.all(banded.edge_distance[k][exact] >= whole.edge_distance[k][exact] - 1e-5)  # fewer edges
        far = cv2.dilate(sil, np.ones((2 * 60 + 1, 2 * 60 + 1), np.uint8)) == 0
        assert np.all(banded.edge_distance[k][far] == EDGE_MARGIN)


@pytest.mark.parametrize("scale,shape", [(0.5, (540, 960)), (0.25, (270, 480)), (0.125, (135, 240)), (1.0, (1080, 1920))])
def test_scales(scale, shape):
    cams = layout.lab_cameras()
    rng = np.random.default_rng(1)
    plate = cv2.GaussianBlur(rng.integers(0, 255, (1080, 1920, 3), dtype=np.uint8), (0, 0), 3)
    img = plate.copy()
    cv2.rectangle(img, (800, 300), (1100, 900), (20, 200, 30), -1)
    obs = Preprocessor(cams, scale, [plate] * 4).observe([img] * 4)
    assert obs.shape == shape and obs.views == 4
    assert all(c.size == (shape[1], shape[0]) for c in obs.cameras)
    box = np.zeros(shape, bool)
    box[round(300 * scale):round(900 * scale), round(800 * scale):round(1100 * scale)] = True
    assert _iou(obs.silhouette[0] > 0, box) > 0.95


def test_validation_errors():
    cams = layout.lab_cameras(size=(480, 270))
    img = np.zeros((270, 480, 3), np.uint8)
    pre = Preprocessor(cams, 0.5, [img] * 4)
    with pytest.raises(ValueError, match="3 images for 4 cameras"):
        pre.observe([img] * 3)
    with pytest.raises(ValueError, match=r"camera 'cam2': image is 640x480 but the camera is 480x270"):
        pre.observe([img, np.zeros((480, 640, 3), np.uint8), img, img])
    with pytest.raises(ValueError, match="uint8"):
        pre.observe([img.astype(np.float32)] + [img] * 3)
    with pytest.raises(ValueError, match="2 masks for 4 cameras"):
        pre.observe([img] * 4, masks=[img[..., 0]] * 2)
    with pytest.raises(ValueError, match="camera 'cam1': background is 200x100, neither the camera's 480x270 "
                                         "nor the working size 240x135"):
        Preprocessor(cams, 0.5, [np.zeros((100, 200, 3), np.uint8)] + [img] * 3)
    # a plate at the working size is taken as it is
    small = np.full((135, 240, 3), 7, np.uint8)
    np.testing.assert_array_equal(Preprocessor(cams, 0.5, [small] + [img] * 3).views[0].bg, small)
    with pytest.raises(ValueError, match="background images for 4 cameras"):
        Preprocessor(cams, 0.5, [img])
    with pytest.raises(ValueError, match="no masks given"):
        Preprocessor(cams, 0.5).observe([img] * 4)
    with pytest.raises(ValueError, match="scale"):
        Preprocessor(cams, 0.0)


def _parsec():
    take = load_take(bundled_parsec())
    return take, take.images(0), take.masks(0)


@pytest.mark.parametrize("scale", [1.0, 0.5, 0.25])
def test_parsec_given_masks(scale):
    take, images, masks = _parsec()
    assert all(im.shape == (480, 640) for im in images)          # real grey frames
    pre = Preprocessor(take.cameras, scale)
    obs = pre.observe(images, masks)
    w, h = round(640 * scale), round(480 * scale)
    assert obs.shape == (h, w)
    for k, (img, m) in enumerate(zip(images, masks)):
        expect = cv2.resize(m, (w, h), interpolation=cv2.INTER_AREA) > 127
        np.testing.assert_array_equal(obs.silhouette[k] > 0, expect)
        edges = obs.edge_distance[k] == 0
        assert 0.005 < edges.mean() < 0.25                      # a sane amount of edges
        # the person's outline is edgy: boundary pixels lie closer to an edge than average
        sil = expect.astype(np.uint8)
        boundary = (sil - cv2.erode(sil, np.ones((3, 3), np.uint8))) > 0
        assert obs.edge_distance[k][boundary].mean() < 0.6 * obs.edge_distance[k].mean()
    # 0/1 masks work like 0/255 ones
    obs01 = pre.observe(images, [(m > 0).astype(np.uint8) for m in masks])
    np.testing.assert_array_equal(obs01.silhouette, obs.silhouette)
