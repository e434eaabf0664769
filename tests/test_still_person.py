"""A person standing still beside one who moves, on a take without plates (as real
recordings come): the plates learned from it must leave out everyone the cameras see,
not only the people who move (``[background] person_masks``)."""
from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from swarmcap.lab.synth import make_take
from swarmcap.mocap import bundled
from swarmcap.runs.people_take import count_people
from swarmcap.runs.prepare import learn_plates
from swarmcap.track.config import TrackerConfig
from swarmcap.vision.evidence import EvidenceConfig
from swarmcap.vision.preprocess import Preprocessor
from swarmcap.world.pose import JOINT_NAMES
from swarmcap.world.take import load_take

FRAME = 10


@pytest.fixture(scope="module")
def still_take(tmp_path_factory) -> Path:
    """24 frames at 480x270: person 0 walks, person 1 holds one pose throughout; no plates,
    no start joints (so the people are counted from the views)."""
    out = make_take(bundled("cmu_02_01/02_01.amc"), tmp_path_factory.mktemp("still") / "take", frames=24,
                    path="straight", scale=0.25, seed=3, progress=False, people=2, still=(1,), plates=False)
    for init in out.rglob("init.csv"):
        init.unlink()
    return out


def _config(method: str) -> TrackerConfig:
    cfg = TrackerConfig().with_(scale=1.0)
    return cfg.with_(background=replace(cfg.background, person_masks=method, samples=12),
                     people=replace(cfg.people, count=0))


def _truth(take_dir: Path, sub: str, cams) -> list[np.ndarray]:
    return [cv2.imread(str(take_dir / sub / c.name / f"{FRAME:06d}.png"), cv2.IMREAD_GRAYSCALE) > 127 for c in cams]


@pytest.mark.parametrize("method", ["segmenter", "model"])
def test_the_still_person_stays_in_the_silhouettes_only_when_the_segmenter_masks_the_samples(still_take, method):
    take = load_take(still_take)
    learned = learn_plates(take, _config(method), cache=False)
    assert learned.report["person_masks"] == method
    with Preprocessor(take.cameras, scale=1.0, backgrounds=learned.plates, evidence=EvidenceConfig(kind="background"),
                      always_foreground=learned.always) as pre:
        sil = pre.observe(take.images(FRAME, scale=1.0)).silhouette.astype(bool)
    still = _truth(still_take, "people/person1/truth_masks", take.cameras)
    mover = _truth(still_take, "truth_masks", take.cameras)
    covered = [float(s[m].mean()) for s, m in zip(sil, still)]
    if method == "segmenter":
        # the segmenter saw them in every sample: their pixels count as foreground
        assert min(covered) > 0.85, covered
        assert min(float(s[m].mean()) for s, m in zip(sil, mover)) > 0.85
        assert max(float(s[~(a | b)].mean()) for s, a, b in zip(sil, still, mover)) < 0.08
        # the segmenter sees someone in every view; at 2 % of a view each, these two are not
        # told apart (so the count of people comes from the hull: test_the_still_person_is_counted)
        assert set(learned.report["people_seen"]) == {c.name for c in take.cameras}
        assert min(learned.report["people_seen"].values()) >= 1, learned.report["people_seen"]
    else:
        # the hull passes see only what moved: the still person is part of the plates
        assert max(covered) < 0.3, covered


def test_the_still_person_is_counted(still_take):
    take = load_take(still_take)
    n, how = count_people(take, _config("segmenter"))
    assert n == 2 and how["counts"] == [2] * len(how["counts"]), how
    n_hull, _ = count_people(take, _config("model"))
    assert n_hull == 1          # what the plates of the hull passes alone give


def test_person_masks_is_checked():
    from swarmcap.vision.background import BackgroundConfig

    with pytest.raises(ValueError, match="person_masks"):
        BackgroundConfig(person_masks="hull")


@pytest.fixture(scope="module")
def still_alone(tmp_path_factory) -> Path:
    """The still person of ``still_take`` alone: one person holding a pose in view from
    the first frame to the last, as when a live stream opens on someone already there."""
    return make_take(bundled("cmu_02_01/02_01.amc"), tmp_path_factory.mktemp("still") / "alone", frames=16,
                     path="straight", scale=0.25, seed=3, progress=False, people=2, still=(1,), alone=1,
                     plates=False)


@pytest.mark.parametrize("method", ["segmenter", "model"])
def test_a_live_start_finds_a_person_already_standing_there(still_alone, tmp_path, method):
    from swarmcap.evaluate.metrics import limb_errors
    from swarmcap.live.start import find_now, learn_start

    take = load_take(still_alone)
    config = _config(method).with_(evidence=EvidenceConfig(kind="all"))
    window = [take.images(i, scale=1.0) for i in range(take.frame_count)]
    ls = learn_start(take.cameras, window, config, take.fps, tmp_path / "live")
    pose, body, how = find_now(ls.tracker, window[-1], None)
    ls.tracker.close()
    if method == "model":
        # the hull plates hold the person: nobody is seen, and no pose comes, ever
        assert pose is None, how
        return
    assert pose is not None, how
    from swarmcap.world.kinematics import forward_kinematics

    joints = forward_kinematics(pose[None], body).joints
    truth = take.ground_truth.as_model_joints()[-1:]
    # found where they stand (the pelvis), in a pose near theirs: a one-frame start, which
    # the tracking then refines
    pelvis = JOINT_NAMES.index("pelvis")
    assert np.linalg.norm(joints[0, pelvis] - truth[0, pelvis]) < 100
    assert float(limb_errors(joints, truth).mean()) < 150
