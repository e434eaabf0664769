"""The runtime of the person models: LiteRT and OpenCV's DNN module give the same outputs on
real crops of the Pose2Sim balancing trial; "auto" takes LiteRT where it imports and falls
back to OpenCV where it does not (its import made to fail); the choice is said once in the
log; networks are built once, never per frame."""
import logging
import sys

import cv2
import numpy as np
import pytest

from swarmcap.mocap.keypoints import read_keypoints
from swarmcap.track.config import TrackerConfig
from swarmcap.vision import inference, person, person_evidence
from swarmcap.vision.crops import Crop
from swarmcap.vision.evidence import EvidenceConfig
from swarmcap.vision.person import PersonModels
from swarmcap.vision.person_evidence import PersonEvidence
from swarmcap.world.body import default_body
from swarmcap.world.pose import JOINT_INDEX
from swarmcap.world.recordings import bundled_recording
from swarmcap.world.take import load_take

SCALE = 0.25
FRAMES = (0, 30)
#: LiteRT against OpenCV (bench.person: landmarks agree to about 5e-4 crop px, masks to 4e-4)
POINT_TOL_PX = 0.02        # landmarks, crop px (of 256)
Z_TOL = 0.05               # relative depth, crop px scale
PROB_TOL = 2e-3            # visibility, presence, mask probabilities

litert_only = pytest.mark.skipif(isinstance(inference._litert(), ImportError),
                                 reason="ai-edge-litert is not installed on this platform")


def _no_litert(monkeypatch):
    """Make ``import ai_edge_litert.interpreter`` fail, as where no wheel installs."""
    monkeypatch.setitem(sys.modules, "ai_edge_litert.interpreter", None)
    monkeypatch.setattr(inference, "_said", set())


@pytest.fixture(scope="module")
def real():
    """(images of FRAMES at 1/4 scale, the crops of the reference joints), 4 views a frame."""
    folder = bundled_recording("pose2sim_balancing")
    take = load_take(folder)
    reference = read_keypoints(folder / "reference_frames_0-49.trc", take.cameras).as_model_joints()
    cams = take.cameras.scaled(SCALE)
    hips, shoulders = [JOINT_INDEX["hip_l"], JOINT_INDEX["hip_r"]], [JOINT_INDEX["shoulder_l"], JOINT_INDEX["shoulder_r"]]
    images, crops = [], []
    for f in FRAMES:
        for cam, img, j in zip(cams, take.images(f, scale=SCALE), cams.project(reference[f])):
            w, h = cam.size
            images.append(img if img.shape[:2] == (h, w) else cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA))
            crops.append(Crop.from_joints(j[hips], j[shoulders]))
    take.close()
    return images, crops


@litert_only
def test_litert_and_opencv_agree_on_real_crops(real):
    images, crops = real
    cut = [c.cut(i) for c, i in zip(crops, images)]
    with PersonModels(threads=1, runtime="opencv") as cv, PersonModels(threads=2, runtime="litert") as lt:
        assert (cv.runtime, lt.runtime) == ("opencv", "litert")
        found = 0
        for a, b in zip(cv.landmarks(cut), lt.landmarks(cut)):
            assert np.abs(a.points - b.points).max() < POINT_TOL_PX
            assert np.abs(a.z - b.z).max() < Z_TOL
            assert np.abs(a.visibility - b.visibility).max() < PROB_TOL
            assert abs(a.presence - b.presence) < PROB_TOL
            assert np.abs(a.mask - b.mask).max() < PROB_TOL
            found += a.presence > 0.5 and (a.mask > 0.5).mean() > 0.05     # a real person, not two empty outputs
        assert found == len(cut)
        for img in images[:4]:
            sa, sb = cv.segment_all(img), lt.segment_all(img)
            assert sa.shape == img.shape[:2] and (sa > 0.5).mean() > 0.01
            assert np.abs(sa - sb).max() < PROB_TOL


@litert_only
def test_auto_takes_litert_where_it_imports(monkeypatch, caplog):
    monkeypatch.setattr(inference, "_said", set())
    with caplog.at_level(logging.INFO, logger="swarmcap.vision.inference"):
        assert inference.resolve_runtime("auto") == "litert"
        with PersonModels(threads=1) as m:
            assert m.runtime == "litert"
            assert isinstance(m._selfie, inference.LiteRTNetwork)
    said = [r for r in caplog.records if r.name == "swarmcap.vision.inference"]
    assert len(said) == 1 and said[0].levelno == logging.INFO and "LiteRT" in said[0].getMessage()


def test_without_litert_auto_falls_back_to_opencv(monkeypatch, caplog, real):
    _no_litert(monkeypatch)
    images, crops = real
    with caplog.at_level(logging.INFO, logger="swarmcap.vision.inference"):
        assert inference.resolve_runtime("auto") == "opencv"
        with PersonModels(threads=1, runtime="auto") as m:
            assert m.runtime == "opencv"
            out = m.landmarks([crops[0].cut(images[0])])[0]
            assert out.presence > 0.5
    said = [r.getMessage() for r in caplog.records if r.name == "swarmcap.vision.inference"]
    assert len(said) == 1 and "OpenCV" in said[0] and "does not import" in said[0]      # once, with why
    with pytest.raises(RuntimeError, match="ai-edge-litert"):
        PersonModels(threads=1, runtime="litert")


def test_the_runtime_setting():
    assert TrackerConfig().evidence.runtime == "auto"                       # tracker.toml's default
    assert TrackerConfig.from_tables({"evidence": {"runtime": "opencv"}}).evidence.runtime == "opencv"
    with pytest.raises(ValueError, match="evidence.runtime must be one of"):
        EvidenceConfig(runtime="tensorrt")
    with pytest.raises(ValueError, match="evidence.runtime must be one of"):
        inference.resolve_runtime("onnx")
    with pytest.raises(ValueError, match="network_threads must be an int"):
        PersonModels(threads=1, network_threads=0)


@pytest.mark.parametrize("runtime", ["opencv", pytest.param("litert", marks=litert_only)])
def test_networks_are_built_once_not_per_frame(monkeypatch, real, runtime):
    images, crops = real
    folder = bundled_recording("pose2sim_balancing")
    take = load_take(folder)
    pe = PersonEvidence(take.cameras, SCALE, default_body(), EvidenceConfig(kind="all", runtime=runtime))
    take.close()
    try:
        assert pe.models.runtime == runtime
        assert pe.models.workers == person_evidence.person_workers(4)

        def refuse(*args, **kwargs):
            raise AssertionError("a network was built in the per-frame path")

        monkeypatch.setattr(person, "load_network", refuse)
        monkeypatch.setattr(inference, "load_network", refuse)
        for k in range(len(FRAMES)):
            frame = pe.observe_crops(images[4 * k:4 * k + 4], crops[4 * k:4 * k + 4])
            assert frame.found.all()
    finally:
        pe.close()


def test_the_views_run_on_half_the_cores(monkeypatch):
    for cores, views, want in ((1, 4, 1), (2, 4, 1), (4, 4, 2), (16, 4, 4), (16, 2, 2)):
        monkeypatch.setattr(person_evidence.os, "sched_getaffinity", lambda pid, n=cores: set(range(n)), raising=False)
        assert person_evidence.person_workers(views) == want, (cores, views)
