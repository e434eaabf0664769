"""The fitness of body poses against a multi-view observation, on an OpenCL device.

For a pose x and V views (all pixel quantities at the observation's scale):

- ``A_m,v``: pixels covered by the union of the 11 projected cones in view v (a cone
  is the convex hull of its two projected end discs; pixel (x, y) is covered when
  its centre lies inside);
- ``I_v``: covered pixels that are also silhouette pixels; ``A_s,v`` the
  silhouette's area;
- ``o_v = I_v / max(A_m,v, 1)`` (how much of the model lies on the silhouette) and
  ``c_v = I_v / max(A_s,v, 1)`` (how much of the silhouette the model covers);
- ``e_v = mean_j max(0, 1 - d_j / d_max)`` over ``11 * 2 * samples`` points, ``samples``
  evenly spaced (at t = (j + 1/2) / samples) along each cone's two outer tangent
  segments (a cone seen end-on, one disc inside the other: ``2 * samples`` points
  evenly spaced on the larger circle); ``d_j`` is the edge distance bilinearly
  interpolated at the point; points off the image contribute 0 (distance >= d_max).

Keypoints (``Observation.keypoints (V, J, 2)`` px, ``keypoint_weight (V, J)`` >= 0, 0 =
missing; J model keypoints of ``swarmcap.vision.keypoints``, ``data/keypoints.toml``):

- ``P_j = S_a + t_j (S_b - S_a)``: keypoint j's model point (mm), ``S_a`` the centre of
  the end sphere on its joint, ``S_b`` the one on its ``toward`` joint, ``t_j`` its offset
  (0: the joint centre itself);
- ``p_vj``: its OpenCV projection into view v (as the sphere centres), ``z_vj`` its depth
  in the camera (mm); ``sigma_vj = f_v * tol_j / z_vj`` px, the tolerance ``tol_j`` (mm)
  at the point's distance (it shrinks with distance like the body);
- ``d_vj = |p_vj - k_vj|`` px, ``k_vj`` the target; ``g_vj = 1 / (1 + d_vj^2 / sigma_vj^2)``
  (1 on the target, 1/2 at one tolerance), 0 where ``z_vj - tol_j < near_mm``;
- ``W_v = sum_j w_vj``; ``k_v = sum_j w_vj g_vj / W_v`` for views with ``W_v > 0``;
  a view in which any end sphere is behind the camera gets ``k_v = 0``.

``g`` is a Cauchy (Lorentzian) kernel rather than a Gaussian or a squared distance: it is
bounded, so one wrong landmark (a limb swapped, another person's wrist) costs at most its
share of the weight, yet it keeps falling slowly far from the target (as ``sigma^2 /
d^2``), so poses far off still rank by distance; a Gaussian is flat there.

Then::

    f1(x) = mean_v (o_v + c_v) / 2
    f2(x) = mean_v e_v
    f3(x) = mean of k_v over the views with W_v > 0   (1 when no view has keypoints)
    f(x)  = 1 - f1(x)**w1 * f2(x)**w2 * f3(x)**w3     (0 is a perfect fit, 1 the worst)

with defaults ``w1 = 1.0``, ``w2 = 1.0``, ``w3 = 0.0`` (keypoints off: the kernels are
built without the keypoint code and the scores are those of ``1 - f1**w1 * f2**w2``),
``d_max = 12`` px, ``samples = 8``; ``keypoint_tol_mm`` None takes the tolerances of
``data/keypoints.toml``. A view in which any end sphere is behind or too near the camera
(``z_cam - r < near_mm``, default 100 mm) gets ``o_v = c_v = e_v = k_v = 0`` (worst case).

Occlusion (several people tracked at once; ``FitnessConfig.occlusion``): each person's
swarm is scored against an observation made for that person (``Observation.with_hidden``),
in which the pixels hidden by someone standing in front of them have care bit 0 and are
not in the silhouette. Hidden pixels count neither for nor against the model:

- ``A_m,v`` counts only covered pixels that are cared for (not hidden); ``I_v`` and
  ``A_s,v`` are as above, of the silhouette without its hidden pixels;
- ``e_v`` is the mean over the visible samples only: a sample is hidden when the pixel
  whose centre is nearest to it (``round(x), round(y)``) is hidden; samples off the image
  stay visible (and contribute 0); ``e_v = 0`` when every sample is hidden.

``o_v``, ``c_v``, f1, f2, f3 and f follow from these as above. A fitness built without
occlusion has none of this code and refuses an observation with care bits; one built with
it scores an observation without care bits exactly as one built without.

The projected disc of a sphere (centre X, radius r mm) has its centre at the OpenCV
projection of X (pinhole, k1 k2 p1 p2 k3, as ``cv2.projectPoints``) and radius
``f * r / z_cam``, f the mean focal length of the scaled camera.
"""
from __future__ import annotations

