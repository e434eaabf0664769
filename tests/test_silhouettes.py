"""The per-frame body silhouettes (OpenCV drawing) against the per-pixel numpy reference."""
import numpy as np
import pytest

from swarmcap import LAYOUT, default_body
from swarmcap.fitness.oracle import render_silhouettes
from swarmcap.fitness.silhouettes import model_silhouettes
from swarmcap.lab.model_scenes import corner_cameras


@pytest.mark.parametrize("seed", range(4))
def test_model_silhouettes_agree_with_the_numpy_reference_up_to_their_outline(seed):
    import cv2

    cams = corner_cameras(480, 270)
    rng = np.random.default_rng(seed)
    pose = LAYOUT.clip(LAYOUT.rest + rng.normal(0, 0.25, LAYOUT.size) * (np.arange(LAYOUT.size) >= 3))
    pose[:3] = rng.uniform([-800, -800, 0], [800, 800, 0])
    body = default_body()
    got = model_silhouettes(cams, pose, body)
    ref = render_silhouettes(cams, pose, body) > 0
    assert got.shape == ref.shape == (4, 270, 480)
    for v in range(4):
        inter, union = (got[v] & ref[v]).sum(), (got[v] | ref[v]).sum()
        assert union > 500 and inter / union > 0.95, (v, inter / union)
        # they disagree on under 3 % of their pixels, and only near the reference's outline
        edge = cv2.morphologyEx(ref[v].astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((5, 5), np.uint8)) > 0
        assert (got[v] ^ ref[v]).sum() < 0.03 * union
        assert not (got[v] ^ ref[v])[~edge].any()


def test_a_pose_out_of_every_view_draws_nothing_and_a_moved_pose_moves():
    cams = corner_cameras(240, 135)
    body = default_body()
    far = LAYOUT.rest.copy()
    far[:3] = [1e6, 1e6, 0]
    assert not model_silhouettes(cams, far, body).any()
    a = model_silhouettes(cams, LAYOUT.rest, body)
    moved = LAYOUT.rest.copy()
    moved[0] += 300.0
    assert a.any() and not np.array_equal(a, model_silhouettes(cams, moved, body))
