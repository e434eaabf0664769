"""The per-view person observation on real frames of the Pose2Sim balancing trial.

Crops come from Pose2Sim's reference joints (OpenPose, triangulated) projected into each
view at 1/4 scale (272 x 480); BlazePose's landmarks must land near those projections, its
mask must cover the person's skeleton and leave the rest of the crop (the bystander of cam01
included) out. Crop maps are checked against cv2.transform and against a cut image.
"""
import math

import cv2
import numpy as np
import pytest

from swarmcap.mocap.keypoints import read_keypoints
from swarmcap.vision.crops import CROP_SIDE, Crop
from swarmcap.vision.person import LANDMARK_OF_JOINT, PersonModels, PersonView, observe_person
from swarmcap.world.pose import JOINT_INDEX
from swarmcap.world.recordings import bundled_recording
from swarmcap.world.take import load_take

SCALE = 0.25
FRAMES = (0, 30)
LIMBS = tuple(LANDMARK_OF_JOINT)
#: Pixel tolerances at 1/4 scale (bench.person: median 4-5 px, 90th percentile about 12 px over frames 0-49;
#: the back views' right side is off by more, against a reference triangulated from OpenPose).
MEDIAN_TOL_PX = 7.0          # all views and joints together
VIEW_MEDIAN_TOL_PX = 12.0    # the median of one view
P90_TOL_PX = 20.0
BONES = (("shoulder_l", "elbow_l"), ("elbow_l", "wrist_l"), ("shoulder_r", "elbow_r"), ("elbow_r", "wrist_r"),
         ("hip_l", "knee_l"), ("knee_l", "ankle_l"), ("hip_r", "knee_r"), ("knee_r", "ankle_r"),
         ("neck", "head_top"))


@pytest.fixture(scope="module")
def models():
    with PersonModels(threads=2) as m:
        yield m


@pytest.fixture(scope="module")
def frames():
    """{frame: (images [4 x (480, 272, 3)], joints (4, 15, 2) px)} at 1/4 scale."""
    folder = bundled_recording("pose2sim_balancing")
    take = load_take(folder)
    reference = read_keypoints(folder / "reference_frames_0-49.trc", take.cameras).as_model_joints()
    cams = take.cameras.scaled(SCALE)
    out = {}
    for f in FRAMES:
        imgs = []
        for cam, img in zip(cams, take.images(f, scale=SCALE)):
            w, h = cam.size
            imgs.append(img if img.shape[:2] == (h, w) else cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA))
        out[f] = (imgs, cams.project(reference[f]))
    take.close()
    return out


def crops_of(joints):
    hips, shoulders = [JOINT_INDEX["hip_l"], JOINT_INDEX["hip_r"]], [JOINT_INDEX["shoulder_l"], JOINT_INDEX["shoulder_r"]]
    return [Crop.from_joints(j[hips], j[shoulders]) for j in joints]


@pytest.fixture(scope="module")
def observed(frames, models):
    return {f: observe_person(imgs, crops_of(joints), models) for f, (imgs, joints) in frames.items()}


def test_landmarks_land_on_the_reference_joints(frames, observed):
    errors = []
    for f, (imgs, joints) in frames.items():
        for v, pv in enumerate(observed[f]):
            assert pv.ok, f"frame {f} view {v}: {pv.reason}"
            assert pv.reason == "" and pv.presence > 0.9
            assert pv.landmarks.shape == (33, 2) and pv.landmarks.dtype == np.float64
            assert pv.visibility.shape == (33,) and np.all((pv.visibility >= 0) & (pv.visibility <= 1))
            e = [np.hypot(*(pv.joints()[j] - joints[v, JOINT_INDEX[j]])) for j in LIMBS]
            assert np.median(e) < VIEW_MEDIAN_TOL_PX, f"frame {f} view {v}: offsets {np.round(e, 1)} px"
            errors += e
            assert pv.ms > 0
    assert np.median(errors) < MEDIAN_TOL_PX, np.round(np.sort(errors), 1)
    assert np.percentile(errors, 90) < P90_TOL_PX, np.round(np.sort(errors), 1)


def skeleton_image(joints, shape, width):
    """An independent person region: the reference skeleton drawn thick, the torso filled."""
    img = np.zeros(shape[:2], np.uint8)
    P = {n: joints[i] for n, i in JOINT_INDEX.items()}
    torso = np.array([P["shoulder_l"], P["shoulder_r"], P["hip_r"], P["hip_l"]])
    cv2.fillConvexPoly(img, np.round(torso).astype(np.int32), 1)
    for a, b in BONES:
        cv2.line(img, tuple(int(round(x)) for x in P[a]), tuple(int(round(x)) for x in P[b]), 1, int(width))
    return img.astype(bool)