import math
import numbers
import re
from dataclasses import dataclass
from importlib import resources

import numpy as np

from ..world.body import LENGTH_KEYS, Body, default_body
from ..world.cameras import CameraGroup
from ..world.kinematics import PART_DOFS
from ..vision.keypoints import KEYPOINTS, MAX_KEYPOINTS, KeypointMap
from ..vision.observation import Observation
from ..world.pose import LAYOUT, PART_NAMES, POSE_SIZE
from . import opencl as ocl

cl = ocl.cl

#: The kinematic chain compiled into kernels/kinematics.cl: rotation axes per part.
_KERNEL_CHAIN = {
    "root": ["z", "x", "y"], "torso": ["x", "y", "z"], "head": ["x", "z"],
    "upper_arm_l": ["x", "y", "z"], "forearm_l": ["x"], "upper_arm_r": ["x", "y", "z"], "forearm_r": ["x"],
    "thigh_l": ["x", "y", "z"], "shin_l": ["x"], "thigh_r": ["x", "y", "z"], "shin_r": ["x"],
}
_KERNEL_DOF_ORDER = ["root", "root", "root", "torso", "torso", "torso", "head", "head",
                     "upper_arm_l", "upper_arm_l", "upper_arm_l", "forearm_l",
                     "upper_arm_r", "upper_arm_r", "upper_arm_r", "forearm_r",
                     "thigh_l", "thigh_l", "thigh_l", "shin_l", "thigh_r", "thigh_r", "thigh_r", "shin_r"]


def _check_layout() -> None:
    chain = {p: [LAYOUT.axes[i] for i in idx] for p, idx in PART_DOFS.items()}
    if (chain != _KERNEL_CHAIN or list(LAYOUT.parts[3:]) != _KERNEL_DOF_ORDER
            or list(LAYOUT.axes[:3]) != ["tx", "ty", "tz"] or POSE_SIZE != 27):
        raise RuntimeError("pose_layout.toml no longer matches the chain compiled into kernels/kinematics.cl")


_check_layout()

def header_constants() -> dict[str, int]:
    """The integer ``#define SC_*`` constants of ``kernels/common.h``: the one declaration of
    the kernels' record layouts, which the host reads rather than repeats."""
    text = resources.files("swarmcap.kernels").joinpath("common.h").read_text()
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"^#define (SC_[A-Z0-9_]+) (\d+)\s*$", text, re.M)}


_HEADER = header_constants()
POSE_STRIDE = _HEADER["SC_POSE_STRIDE"]
CAM_STRIDE = _HEADER["SC_CAM_STRIDE"]
BODY_STRIDE = _HEADER["SC_BODY_STRIDE"]
SPHERES = _HEADER["SC_SPHERES"]

#: the per-view camera record of kernels/common.h, field by field (float32)
CAMERA_RECORD = np.dtype([("rotation", "<f4", 9), ("t", "<f4", 3), ("fx", "<f4"), ("fy", "<f4"), ("cx", "<f4"),
                          ("cy", "<f4"), ("dist", "<f4", 5), ("f_mean", "<f4"), ("size", "<f4", 2)])
#: the body record of kernels/common.h: the lengths (LENGTH_KEYS order), then the sphere radii
BODY_RECORD = np.dtype([("lengths", "<f4", len(LENGTH_KEYS)), ("radii", "<f4", SPHERES)])
if (CAMERA_RECORD.itemsize != 4 * CAM_STRIDE or BODY_RECORD.itemsize != 4 * BODY_STRIDE
        or BODY_RECORD.fields["radii"][1] != 4 * _HEADER["SC_BODY_RADII"]
        or BODY_RECORD.fields["lengths"][1] != 4 * _HEADER["SC_BODY_LENGTHS"] or _HEADER["SC_PARTS"] * 2 != SPHERES):
    raise RuntimeError("kernels/common.h's record layouts no longer match swarmcap.fitness.host's records")
_LOCAL_POSES = 8          # fixed local size of the per-pose kernels


