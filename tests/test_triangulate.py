"""Multi-view triangulation against points projected through cv2.projectPoints."""
import numpy as np
import pytest

from swarmcap.world.triangulate import triangulate


def _points(rng, n=12):
    return rng.uniform([-600, -600, 100], [600, 600, 1800], size=(n, 3))


def test_exact_points_come_back(four_cameras):
    rng = np.random.default_rng(0)
    X = _points(rng)
    pix = four_cameras.project(X)                               # (V, J, 2), distortion included
    out = triangulate(four_cameras, pix, np.ones(pix.shape[:2]))
    assert np.max(np.linalg.norm(out.points - X, axis=1)) < 0.5
    assert np.all(out.used) and np.all(out.error < 0.05)


def test_noise_outlier_and_missing_views(four_cameras):
    rng = np.random.default_rng(1)
    X = _points(rng)
    pix = four_cameras.project(X) + rng.normal(0, 1.0, size=(4, len(X), 2))
    w = np.ones(pix.shape[:2])
    pix[2, 0] += (80.0, -60.0)           # one wrong landmark in one view
    w[1, 1] = w[3, 1] = 0.0              # point 1 seen in two views only
    w[:3, 2] = 0.0                       # point 2 seen in one view: not triangulated
    pix[0, 3] = np.nan                   # NaN pixels count as unseen
    out = triangulate(four_cameras, pix, w)
    err = np.linalg.norm(out.points - X, axis=1)
    assert not out.used[2, 0] and out.used[[0, 1, 3], 0].all()
    assert err[0] < 15.0
    assert np.isnan(out.points[2]).all() and not out.used[:, 2].any()
    assert out.used[:, 1].sum() == 2 and err[1] < 25.0
    assert not out.used[0, 3] and err[3] < 15.0
    ok = np.isfinite(err)
    assert np.median(err[ok]) < 10.0


def test_shapes_are_checked(four_cameras):
    with pytest.raises(ValueError, match=r"pixels must have shape \(V=4, J, 2\), got \(3, 5, 2\)"):
        triangulate(four_cameras, np.zeros((3, 5, 2)), np.ones((3, 5)))
    with pytest.raises(ValueError, match="weights must have shape"):
        triangulate(four_cameras, np.zeros((4, 5, 2)), np.ones((4, 4)))