def test_mask_covers_the_person_and_not_the_rest(frames, observed, models):
    for f, (imgs, joints) in frames.items():
        for v, pv in enumerate(observed[f]):
            m = pv.mask
            assert m.shape == imgs[v].shape[:2] and m.dtype == np.float32 and 0 <= m.min() and m.max() <= 1
            size = pv.crop.size
            bones = skeleton_image(joints[v], m.shape, max(2, round(0.04 * size)))
            body = m > 0.5
            covered = body[bones].mean()
            assert covered > 0.8, f"frame {f} view {v}: mask covers {covered:.0%} of the thin skeleton"
            near = cv2.dilate(skeleton_image(joints[v], m.shape, round(0.12 * size)).astype(np.uint8),
                              np.ones((3, 3), np.uint8), iterations=max(1, round(0.05 * size))).astype(bool)
            inside_crop = pv.crop.paste(np.ones((CROP_SIDE, CROP_SIDE), np.float32), m.shape) > 0.99
            far = inside_crop & ~near
            assert far.sum() > 0.2 * inside_crop.sum()
            assert body[far].mean() < 0.02, f"frame {f} view {v}: {body[far].mean():.1%} of the far background masked"
            assert m[~inside_crop].max() < 0.05     # zero outside the crop (up to the bilinear border)
            wide = skeleton_image(joints[v], m.shape, round(0.07 * size))   # limbs about a 14th of the crop wide
            iou = (body & wide).sum() / (body | wide).sum()
            assert iou > 0.5, f"frame {f} view {v}: IoU {iou:.2f} with the thick reference skeleton"


#: The bystander of cam01, standing still (seen in the frame): x, y box at 1/4 scale.
BYSTANDER_CAM01 = (0, 70, 36, 190)


def test_bystander_is_left_out_of_the_persons_mask(frames, observed, models):
    """cam01 shows a second person standing in the background, inside the subject's crop;
    BlazePose's mask is of the subject alone. The selfie mask covers the subject."""
    imgs, joints = frames[0]
    pv = observed[0][0]
    x0, y0, x1, y1 = BYSTANDER_CAM01
    box = np.zeros(pv.mask.shape, bool)
    box[y0:y1, x0:x1] = True
    inside_crop = pv.crop.paste(np.ones((CROP_SIDE, CROP_SIDE), np.float32), pv.mask.shape) > 0.99
    assert (box & inside_crop).sum() > 0.5 * box.sum(), "the bystander should be inside the subject's crop"
    assert pv.mask[box].max() < 0.5 and pv.mask[box].mean() < 0.02
    everyone = models.segment_all(imgs[0])
    assert everyone.shape == imgs[0].shape[:2] and everyone.dtype == np.float32
    assert 0 <= everyone.min() and everyone.max() <= 1
    bones = skeleton_image(joints[0], everyone.shape, max(2, round(0.04 * pv.crop.size)))
    assert (everyone[bones] > 0.5).mean() > 0.7
    far = np.ones(everyone.shape, bool)
    far[:, 60:230] = False        # the subject and the treadmill's middle
    assert (everyone[far] > 0.5).mean() < 0.05


def test_a_crop_off_the_person_is_not_ok(frames, models):
    imgs, joints = frames[0]
    h, w = imgs[2].shape[:2]
    floor = Crop(centre=np.array([60.0, h - 50.0]), angle=0.0, size=90.0)        # treadmill and mats, nobody
    gone = Crop(centre=np.array([-400.0, -400.0]), angle=0.3, size=200.0)
    views = observe_person([imgs[2], imgs[2], imgs[2]], [floor, gone, None], models)
    assert not views[0].ok and views[0].reason.startswith("low presence"), views[0].reason
    assert views[0].presence < 0.5
    assert not views[1].ok and views[1].reason.startswith("out of frame"), views[1].reason
    assert not views[2].ok and views[2].reason == "no crop" and views[2].crop is None
    for pv in views:
        assert np.all(np.isnan(pv.landmarks)) and not pv.visibility.any() and not pv.mask.any()
        assert pv.mask.shape == (h, w)


def test_crop_maps_round_trip_against_cv2():
    rng = np.random.default_rng(3)
    for _ in range(20):
        crop = Crop(centre=rng.uniform(0, 500, 2), angle=rng.uniform(-math.pi, math.pi), size=rng.uniform(40, 600))
        p = rng.uniform(-100, 600, (50, 2))
        q = crop.image_to_crop(p)
        ref = cv2.transform(p[None], crop.to_crop_matrix())[0]
        np.testing.assert_allclose(q, ref, atol=1e-9)
        np.testing.assert_allclose(crop.crop_to_image(q), p, atol=1e-8)
        np.testing.assert_allclose(cv2.transform(q[None], crop.to_image_matrix())[0], p, atol=1e-8)
        np.testing.assert_allclose(crop.image_to_crop(crop.centre), [[(CROP_SIDE - 1) / 2] * 2], atol=1e-9)
        cv = cv2.getRotationMatrix2D(tuple(crop.centre), math.degrees(crop.angle), CROP_SIDE / crop.size)
        cv[:, 2] += (CROP_SIDE - 1) / 2 - crop.centre     # OpenCV's rotation (float32 centre), then centred
        np.testing.assert_allclose(crop.to_crop_matrix(), cv, atol=1e-3)
        # a crop side is `size` image px
        a, b = crop.crop_to_image(np.array([[0.0, 0.0], [CROP_SIDE, 0.0]]))
        assert np.hypot(*(b - a)) == pytest.approx(crop.size)