@dataclass(frozen=True)
class FitnessConfig:
    """Weights and sampling of the fitness (see the module docstring).

    w1, w2, w3: exponents of f1 (overlap), f2 (edges) and f3 (keypoints; 0 = off);
    keypoint_tol_mm: ``(J,)`` tolerance per keypoint (mm), None = those of the keypoint
    map (``data/keypoints.toml``); d_max: edge distance (px, at the
    observation's scale) at which a sample stops counting; samples: points per tangent
    segment; near_mm: spheres closer than this to the camera plane (mm) spoil the view;
    band_rows: rows rasterised at a time (multiple of 16);
    occlusion: score against the observation's care bits (``Observation.care_bits``,
    several people hiding each other; see the module docstring): the kernels are built
    with the occlusion code, else without it (and scores are those of a fitness that
    has none). Not a settings-file key: ``[fitness] occlusion`` is refused there.
    """

    w1: float = 1.0
    w2: float = 1.0
    w3: float = 0.0
    keypoint_tol_mm: tuple[float, ...] | None = None
    d_max: float = 12.0
    samples: int = 8
    near_mm: float = 100.0
    band_rows: int = 64
    occlusion: bool = False

    def __post_init__(self) -> None:
        for name in ("w1", "w2", "w3"):
            v = getattr(self, name)
            if not (isinstance(v, numbers.Real) and math.isfinite(v) and v >= 0):
                raise ValueError(f"FitnessConfig.{name} must be a finite number >= 0, got {v!r}")
        tol = self.keypoint_tol_mm
        if tol is not None:
            try:
                tol = tuple(float(t) for t in tol)
            except (TypeError, ValueError):
                raise ValueError(f"FitnessConfig.keypoint_tol_mm must be a list of numbers (mm), got {tol!r}") from None
            if not (1 <= len(tol) <= MAX_KEYPOINTS and all(math.isfinite(t) and t > 0 for t in tol)):
                raise ValueError(f"FitnessConfig.keypoint_tol_mm must be 1..{MAX_KEYPOINTS} numbers > 0 (mm), "
                                 f"got {self.keypoint_tol_mm!r}")
            object.__setattr__(self, "keypoint_tol_mm", tol)
        if not (math.isfinite(self.d_max) and self.d_max > 0):
            raise ValueError(f"FitnessConfig.d_max must be > 0 pixels, got {self.d_max!r}")
        if not (isinstance(self.samples, int) and 1 <= self.samples <= 256):
            raise ValueError(f"FitnessConfig.samples must be an int in [1, 256], got {self.samples!r}")
        if not (math.isfinite(self.near_mm) and self.near_mm > 0):
            raise ValueError(f"FitnessConfig.near_mm must be > 0 mm, got {self.near_mm!r}")
        if not (isinstance(self.band_rows, int) and self.band_rows >= 16 and self.band_rows % 16 == 0):
            raise ValueError(f"FitnessConfig.band_rows must be a positive multiple of 16, got {self.band_rows!r}")
        if not isinstance(self.occlusion, (bool, np.bool_)):
            raise ValueError(f"FitnessConfig.occlusion must be true or false, got {self.occlusion!r}")
        object.__setattr__(self, "occlusion", bool(self.occlusion))


@dataclass(frozen=True)
class FitnessTerms:
    """Per-view terms of N poses in V views, all ``(N, V)`` float64 unless noted.

    model_area, intersection, silhouette_area: pixels; edge: e_v in [0, 1];
    valid: bool, False where a sphere was behind / too near the camera;
    overlap o_v, coverage c_v; keypoint: k_v (NaN in views without keypoints);
    f1, f2, f3: ``(N,)``.
    """

    model_area: np.ndarray
    intersection: np.ndarray
    silhouette_area: np.ndarray
    edge: np.ndarray
    valid: np.ndarray
    overlap: np.ndarray
    coverage: np.ndarray
    f1: np.ndarray
    f2: np.ndarray
    keypoint: np.ndarray | None = None
    f3: np.ndarray | None = None


def keypoint_term(keypoint_sum, weight_sum, valid):
    """``(k_v (N, V), f3 (N,))`` from ``sum_j w_vj g_vj (N, V)``, ``W_v (V,)`` and the valid
    flags ``(N, V)``: k_v NaN where W_v = 0; f3 1 when no view has keypoints."""
    S = np.asarray(keypoint_sum, dtype=np.float64)
    Wv = np.broadcast_to(np.asarray(weight_sum, dtype=np.float64), S.shape)
    has = Wv > 0
    k = np.where(has, np.where(np.asarray(valid, bool), S, 0.0) / np.where(has, Wv, 1.0), np.nan)
    count = has.sum(axis=1)
    f3 = np.where(count > 0, np.where(has, k, 0.0).sum(axis=1) / np.maximum(count, 1), 1.0)
    return k, f3


