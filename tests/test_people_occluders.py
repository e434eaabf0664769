"""The others' bodies in a person's views (swarmcap.track.occluders) against plain references."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from swarmcap.fitness.silhouettes import model_silhouettes
from swarmcap.lab.model_scenes import corner_cameras
from swarmcap.track.occluders import Occluders, body_views, explain, grown, pack_rows
from swarmcap.vision.observation import Observation, pack_bits
from swarmcap.world.body import default_body
from swarmcap.world.kinematics import forward_kinematics, rest_pose
from swarmcap.world.pose import JOINT_INDEX, LAYOUT


def reference_explain(observation, person, masks, depths, grow_px):
    """The per-view definition, step by step (dilations per view, ``with_hidden``)."""
    others = [j for j in masks if j != person]
    if not others:
        return observation
    V, H, W = observation.silhouette.shape
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * grow_px + 1, 2 * grow_px + 1))
    own = np.stack([cv2.dilate(m.astype(np.uint8), kernel) > 0 for m in masks[person]])
    hidden = np.zeros((V, H, W), bool)
    claimed = np.zeros((V, H, W), bool)
    for j in others:
        for v in range(V):
            if depths[j][v] < depths[person][v]:
                hidden[v] |= cv2.dilate(masks[j][v].astype(np.uint8), kernel) > 0
            else:
                claimed[v] |= masks[j][v] & ~own[v]
    sil = observation.silhouette.astype(bool) & ~claimed
    out = Observation.from_arrays(sil, observation.edge_distance, observation.cameras, observation.scale,
                                  observation.keypoints, observation.keypoint_weight)
    return out.with_hidden(hidden)


@pytest.mark.parametrize("width", [1, 31, 32, 33, 64, 100])
@pytest.mark.parametrize("dtype", [np.bool_, np.uint8, np.int32])
def test_pack_rows_packs_as_pack_bits(width, dtype):
    rng = np.random.default_rng(width)
    m = (rng.random((3, 7, width)) < 0.4).astype(dtype) * (2 if dtype == np.int32 else 1)
    got = pack_rows(m)
    assert got.dtype == np.uint32 and got.flags.c_contiguous
    np.testing.assert_array_equal(got, pack_bits(m))


@pytest.fixture(scope="module")
def people():
    """Cameras at 1/2 of 640x360, three bodies standing near each other (a row along x) and
    an observation: their union grown by 2 px, plus a blob nobody explains."""
    cams = corner_cameras(640, 360).scaled(0.5)
    body = default_body()
    rng = np.random.default_rng(3)
    poses = []
    for k in range(3):
        p = rest_pose(body).copy()
        p[0] += 350.0 * (k - 1)
        p[LAYOUT.index("shoulder_l_abd")] = 0.5 * k
        poses.append(LAYOUT.clip(p + rng.normal(size=LAYOUT.size) * 0.05))
    drawn = [body_views(cams, p, body) for p in poses]
    union = np.any([m for m, _ in drawn], axis=0)
    sil = grown(union, 2)
    sil[:, 5:20, 5:30] = True
    obs = Observation.from_arrays(sil, np.ones(sil.shape, np.float32), cams, 0.5)
    return cams, body, poses, drawn, obs


def test_body_views_are_the_silhouettes_and_pelvis_depths(people):
    cams, body, poses, drawn, _ = people
    kin = forward_kinematics(poses[1], body)
    masks, depths = drawn[1]
    np.testing.assert_array_equal(masks, model_silhouettes(cams, poses[1], body))
    np.testing.assert_array_equal(masks, model_silhouettes(cams, poses[1], body, kinematics=kin))
    pelvis = kin.joints[0, JOINT_INDEX["pelvis"]]
    np.testing.assert_allclose(depths, [c.to_camera(pelvis[None])[0, 2] for c in cams])
    assert masks.dtype == np.bool_ and masks.any(axis=(1, 2)).all()


@pytest.mark.parametrize("grow_px", [0, 1, 3])
def test_explain_is_the_reference_bit_for_bit(people, grow_px):
    cams, body, poses, drawn, obs = people
    for n in (2, 3):
        masks = {k: drawn[k][0] for k in range(n)}
        depths = {k: drawn[k][1] for k in range(n)}
        occ = Occluders(cams, grow_px)
        for k in range(n):
            occ.set(k, masks[k], depths[k])
        for person in range(n):
            want = reference_explain(obs, person, masks, depths, grow_px)
            for got in (occ.explain(obs, person), explain(obs, person, masks, depths, grow_px)):
                for name in ("silhouette", "silhouette_bits", "silhouette_area", "care_bits"):
                    a, b = getattr(got, name), getattr(want, name)
                    assert (a is None) == (b is None), name
                    if b is not None:
                        assert a.dtype == b.dtype, name
                        np.testing.assert_array_equal(a, b, err_msg=name)
                assert got.edge_distance is obs.edge_distance and got.cameras is obs.cameras
    # somebody is hidden somewhere, and somebody's pixels are claimed by another
    outs = [occ.explain(obs, k) for k in range(3)]
    assert any(o.care_bits is not None for o in outs)
    assert all((o.silhouette_area < obs.silhouette_area).any() for o in outs)


def test_explain_keeps_care_bits_already_there_and_alone_is_the_observation(people):
    cams, body, poses, drawn, obs = people
    occ = Occluders(cams, 1)
    occ.put(0, poses[0], body)
    assert occ.explain(obs, 0) is obs                      # nobody else drawn
    occ.put(1, poses[1], body)
    np.testing.assert_array_equal(occ.masks[1], drawn[1][0])
    before = np.zeros(obs.silhouette.shape, bool)
    before[:, :, :40] = True
    hid = obs.with_hidden(before)
    for k in (0, 1):
        got = occ.explain(hid, k)
        care = got.care if got.care_bits is not None else np.ones(before.shape, np.uint8)
        assert not care[before].any()                      # hidden before: hidden still
        assert not got.silhouette[before].any()
        np.testing.assert_array_equal(got.silhouette_area, got.silhouette.reshape(len(cams), -1).sum(axis=1))