def test_cut_puts_a_pixel_where_the_map_says():
    img = np.zeros((300, 400, 3), np.uint8)
    spot = np.array([250.0, 90.0])
    cv2.circle(img, (250, 90), 3, (255, 255, 255), -1)
    crop = Crop(centre=np.array([200.0, 150.0]), angle=0.6, size=200.0)
    cut = crop.cut(img)
    ys, xs = np.nonzero(cut[..., 0] > 128)
    np.testing.assert_allclose([xs.mean(), ys.mean()], crop.image_to_crop(spot)[0], atol=1.0)
    back = crop.paste(cut[..., 0].astype(np.float32), img.shape)
    ys, xs = np.nonzero(back > 128)
    np.testing.assert_allclose([xs.mean(), ys.mean()], spot, atol=1.0)


def test_from_joints_makes_the_torso_upright():
    hips = np.array([[100.0, 300.0], [140.0, 300.0]])           # mid-hip (120, 300)
    shoulders = np.array([[160.0, 200.0], [200.0, 200.0]])      # mid-shoulder (180, 200): leaning right
    crop = Crop.from_joints(hips, shoulders, factor=5.0)
    assert crop.angle > 0
    h, s = crop.image_to_crop(np.array([[120.0, 300.0], [180.0, 200.0]]))
    assert s[0] == pytest.approx(h[0], abs=1e-9) and s[1] < h[1]
    np.testing.assert_allclose(crop.centre, [120, 300])
    assert crop.size == pytest.approx(5.0 * math.hypot(60, 100))
    up = Crop.from_box(10, 20, 110, 320)
    assert up.angle == 0 and up.size == pytest.approx(1.25 * 300) and np.allclose(up.centre, [60, 170])
    half = crop.scaled(0.5)
    np.testing.assert_allclose(half.image_to_crop((np.array([[150.0, 250.0]]) + 0.5) * 0.5 - 0.5),
                               crop.image_to_crop(np.array([[150.0, 250.0]])), atol=1e-9)


def test_bad_input_is_refused_with_the_shape(models):
    img = np.zeros((100, 80, 3), np.uint8)
    crop = Crop.from_box(10, 10, 70, 90)
    with pytest.raises(ValueError, match=r"\(100, 80\).*float32"):
        observe_person([img.astype(np.float32)[..., 0]], [crop], models)
    with pytest.raises(ValueError, match=r"shape \(100, 80, 4\)"):
        observe_person([np.zeros((100, 80, 4), np.uint8)], [crop], models)
    with pytest.raises(ValueError, match="2 images but 1 crops"):
        observe_person([img, img], [crop], models)
    with pytest.raises(TypeError, match="Crop or None, got tuple"):
        observe_person([img], [(1, 2, 3)], models)
    with pytest.raises(ValueError, match=r"\(256, 256, 3\), got shape \(100, 80, 3\)"):
        models.landmarks([img])
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        Crop(centre=np.zeros(3), angle=0.0, size=10.0)
    with pytest.raises(ValueError, match="size"):
        Crop(centre=np.zeros(2), angle=0.0, size=0.0)
    with pytest.raises(ValueError, match=r"\(2, 2\).*\(3, 2\)"):
        Crop.from_joints(np.zeros((3, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="apart"):
        Crop.from_joints(np.zeros((2, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="x1 > x0"):
        Crop.from_box(5, 5, 5, 10)
    with pytest.raises(FileNotFoundError, match="missing"):
        PersonModels(threads=1, model_dir="/nonexistent")
    with pytest.raises(ValueError, match="threads must be an int >= 1, got 0"):
        PersonModels(threads=0)
    assert isinstance(PersonView.failed("no crop", None, img.shape), PersonView)


def test_mirror_swaps_left_and_right(observed):
    from swarmcap.vision.person import LANDMARK_NAMES, MIRROR_INDEX

    for i, j in enumerate(MIRROR_INDEX):
        a, b = LANDMARK_NAMES[i], LANDMARK_NAMES[j]
        assert a == b if "left" not in a and "right" not in a else b == a.replace("left", "T").replace("right", "left").replace("T", "right")
    pv = observed[0][0]
    m = pv.mirrored()
    np.testing.assert_array_equal(m.landmarks[11], pv.landmarks[12])
    np.testing.assert_array_equal(m.mirrored().landmarks, pv.landmarks)