def combine(model_area, intersection, silhouette_area, edge, valid, config: FitnessConfig,
            keypoint_sum=None, keypoint_weight_sum=None):
    """Scores ``(N,)`` and ``FitnessTerms`` from per-view terms ``(N, V)`` (the formula above);
    ``keypoint_sum (N, V)`` and ``keypoint_weight_sum (V,)`` give f3 (None: f3 = 1). With
    ``config.w3 == 0`` f3 is reported but not used."""
    A = np.asarray(model_area, dtype=np.float64)
    I = np.asarray(intersection, dtype=np.float64)
    As = np.broadcast_to(np.asarray(silhouette_area, dtype=np.float64), A.shape)
    ok = np.asarray(valid, dtype=bool)
    E = np.where(ok, np.asarray(edge, dtype=np.float64), 0.0)
    o = np.where(ok, I / np.maximum(A, 1.0), 0.0)
    c = np.where(ok, I / np.maximum(As, 1.0), 0.0)
    f1 = ((o + c) * 0.5).mean(axis=1)
    f2 = E.mean(axis=1)
    if keypoint_sum is not None and keypoint_weight_sum is not None:
        k, f3 = keypoint_term(keypoint_sum, keypoint_weight_sum, ok)
    else:
        k, f3 = np.full(A.shape, np.nan), np.ones(A.shape[0])
    prod = f1 ** config.w1 * f2 ** config.w2
    if config.w3 > 0:
        prod = prod * f3 ** config.w3
    scores = 1.0 - prod
    return scores, FitnessTerms(model_area=A, intersection=I, silhouette_area=As, edge=E, valid=ok,
                                overlap=o, coverage=c, f1=f1, f2=f2, keypoint=k, f3=f3)


def camera_records(cameras: CameraGroup) -> np.ndarray:
    """Camera records ``(V, 24)`` float32 for the kernels (see kernels/common.h)."""
    rec = np.zeros(len(cameras), dtype=CAMERA_RECORD)
    for v, cam in enumerate(cameras):
        K = cam.matrix
        rec["rotation"][v] = cam.rotation.ravel()
        rec["t"][v] = cam.tvec
        rec["fx"][v], rec["fy"][v], rec["cx"][v], rec["cy"][v] = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
        rec["dist"][v] = cam.dist
        rec["f_mean"][v] = 0.5 * (K[0, 0] + K[1, 1])
        rec["size"][v] = cam.size
    return rec.view(np.float32).reshape(len(cameras), CAM_STRIDE)


def body_record(body: Body) -> np.ndarray:
    """Body record ``(32,)`` float32: 10 lengths (mm), 22 sphere radii (mm)."""
    rec = np.zeros((), dtype=BODY_RECORD)
    rec["lengths"] = [body.lengths[k] for k in LENGTH_KEYS]
    rec["radii"] = body.part_radii().ravel()
    return rec.reshape(1).view(np.float32).copy()


_SIGNS = np.ascontiguousarray(LAYOUT.signs[3:])


