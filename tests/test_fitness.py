"""The OpenCL fitness against the independent numpy oracle, on PoCL."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from swarmcap.lab.model_scenes import corner_cameras
from swarmcap.world.body import default_body
from swarmcap.world.cameras import CameraGroup
from swarmcap.fitness.host import Fitness, FitnessConfig, FitnessTerms
from swarmcap.fitness.oracle import (cone_mask, oracle_terms, render_silhouettes, tangent_points)
from swarmcap.world.kinematics import forward_kinematics, rest_pose
from swarmcap.vision.observation import Observation
from swarmcap.world.pose import LAYOUT

BODY = default_body()
SIGMA = np.r_[[100.0, 100.0, 50.0], np.full(LAYOUT.size - 3, 0.15)]


def edge_distance(images: np.ndarray) -> np.ndarray:
    """Distance transform ``(V, H, W)`` of the Canny edges of uint8 images ``(V, H, W)``."""
    return np.stack([cv2.distanceTransform(255 - cv2.Canny(im, 50, 150), cv2.DIST_L2, 3) for im in images])


def random_poses(center: np.ndarray, n: int, seed: int, scale: float = 1.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return LAYOUT.clip(center + rng.normal(size=(n, LAYOUT.size)) * SIGMA * scale)


@pytest.fixture(scope="module")
def synthetic():
    """Cameras (640x360 full size), a known pose and an observation at 1/2 scale whose
    silhouette is the rendered one dilated and with holes punched in it."""
    cams = corner_cameras(640, 360)
    pose = rest_pose(BODY)
    pose[LAYOUT.index("shoulder_l_abd")] = 0.6
    pose[LAYOUT.index("elbow_r")] = 1.0
    pose[LAYOUT.index("hip_l_flex")] = 0.4
    scaled = cams.scaled(0.5)
    sil = render_silhouettes(scaled, pose, BODY)
    rng = np.random.default_rng(3)
    out = []
    for s in sil:
        s = cv2.dilate(s, np.ones((3, 3), np.uint8))
        ys, xs = np.nonzero(s)
        for j in rng.choice(len(xs), 12, replace=False):
            s[max(ys[j] - 2, 0):ys[j] + 2, max(xs[j] - 2, 0):xs[j] + 2] = 0
        out.append(s)
    sil = np.stack(out)
    obs = Observation.from_arrays(sil, edge_distance(sil * 255), scaled, 0.5)
    return cams, pose, obs


def _triangulate(cameras: CameraGroup, pixels: np.ndarray) -> np.ndarray:
    rows = []
    for cam, uv in zip(cameras, pixels):
        xy = cv2.undistortPoints(uv.reshape(1, 1, 2), cam.matrix, cam.dist).reshape(2)
        P = np.hstack([cam.rotation, cam.tvec[:, None]])
        rows += [xy[0] * P[2] - P[0], xy[1] * P[2] - P[1]]
    _, _, vt = np.linalg.svd(np.array(rows))
    return vt[-1, :3] / vt[-1, 3]


@pytest.fixture(scope="module")
def parsec():
    """The real PARSEC sequenceB frame 0 at 1/2 scale (320x240) and a pose at the
    subject (its root at the triangulated silhouette centroid)."""
    import swarmcap
    from swarmcap.world.take import bundled_parsec

    take = swarmcap.load_take(bundled_parsec())
    cams = take.cameras
    masks = np.stack(take.masks(0))
    images = np.stack([im if im.ndim == 2 else cv2.cvtColor(im, cv2.COLOR_BGR2GRAY) for im in take.images(0)])
    sil = np.stack([cv2.resize(m, (320, 240), interpolation=cv2.INTER_AREA) >= 128 for m in masks]).astype(np.uint8)
    gray = np.stack([cv2.resize(im, (320, 240), interpolation=cv2.INTER_AREA) for im in images])
    obs = Observation.from_arrays(sil, edge_distance(gray), cams.scaled(0.5), 0.5)
    cents = np.array([np.argwhere(m > 0).mean(axis=0)[::-1] for m in masks])
    pose = rest_pose(BODY)
    pose[0:3] = _triangulate(cams, cents)
    return cams, pose, obs


@pytest.fixture(scope="module")
def fit_synthetic(synthetic):
    return Fitness(synthetic[0], BODY)


@pytest.fixture(scope="module")
def fit_parsec(parsec, fit_synthetic):
    return Fitness(parsec[0], BODY)


# ---------------------------------------------------------------- geometry

def test_kinematics_kernel_matches_numpy(fit_synthetic):
    rng = np.random.default_rng(0)
    poses = rng.uniform(LAYOUT.lower, LAYOUT.upper, size=(40, LAYOUT.size))
    poses[:, :3] = rng.normal(0, 2000, (40, 3))
    poses[:, 3] = rng.uniform(-50, 50, 40)            # yaw far outside [-pi, pi]
    got = fit_synthetic.kinematics(poses)
    want = forward_kinematics(poses, BODY).cones
    assert got.shape == (40, 11, 2, 3)
    np.testing.assert_allclose(got, want, atol=0.05)   # mm, float32 on the device


@pytest.mark.parametrize("scene", ["synthetic", "parsec"])
def test_projection_matches_cv2(scene, request):
    cams, pose, obs = request.getfixturevalue(scene)
    fit = request.getfixturevalue(f"fit_{scene}")
    poses = random_poses(pose, 30, seed=1)
    centres, radii, front = fit.project(obs, poses)
    kin = forward_kinematics(poses, BODY)
    pts = kin.cones.reshape(-1, 3)
    r_mm = np.tile(kin.radii.ravel(), len(poses))
    for v, cam in enumerate(obs.cameras):
        want = cam.project(pts).reshape(len(poses), 22, 2)
        np.testing.assert_allclose(centres[:, v], want, atol=1e-3)
        z = cam.to_camera(pts)[:, 2]
        f = 0.5 * (cam.matrix[0, 0] + cam.matrix[1, 1])
        np.testing.assert_allclose(radii[:, v].ravel(), f * r_mm / z, rtol=1e-5, atol=1e-4)
    assert front.all()


# ---------------------------------------------------------------- the oracle itself

def test_oracle_hull_is_union_of_interpolated_discs():
    """The oracle's coverage test (discs + tangent quadrilateral) against the
    definition of the hull of two discs: the union of discs with linearly
    interpolated centres and radii."""
    rng = np.random.default_rng(5)
    Y, X = np.mgrid[0:80, 0:80].astype(float)
    t = np.linspace(0, 1, 801)
    for _ in range(12):
        c1, c2 = rng.uniform(15, 65, 2), rng.uniform(15, 65, 2)
        r1, r2 = rng.uniform(1, 15, 2)
        mask = cone_mask(c1, r1, c2, r2, X, Y)
        ct = c1[None] + (c2 - c1)[None] * t[:, None]
        rt = r1 + (r2 - r1) * t
        g = np.min(np.hypot(X[..., None] - ct[:, 0], Y[..., None] - ct[:, 1]) - rt, axis=-1)
        disagree = mask != (g <= 0)
        assert np.all(np.abs(g[disagree]) < 0.05), "mismatch away from the outline"
        assert mask.sum() > 0
    # one disc inside the other: the hull is the larger disc, no tangents
    assert tangent_points((40, 40), 10, (42, 40), 3) is None
    big = cone_mask((40, 40), 10, (42, 40), 3, X, Y)
    np.testing.assert_array_equal(big, np.hypot(X - 40, Y - 40) <= 10)


# ---------------------------------------------------------------- kernels vs oracle

def _compare(fit, obs, poses, config=None):
    scores, terms = fit.evaluate(obs, poses, terms=True)
    ref = oracle_terms(obs, obs.cameras, poses, BODY, config or fit.config)
    A, I = ref["model_area"], ref["intersection"]
    # coverage differs only on pixel centres within float32 rounding of an outline
    bound = 2 + 2e-3 * A
    assert np.all(np.abs(terms.model_area - A) <= bound), np.abs(terms.model_area - A).max()
    assert np.all(np.abs(terms.intersection - I) <= bound), np.abs(terms.intersection - I).max()
    np.testing.assert_allclose(terms.edge, ref["edge"], atol=2e-4)
    np.testing.assert_array_equal(terms.valid, ref["valid"])
    np.testing.assert_allclose(scores, ref["scores"], atol=1e-3)
    return scores, terms, ref


@pytest.mark.parametrize("scene", ["synthetic", "parsec"])
def test_terms_match_oracle(scene, request):
    cams, pose, obs = request.getfixturevalue(scene)
    fit = request.getfixturevalue(f"fit_{scene}")
    poses = random_poses(pose, 24, seed=2, scale=1.5)
    scores, terms, ref = _compare(fit, obs, poses)
    assert isinstance(terms, FitnessTerms) and terms.model_area.shape == (24, 4)
    assert scores.dtype == np.float64 and scores.shape == (24,)
    assert (ref["model_area"] > 0).all() and (ref["intersection"] > 0).any()
    # the formula, recomputed from the returned terms
    o = terms.intersection / np.maximum(terms.model_area, 1)
    c = terms.intersection / np.maximum(obs.silhouette_area[None].astype(float), 1)
    f1, f2 = ((o + c) / 2).mean(1), terms.edge.mean(1)
    np.testing.assert_allclose(scores, 1 - f1 ** fit.config.w1 * f2 ** fit.config.w2, atol=1e-12)


def test_end_on_cones_and_other_config(synthetic):
    """A pose seen from above (cones nearly end-on: one disc inside the other) and a
    config with other weights / sample counts still match the oracle."""
    cams, pose, obs = synthetic
    config = FitnessConfig(w1=0.7, w2=1.3, d_max=6.0, samples=3)
    fit = Fitness(cams, BODY, config=config)
    poses = random_poses(pose, 6, seed=4)
    poses[:3, 4] = 0.6                                 # pitched
    poses[3:, LAYOUT.index("shoulder_l_flex")] = 1.5    # arm pointing at a camera-ish direction
    _compare(fit, obs, poses, config)


# ---------------------------------------------------------------- the landscape

def test_true_pose_scores_best_and_grows_with_perturbation(fit_synthetic, synthetic):
    cams, pose, obs = synthetic
    s_true = fit_synthetic.evaluate(obs, pose)[0]
    assert 0.0 < s_true < 0.5                          # holes and dilation: not a trivial 0
    means = []
    for k, scale in enumerate((0.1, 0.25, 0.5, 1.0, 2.0)):
        s = fit_synthetic.evaluate(obs, random_poses(pose, 200, seed=10 + k, scale=scale))
        assert s_true < s.mean()
        if scale >= 0.25:
            assert s_true < s.min()
        means.append(s.mean())
    assert np.all(np.diff(means) > 0), means


# ---------------------------------------------------------------- robustness and API

def test_behind_and_too_near_camera_is_worst_case(fit_synthetic, synthetic):
    cams, pose, obs = synthetic
    cam = obs.cameras[0]
    ahead = cam.rotation.T @ np.array([0.0, 0.0, 1.0])  # camera 0's viewing direction (world)
    poses = np.repeat(pose[None], 4, axis=0)
    poses[1, :3] = cam.center - 800 * ahead             # behind camera 0
    poses[2, :3] = cam.center + 50 * ahead              # straddling camera 0's near plane
    poses[3, :3] = (0.0, 0.0, 1e6)                      # 1 km up: behind every (downward-looking) camera
    scores, terms = fit_synthetic.evaluate(obs, poses, terms=True)
    assert np.all(np.isfinite(scores))
    assert terms.valid[0].all()
    assert not terms.valid[1, 0] and not terms.valid[2, 0]
    for i in (1, 2):
        assert terms.model_area[i, 0] == 0 and terms.edge[i, 0] == 0 and terms.overlap[i, 0] == 0
    assert scores[1] > scores[0] and scores[2] > scores[0]
    ref = oracle_terms(obs, obs.cameras, poses, BODY, fit_synthetic.config)
    np.testing.assert_array_equal(terms.valid, ref["valid"])
    np.testing.assert_allclose(scores, ref["scores"], atol=1e-3)
    # all views spoilt: every view invalid and the worst score, exactly 1
    assert all((c.rotation.T @ [0.0, 0.0, 1.0])[2] < 0 for c in obs.cameras)   # the premise: all look down
    assert not terms.valid[3].any()
    assert scores[3] == 1.0


def test_inputs_are_validated(fit_synthetic, synthetic):
    cams, pose, obs = synthetic
    with pytest.raises(ValueError, match=r"\(5, 26\)"):
        fit_synthetic.evaluate(obs, np.zeros((5, 26)))
    with pytest.raises(ValueError, match=r"\(2, 3, 27\)"):
        fit_synthetic.evaluate(obs, np.zeros((2, 3, 27)))
    bad = np.repeat(pose[None], 2, 0)
    bad[1, 5] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        fit_synthetic.evaluate(obs, bad)
    two = Observation.from_arrays(obs.silhouette[:2], obs.edge_distance[:2], CameraGroup(obs.cameras.cameras[:2]), 0.5)
    with pytest.raises(ValueError, match="4 cameras for an observation with 2 views"):
        fit_synthetic.evaluate(two, pose)
    with pytest.raises(TypeError):
        fit_synthetic.evaluate("not an observation", pose)
    assert fit_synthetic.evaluate(obs, np.zeros((0, 27))).shape == (0,)
    with pytest.raises(ValueError, match="samples"):
        FitnessConfig(samples=0)
    with pytest.raises(ValueError, match="d_max"):
        FitnessConfig(d_max=-1.0)


def test_single_pose_scores_like_in_a_batch_and_buffers_are_kept(fit_synthetic, synthetic):
    cams, pose, obs = synthetic
    poses = random_poses(pose, 300, seed=7)
    all_scores = fit_synthetic.evaluate(obs, poses)
    sil_buf, pose_buf, cap = fit_synthetic._sil_buf, fit_synthetic._pose_buf, fit_synthetic._capacity
    assert cap >= 300
    fit_synthetic.evaluate(obs, poses[:10])                      # smaller batch, same observation:
    fit_synthetic.evaluate(obs, poses)                           # no re-upload, no new buffers
    assert fit_synthetic._sil_buf is sil_buf and fit_synthetic._pose_buf is pose_buf
    assert fit_synthetic._capacity == cap
    fit_synthetic.evaluate(obs, np.repeat(poses, 2 * cap // 300 + 1, axis=0))   # more than fits: grown
    assert fit_synthetic._capacity > cap and fit_synthetic._pose_buf is not pose_buf
    one = fit_synthetic.evaluate(obs, poses[137])
    assert one.shape == (1,) and one[0] == all_scores[137]
    np.testing.assert_array_equal(fit_synthetic.evaluate(obs, poses[:50]), all_scores[:50])


def test_observation_scale_without_matching_cameras(synthetic):
    """Cameras are scaled from the full-size group when the observation's are absent
    or of another size; a wrong scale is an error naming the sizes."""
    cams, pose, obs = synthetic
    fit = Fitness(cams, BODY)
    plain = Observation(obs.silhouette, obs.silhouette_bits, obs.silhouette_area, obs.edge_distance, None, 0.5)
    np.testing.assert_allclose(fit.evaluate(plain, pose), fit.evaluate(obs, pose), atol=1e-6)
    wrong = Observation(obs.silhouette, obs.silhouette_bits, obs.silhouette_area, obs.edge_distance, None, 0.25)
    with pytest.raises(ValueError, match="320x180"):
        fit.evaluate(wrong, pose)


def test_portable_build_without_clang_builtins(synthetic, fit_synthetic):
    """The kernels build with the portable OpenCL C fallbacks of common.h
    (``SC_PORTABLE``: no clang builtins) and give the same scores."""
    cams, pose, obs = synthetic
    fit = Fitness(cams, BODY, build_options=("-DSC_PORTABLE",))
    poses = random_poses(pose, 16, seed=9)
    np.testing.assert_allclose(fit.evaluate(obs, poses), fit_synthetic.evaluate(obs, poses), atol=1e-6)


def test_avx2_build_scores_like_the_default(synthetic, fit_synthetic, monkeypatch):
    """``SWARMCAP_AVX512=0`` (the AVX2 / generic code of raster.cl, what a CPU without
    AVX-512 runs) gives the same scores as the default build."""
    cams, pose, obs = synthetic
    monkeypatch.setenv("SWARMCAP_AVX512", "0")
    fit = Fitness(cams, BODY)
    poses = random_poses(pose, 16, seed=11, scale=1.5)
    a, ta = fit.evaluate(obs, poses, terms=True)
    b, tb = fit_synthetic.evaluate(obs, poses, terms=True)
    np.testing.assert_allclose(a, b, atol=1e-6)
    assert np.abs(ta.model_area - tb.model_area).max() <= 2


def test_portable_build_from_a_fresh_kernel_cache(tmp_path):
    """The portable build compiles from an empty PoCL cache without aborting the process
    (PoCL 3.0 used to abort on 16-wide convert_* there); run in a child process."""
    import os
    import subprocess
    import sys

    code = ("import numpy as np\n"
            "from swarmcap.lab.model_scenes import corner_cameras\n"
            "from swarmcap.fitness import Fitness\n"
            "from swarmcap.world.kinematics import rest_pose\n"
            "from swarmcap.lab.model_scenes import model_observation\n"
            "cams = corner_cameras(320, 180)\n"
            "fit = Fitness(cams, build_options=('-DSC_PORTABLE',))\n"
            "obs = model_observation(cams, 0.5, rest_pose(fit.body), fit.body)\n"
            "s = fit.evaluate(obs, np.repeat(rest_pose(fit.body)[None], 3, 0))\n"
            "assert np.all(np.isfinite(s)) and s[0] < 0.5, s\n"
            "print('ok')\n")
    env = dict(os.environ, POCL_CACHE_DIR=str(tmp_path / "pocl"))
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0 and "ok" in res.stdout, res.stderr[-3000:]


def test_the_host_records_are_the_kernel_headers_as_the_compiler_sees_it():
    """The record strides and offsets the host fills come from kernels/common.h; compiled,
    the header gives the kernels the same numbers (a header edit the host missed fails here)."""
    import pyopencl as cl

    from swarmcap.fitness import host, opencl as ocl

    names = ["SC_POSE_STRIDE", "SC_CAM_STRIDE", "SC_BODY_STRIDE", "SC_BODY_LENGTHS", "SC_BODY_RADII", "SC_SPHERES",
             "SC_PARTS"]
    header = ocl.resources.files("swarmcap.kernels").joinpath("common.h").read_text()
    src = header + "\n__kernel void probe(__global int *out) {\n" + "".join(
        f"    out[{i}] = {n};\n" for i, n in enumerate(names)) + "}\n"
    dev = ocl.select_device()
    ctx, queue = ocl.get_context(dev)
    prog = cl.Program(ctx, src).build()
    out = np.zeros(len(names), np.int32)
    buf = cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY, out.nbytes)
    prog.probe(queue, (1,), None, buf)
    cl.enqueue_copy(queue, out, buf)
    compiled = dict(zip(names, out.tolist()))
    assert compiled == {n: host.header_constants()[n] for n in names}
    assert host.CAMERA_RECORD.itemsize == 4 * compiled["SC_CAM_STRIDE"]
    assert host.BODY_RECORD.itemsize == 4 * compiled["SC_BODY_STRIDE"]
    assert host.BODY_RECORD.fields["radii"][1] == 4 * compiled["SC_BODY_RADII"]