def pose_records(poses: np.ndarray, out: np.ndarray | None = None,
                 scratch: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Kernel input ``(N, 52)`` float32 of poses ``(N, D)``: root mm, cos/sin of signed angles.

    scratch: float64 and float32 ``(>= N, D - 3)`` buffers to work in (else allocated)."""
    n = poses.shape[0]
    rec = out if out is not None else np.empty((n, POSE_STRIDE), dtype=np.float32)
    if scratch is None:
        scratch = (np.empty((n, POSE_SIZE - 3)), np.empty((n, POSE_SIZE - 3), np.float32))
    ang, ang32 = scratch[0][:n], scratch[1][:n]
    np.multiply(poses[:, 3:], _SIGNS, out=ang)
    yaw = ang[:, 0]
    yaw += np.pi                                      # the unbounded yaw wrapped, in float64
    np.remainder(yaw, 2 * np.pi, out=yaw)
    yaw -= np.pi
    ang32[...] = ang
    rec[:n, 0:3] = poses[:, 0:3]
    np.cos(ang32, out=rec[:n, 3:51:2])
    np.sin(ang32, out=rec[:n, 4:52:2])
    rec[:n, 51] = 0.0
    return rec


def scaled_cameras(cameras: CameraGroup, observation: Observation) -> CameraGroup:
    """The cameras at the observation's resolution: its own when they fit, else scaled."""
    h, w = observation.shape
    if len(cameras) != observation.views:
        raise ValueError(f"{len(cameras)} cameras for an observation with {observation.views} views")
    own = getattr(observation, "cameras", None)
    if own is not None and len(own) == len(cameras) and all(c.size == (w, h) for c in own):
        return own
    scaled = cameras.scaled(observation.scale)
    for cam in scaled:
        if cam.size != (w, h):
            raise ValueError(f"camera {cam.name!r} scaled by {observation.scale} is {cam.size[0]}x{cam.size[1]} "
                             f"but the observation is {w}x{h}")
    return scaled


def _round_up(n: int, m: int) -> int:
    return (n + m - 1) // m * m


@dataclass(frozen=True)
class _Images:
    """One observation as the kernels read it: scaled ``cameras``; ``sil`` and ``care``
    ``(V, words, rows16)`` uint32 (rows padded to 16; care None without occlusion);
    ``edt`` ``(V, H, W)`` float32; the image geometry; ``sil_area`` ``(V,)`` px; ``kp``
    ``(V, 16, 4)`` float32 keypoint targets and ``kp_weight_sum`` ``(V,)`` (W_v)."""

    cameras: CameraGroup
    sil: np.ndarray
    care: np.ndarray | None
    edt: np.ndarray
    width: int
    height: int
    words: int
    rows16: int
    sil_area: np.ndarray
    kp: np.ndarray
    kp_weight_sum: np.ndarray


class Fitness:
    """Scores poses ``(N, 27)`` against an ``Observation`` on an OpenCL device.

    ``Fitness(cameras, body, device=None, config=None)``: ``cameras`` the full-size
    ``CameraGroup`` (scaled to each observation's size), ``body`` a ``Body`` (None: the
    default body), ``device`` see ``swarmcap.fitness.opencl.select_device``; ``build_options``
    extra OpenCL compiler options (e.g. ``("-cl-std=CL1.2",)``); ``keypoint_map`` the model
    keypoints of f3 (None: ``swarmcap.vision.keypoints.KEYPOINTS``). With ``config.w3 > 0``
    the scoring kernel is built with the keypoint code (``-DSC_KEYPOINTS=J``), else without;
    with ``config.occlusion`` with the care-bit code (``-DSC_OCCLUSION``), else without.
    All kernels are built and compiled (warm-up) here; ``evaluate`` only uploads and launches.
    """

    def __init__(self, cameras: CameraGroup, body: Body | None = None, device=None,
                 config: FitnessConfig | None = None, build_options: tuple[str, ...] = (),
                 keypoint_map: KeypointMap | None = None):
        if not isinstance(cameras, CameraGroup):
            cameras = CameraGroup(cameras)
        self.cameras = cameras
        self.body = body if body is not None else default_body()
        self.config = config if config is not None else FitnessConfig()
        if not isinstance(self.config, FitnessConfig):
            raise TypeError(f"config must be a FitnessConfig, got {type(self.config).__name__}")
        self.keypoint_map = keypoint_map if keypoint_map is not None else KEYPOINTS
        J = len(self.keypoint_map)
        tol = self.config.keypoint_tol_mm if self.config.keypoint_tol_mm is not None else self.keypoint_map.tol_mm
        if len(tol) != J:
            raise ValueError(f"FitnessConfig.keypoint_tol_mm has {len(tol)} tolerances for {J} keypoints "
                             f"({', '.join(self.keypoint_map.names)})")
        self.keypoint_tol_mm = tuple(float(t) for t in tol)
        self._keypoints = self.config.w3 > 0
        self._terms_width = 5 if self._keypoints else 4
        self.device = ocl.select_device(device)
        self.context, self.queue = ocl.get_context(self.device)
        import os as _os
        options = tuple(_os.environ.get("SC_EXTRA", "").split()) + ("-cl-fast-relaxed-math", f"-DSC_BAND={self.config.band_rows}",
                   f"-DSC_SAMPLES={self.config.samples}") + ocl.cpu_build_options(self.device) + tuple(build_options)
        if self._keypoints:
            options += (f"-DSC_KEYPOINTS={J}",)
        self._occlusion = self.config.occlusion
        if self._occlusion:
            options += ("-DSC_OCCLUSION",)
        self.build_options = options
        built = ocl.get_program(self.context, ("kinematics", "project", "raster"), options)
        # own Kernel objects (their arguments are per instance), made once
        self._k_kin = cl.Kernel(built.program, "kinematics")
        self._k_proj = cl.Kernel(built.program, "project")
        self._k_score = cl.Kernel(built.program, "score")
        mf = cl.mem_flags
        self._body_buf = cl.Buffer(self.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=body_record(self.body))
        s = self.config.samples
        ang = np.arange(2 * s) * (np.pi / s)
        ring = np.stack([np.cos(ang), np.sin(ang)], axis=1).astype(np.float32)
        self._ring_buf = cl.Buffer(self.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=ring)
        kmap = np.zeros((MAX_KEYPOINTS, 4), dtype=np.float32)
        kmap[:J, 0:2] = self.keypoint_map.spheres()
        kmap[:J, 2] = self.keypoint_map.offset
        kmap[:J, 3] = self.keypoint_tol_mm
        self._kmap_buf = cl.Buffer(self.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=kmap)
        self._kp_buf = None
        self._kp_weight_sum = np.zeros(len(cameras))
        self._capacity = 0
        # on a CPU device (PoCL) buffers over host memory are that memory: poses are written
        # and results read in place, and every command is waited for before the host touches
        # them again; other devices get explicit copies
        self._zero_copy = bool(self.device.type & cl.device_type.CPU) and ocl._is_pocl(self.device.platform)
        self._obs: Observation | None = None
        self._obs_key = None
        self._warm_up()

    def set_body(self, body: Body) -> None:
        """Score poses of another body from now on (segment lengths and radii, mm); no rebuild."""
        if not isinstance(body, Body):
            raise TypeError(f"body must be a swarmcap Body, got {type(body).__name__}")
        cl.enqueue_copy(self.queue, self._body_buf, body_record(body), is_blocking=True)
        self.body = body

    # ---------------------------------------------------------------- buffers
    def _ensure_capacity(self, n: int) -> None:
        if n <= self._capacity:
            return
        cap = _round_up(max(n, 64), 256)
        V = len(self.cameras)
        mf = cl.mem_flags
        self._pose_host = np.zeros((cap, POSE_STRIDE), dtype=np.float32)
        self._pose_scratch = (np.empty((cap, POSE_SIZE - 3)), np.empty((cap, POSE_SIZE - 3), np.float32))
        if self._zero_copy:
            # the CPU device works on these host arrays themselves: no copy commands
            self._pose_buf = cl.Buffer(self.context, mf.READ_ONLY | mf.USE_HOST_PTR, hostbuf=self._pose_host)
        else:
            self._pose_buf = cl.Buffer(self.context, mf.READ_ONLY, self._pose_host.nbytes)
        self._points_buf = cl.Buffer(self.context, mf.READ_WRITE, cap * SPHERES * 16)
        self._disc_buf = cl.Buffer(self.context, mf.READ_WRITE, cap * V * SPHERES * 16)
        self._terms_host = np.zeros((cap, V, self._terms_width), dtype=np.float32)
        if self._zero_copy:
            self._terms_buf = cl.Buffer(self.context, mf.WRITE_ONLY | mf.USE_HOST_PTR, hostbuf=self._terms_host)
        else:
            self._terms_buf = cl.Buffer(self.context, mf.WRITE_ONLY, self._terms_host.nbytes)
        self._capacity = cap
        self._k_kin.set_args(self._pose_buf, self._body_buf, self._points_buf, np.int32(0), *self._kinematics_extra())
        self._bind_observation_args()

    def _kinematics_extra(self) -> tuple:
        """Arguments of the kinematics kernel after its four (none here; see ``JointFitness``)."""
        return ()

    def _score_extra(self) -> tuple:
        """Arguments of the scoring kernel after the keypoint and care ones (none here)."""
        return ()

    def _bind_observation_args(self) -> None:
        if self._obs is None or self._capacity == 0:
            return
        V = len(self.cameras)
        self._k_proj.set_args(self._points_buf, self._cam_buf, self._disc_buf, np.int32(0), np.int32(V),
                              np.float32(self.config.near_mm))
        self._k_score.set_args(self._points_buf, self._cam_buf, self._sil_buf, self._edt_buf, self._ring_buf,
                               self._terms_buf, cl.LocalMemory(self._words * self.config.band_rows * 4),
                               np.int32(0), np.int32(V), np.int32(self._width), np.int32(self._height),
                               np.int32(self._words), np.int32(self._rows16), np.float32(1.0 / self.config.d_max),
                               np.float32(self.config.near_mm), *((self._kmap_buf, self._kp_buf) if self._keypoints else ()),
                               *((self._care_buf,) if self._occlusion else ()), *self._score_extra())

    def set_observation(self, observation: Observation) -> None:
        """Upload one frame's silhouettes, edge distances and scaled cameras (once per frame);
        with ``config.occlusion`` its care bits too (all ones when it has none)."""
        up = self._images(observation)
        mf = cl.mem_flags
        self._sil_buf = cl.Buffer(self.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=up.sil)
        if self._occlusion:
            self._care_buf = cl.Buffer(self.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=up.care)
        # padded by 16 floats: the rasteriser may read D[i], D[i + 1] as one 64-bit load
        flat = np.zeros(up.edt.size + 16, dtype=np.float32)
        flat[:up.edt.size] = up.edt.ravel()
        self._edt_buf = cl.Buffer(self.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=flat)
        self._set_images(up)
        self._sil_area = up.sil_area
        self._kp_weight_sum = up.kp_weight_sum
        if self._keypoints:
            self._kp_buf = cl.Buffer(self.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=up.kp)
        self._obs = observation
        self._bind_observation_args()

    def _set_images(self, up: "_Images") -> None:
        """The cameras and the image geometry of ``up`` for the kernels."""
        self._cam_buf = cl.Buffer(self.context, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR,
                                  hostbuf=camera_records(up.cameras))
        self._width, self._height, self._words, self._rows16 = up.width, up.height, up.words, up.rows16
        self.scaled = up.cameras

    def _images(self, observation: Observation) -> "_Images":
        """``observation`` checked and laid out as the kernels read it (see ``_Images``)."""
        if not isinstance(observation, Observation):
            raise TypeError(f"observation must be a swarmcap Observation, got {type(observation).__name__}")
        cams = scaled_cameras(self.cameras, observation)
        V = observation.views
        h, w = observation.shape
        bits = np.asarray(observation.silhouette_bits)
        words = (w + 31) // 32
        if bits.shape != (V, words, h):
            raise ValueError(f"observation.silhouette_bits must be (V, W32, H) = {(V, words, h)}, got {bits.shape}")
        edt = np.asarray(observation.edge_distance)
        if edt.shape != (V, h, w):
            raise ValueError(f"observation.edge_distance must be (V, H, W) = {(V, h, w)}, got {edt.shape}")
        if observation.care_bits is not None and not self._occlusion:
            raise ValueError("the observation has hidden pixels (care_bits) but this Fitness was built without "
                             "occlusion: build it with FitnessConfig(occlusion=True)")
        rows16 = _round_up(h, 16)
        sil = np.zeros((V, words, rows16), dtype=np.uint32)
        sil[:, :, :h] = bits
        care = None
        if self._occlusion:
            # care bits padded like the silhouette's; all ones (every pixel counts) without any
            care = np.full((V, words, rows16), 0xFFFFFFFF, dtype=np.uint32)
            if observation.care_bits is not None:
                care[:, :, :h] = observation.care_bits
        kp = self._keypoint_record(observation)
        return _Images(cameras=cams, sil=sil, care=care, edt=np.asarray(edt, dtype=np.float32), width=w, height=h,
                       words=words, rows16=rows16,
                       sil_area=np.asarray(observation.silhouette_area, dtype=np.float64).reshape(V),
                       kp=kp, kp_weight_sum=kp[:, :, 2].astype(np.float64).sum(axis=1))

    def _keypoint_record(self, observation: Observation) -> np.ndarray:
        """Keypoint targets ``(V, 16, 4)`` float32 (u, v px, weight, 0) for the kernel."""
        V, J = observation.views, len(self.keypoint_map)
        kp, w = observation.keypoints, observation.keypoint_weight
        if kp is not None and kp.shape[1] != J:
            raise ValueError(f"observation.keypoints has {kp.shape[1]} keypoints per view (shape {kp.shape}) but "
                             f"the fitness has {J} ({', '.join(self.keypoint_map.names)})")
        rec = np.zeros((V, MAX_KEYPOINTS, 4), dtype=np.float32)
        if kp is not None:
            rec[:, :J, 0:2] = kp
            rec[:, :J, 2] = w
        return rec

    def _warm_up(self) -> None:
        """Compile every kernel for its fixed local size on a tiny dummy observation."""
        w0, h0 = self.cameras[0].size
        factor = 32.0 / w0
        cams = self.cameras.scaled(factor)
        w, h = cams[0].size
        if any(c.size != (w, h) for c in cams):   # cameras of different sizes: take the first's scale
            cams = CameraGroup(c.scaled(w / c.size[0]) for c in self.cameras)
        V = len(cams)
        sil = np.zeros((V, h, w), dtype=np.uint8)
        sil[:, h // 4: 3 * h // 4, w // 4: 3 * w // 4] = 1
        obs = Observation.from_arrays(sil, np.ones((V, h, w), np.float32), cams, factor)
        self.evaluate(obs, LAYOUT.rest[None])
        self._obs = None

    # ---------------------------------------------------------------- launches
    def _check_poses(self, poses) -> np.ndarray:
        arr = np.asarray(poses)
        if arr.ndim not in (1, 2) or arr.shape[-1] != POSE_SIZE:
            raise ValueError(f"poses must have shape (N, {POSE_SIZE}) or ({POSE_SIZE},), got {arr.shape}")
        return LAYOUT.check(arr)

    def launch_geometry(self, poses: np.ndarray, project: bool = True, checked: bool = False) -> int:
        """Upload poses ``(N, D)`` and enqueue kinematics (+ projection into the current
        observation's views) without waiting; returns N. ``checked``: the poses are a
        float64 ``(N, D)`` array already validated by ``_check_poses``."""
        P = poses if checked else self._check_poses(poses)
        n = P.shape[0]
        self._ensure_capacity(n)
        pose_records(P, self._pose_host, self._pose_scratch)
        if not self._zero_copy:
            cl.enqueue_copy(self.queue, self._pose_buf, self._pose_host[:n], is_blocking=False)
        npad = _round_up(n, _LOCAL_POSES)
        V = len(self.cameras)
        self._k_kin.set_arg(3, np.int32(n))
        cl.enqueue_nd_range_kernel(self.queue, self._k_kin, (npad,), (_LOCAL_POSES,))
        if project and self._obs is not None:
            self._k_proj.set_arg(3, np.int32(n))
            cl.enqueue_nd_range_kernel(self.queue, self._k_proj, (npad * V,), (_LOCAL_POSES,))
        return n

    def launch_scoring(self, n: int) -> None:
        """Enqueue rasterisation + reductions for the N poses of the last ``launch_geometry``."""
        V = len(self.cameras)
        self._k_score.set_arg(7, np.int32(n))
        cl.enqueue_nd_range_kernel(self.queue, self._k_score, (n * V,), (1,))

    def evaluate(self, observation: Observation, poses: np.ndarray, terms: bool = False):
        """Scores ``(N,)`` float64 of poses ``(N, D)`` (0 best, 1 worst).

        With ``terms=True`` returns ``(scores, FitnessTerms)``. The observation is uploaded
        when it is not the one of the previous call (checked by identity).
        """
        if observation is not self._obs:
            self.set_observation(observation)
        P = self._check_poses(poses)
        n = P.shape[0]
        V = len(self.cameras)
        if n == 0:
            empty = np.zeros((0, V))
            scores, t = combine(empty, empty, self._sil_area, empty, empty.astype(bool), self.config,
                                empty if self._keypoints else None, self._kp_weight_sum)
            return (scores, t) if terms else scores
        self.launch_geometry(P, project=False, checked=True)     # the scoring kernel projects itself
        out = self._scored_terms(n)
        if not terms:
            return self._scores(out)
        scores, t = combine(out[..., 0], out[..., 1], self._sil_area[None], out[..., 2], out[..., 3] > 0.5,
                            self.config, out[..., 4] if self._keypoints else None, self._kp_weight_sum)
        return scores, t

    def _scored_terms(self, n: int) -> np.ndarray:
        """Launch the scoring of the ``n`` poses whose geometry is on the device and return
        their kernel terms ``(n, V, 4 or 5)`` (a view of the host buffer, valid until the next launch)."""
        self.launch_scoring(n)
        out = self._terms_host[:n]
        if self._zero_copy:
            self.queue.finish()
        else:
            cl.enqueue_copy(self.queue, out, self._terms_buf, is_blocking=True)
        return out

    def _scores(self, out: np.ndarray) -> np.ndarray:
        """``combine``'s scores of kernel terms ``(N, V, 4 or 5)`` (the optimiser's path)."""
        return combine(out[..., 0], out[..., 1], self._sil_area[None], out[..., 2], out[..., 3] > 0.5,
                       self.config, out[..., 4] if self._keypoints else None, self._kp_weight_sum)[0]

    __call__ = evaluate

    # ---------------------------------------------------------------- inspection (tests)
    def kinematics(self, poses: np.ndarray) -> np.ndarray:
        """Cone end points ``(N, 11, 2, 3)`` mm computed by the kinematics kernel."""
        n = self.launch_geometry(poses, project=False)
        out = np.empty((n, SPHERES, 4), dtype=np.float32)
        cl.enqueue_copy(self.queue, out, self._points_buf, is_blocking=True)
        return out[..., :3].reshape(n, len(PART_NAMES), 2, 3).astype(np.float64)

    def project(self, observation: Observation, poses: np.ndarray):
        """Projected discs from the kernels: centres ``(N, V, 22, 2)`` px, radii ``(N, V, 22)`` px,
        in-front flags ``(N, V, 22)`` bool; sphere 2k / 2k+1 are the ends of part k."""
        if observation is not self._obs:
            self.set_observation(observation)
        n = self.launch_geometry(poses)
        V = len(self.cameras)
        out = np.empty((n, V, SPHERES, 4), dtype=np.float32)
        cl.enqueue_copy(self.queue, out, self._disc_buf, is_blocking=True)
        return out[..., :2].astype(np.float64), out[..., 2].astype(np.float64), out[..., 3] > 0.5
