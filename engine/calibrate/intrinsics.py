"""Intrinsic calibration of one camera from images of a board (OpenCV).

Boards: a checkerboard given by its inner corners (``4x7``: 4 by 7 inner corners) and
square size (mm); or a ChArUco board (squares across x down, square and marker sizes,
an ArUco dictionary). Corners are found with ``cv2.findChessboardCorners`` (with
``cv2.findChessboardCornersSB`` as a fall-back) and refined to sub-pixel accuracy with
``cv2.cornerSubPix``; ChArUco corners with ``cv2.aruco.CharucoDetector``. An image in
which the board is not found is left out and named.

``cv2.calibrateCameraExtended`` fits fx, fy, cx, cy and the distortion k1 k2 p1 p2
(k3 too with ``k3=True``), and reports each parameter's standard deviation and each
image's RMS reprojection error. Those standard deviations assume a perfect model and
perfect corners, so they understate the real uncertainty with few images. Two more
checks flag what the images cannot pin down:

- a leave-one-image-out (jackknife) standard deviation of fx, fy, cx, cy; a parameter
  whose jackknife spread exceeds 1 % of its value (focal lengths) or 1 % of the image
  size (principal point) is flagged;
- the principal point is flagged when holding it at the image centre raises the RMS
  reprojection error by less than ``PP_RMS_GAIN_PX`` (0.1 px): then the images do not
  tell where it is. On the Pose2Sim balancing trial's 6-7 images per camera the fitted
  principal point lands 20-43 px from Qualisys' while the standard deviations say 2-10 px,
  and holding it at the centre costs 0.02-0.07 px of RMS: all four cameras are flagged;
- a distortion coefficient whose standard deviation exceeds half its magnitude.

``fix_principal_point=True`` holds the principal point at the image centre.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from ..world.cameras import Camera

PP_RMS_GAIN_PX = 0.1
JACKKNIFE_LIMIT = 0.01
_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)


class BoardError(ValueError):
    """Bad board options or too few usable images; the message names the option or the images."""


@dataclass(frozen=True)
class Board:
    """A calibration board.

    kind: ``"checkerboard"`` (``cols`` x ``rows`` inner corners) or ``"charuco"``
    (``cols`` x ``rows`` squares). square: mm. marker: ArUco marker side, mm (ChArUco).
    dictionary: an OpenCV ArUco dictionary name (ChArUco).
    """

    kind: str
    cols: int
    rows: int
    square: float
    marker: float | None = None
    dictionary: str = "DICT_4X4_50"

    @classmethod
    def parse(cls, spec: str, square: float, charuco: bool = False, marker: float | None = None,
              dictionary: str = "DICT_4X4_50") -> "Board":
        m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", spec or "")
        if not m:
            raise BoardError(f"--board {spec!r}: expected COLSxROWS, e.g. 4x7 (inner corners of a checkerboard)")
        cols, rows = int(m.group(1)), int(m.group(2))
        if not (np.isfinite(square) and square > 0):
            raise BoardError(f"--square {square}: must be a positive size in mm")
        if charuco:
            if cols < 2 or rows < 2:
                raise BoardError(f"--board {spec}: a ChArUco board needs at least 2x2 squares")
            if marker is None or not (0 < marker < square):
                raise BoardError(f"--marker {marker}: a ChArUco board needs a marker size in mm below --square")
            if not hasattr(cv2.aruco, dictionary):
                raise BoardError(f"--dictionary {dictionary!r}: not an OpenCV ArUco dictionary (e.g. DICT_4X4_50)")
            return cls("charuco", cols, rows, float(square), float(marker), dictionary)
        if cols < 2 or rows < 2 or cols == rows:
            raise BoardError(f"--board {spec}: a checkerboard needs at least 2x2 inner corners and different "
                             f"counts across and down (so that its orientation is not ambiguous)")
        return cls("checkerboard", cols, rows, float(square))

    def describe(self) -> str:
        if self.kind == "charuco":
            return (f"ChArUco {self.cols}x{self.rows} squares of {self.square:g} mm, markers {self.marker:g} mm, "
                    f"{self.dictionary}")
        return f"checkerboard {self.cols}x{self.rows} inner corners, squares of {self.square:g} mm"

    def charuco_board(self):
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.square, self.marker, d)

    def object_points(self) -> np.ndarray:
        """Corner positions ``(N, 3)`` mm on the board's plane (z = 0)."""
        if self.kind == "charuco":
            return np.asarray(self.charuco_board().getChessboardCorners(), np.float32).reshape(-1, 3)
        g = np.mgrid[0:self.cols, 0:self.rows].T.reshape(-1, 2)
        return np.c_[g * self.square, np.zeros(len(g))].astype(np.float32)

    def detect(self, gray: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Image corners ``(N, 2)`` px and their object points ``(N, 3)`` mm, or None if not found."""
        if self.kind == "charuco":
            detector = cv2.aruco.CharucoDetector(self.charuco_board())
            corners, ids, _, _ = detector.detectBoard(gray)
            if ids is None or len(ids) < 6:
                return None
            obj = self.object_points()[ids.ravel()]
            return corners.reshape(-1, 2).astype(np.float32), obj
        size = (self.cols, self.rows)
        ok, corners = cv2.findChessboardCorners(gray, size, cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if ok:
            corners = cv2.cornerSubPix(gray, corners, (11, 11), (-1, -1), _CRITERIA)
        else:
            ok, corners = cv2.findChessboardCornersSB(gray, size, cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY)
            if not ok:
                return None
        return corners.reshape(-1, 2).astype(np.float32), self.object_points()


@dataclass
class IntrinsicsResult:
    """The fitted camera (identity pose) and what tells how well it is determined.

    rms: overall RMS reprojection error (px). per_image: image path -> RMS error (px).
    rejected: images without a board. std: parameter name -> standard deviation
    (calibrateCameraExtended). jackknife: fx fy cx cy -> leave-one-out standard
    deviation. flags: human-readable warnings, one per parameter the images cannot pin down.
    """

    camera: Camera
    rms: float
    per_image: dict[str, float]
    rejected: list[str]
    std: dict[str, float]
    jackknife: dict[str, float]
    pp_rms_gain: float | None
    flags: list[str] = field(default_factory=list)
    fixed_principal_point: bool = False


PARAMS = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")


def _calibrate(obj, img, size, flags, K0=None):
    K = None if K0 is None else K0.copy()
    return cv2.calibrateCameraExtended(obj, img, size, K, None, flags=flags)


def calibrate_intrinsics(images: Sequence[str | Path], board: Board, name: str, k3: bool = False,
                         fix_principal_point: bool = False, progress: bool = False) -> IntrinsicsResult:
    """Calibrate one camera from ``images`` of ``board``; see the module's docstring."""
    obj, img, used, rejected, size = _board_corners(images, board, name, progress)
    flags = 0 if k3 else cv2.CALIB_FIX_K3
    centre = np.array([[1.0, 0, (size[0] - 1) / 2], [0, 1.0, (size[1] - 1) / 2], [0, 0, 1]])
    f0 = max(size)
    centre[0, 0] = centre[1, 1] = f0
    pp_flags = flags | cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_PRINCIPAL_POINT
    main_flags = pp_flags if fix_principal_point else flags
    rms, K, dist, _, _, std_in, _, per_view = _calibrate(obj, img, size, main_flags,
                                                         centre if fix_principal_point else None)
    std = {n: float(v) for n, v in zip(PARAMS, std_in.ravel()[:len(PARAMS)])}
    if not k3:
        std.pop("k3")
    jackknife = _jackknife(obj, img, size, main_flags, centre if fix_principal_point else None)
    d = dist.ravel()
    distortions = d[:5] if k3 else d[:4]
    camera = Camera(name=name, size=size, matrix=K, dist=distortions)
    gain = None
    if not fix_principal_point:
        gain = float(_calibrate(obj, img, size, pp_flags, centre)[0] - rms)
    flags_text = _doubts(K, d, size, std, jackknife, gain, centre, len(used), fix_principal_point)
    return IntrinsicsResult(camera=camera, rms=float(rms), per_image=dict(zip(used, map(float, per_view.ravel()))),
                            rejected=rejected, std=std, jackknife=jackknife, pp_rms_gain=gain, flags=flags_text,
                            fixed_principal_point=fix_principal_point)


def _board_corners(images: Sequence[str | Path], board: Board, name: str, progress: bool):
    """The board's corners in each image where it is found: object points, image points,
    the images used, those rejected, and the image size (``BoardError`` with fewer than 3)."""
    from tqdm import tqdm

    paths = [Path(p) for p in images]
    if not paths:
        raise BoardError("no images given")
    obj, img, used, rejected, size = [], [], [], [], None
    for p in tqdm(paths, unit="image", desc=f"corners {name}", disable=not progress):
        gray = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        if gray is None:
            raise BoardError(f"{p}: not a readable image")
        this = (gray.shape[1], gray.shape[0])
        if size is None:
            size = this
        elif this != size:
            raise BoardError(f"{p}: {this[0]}x{this[1]} px, the first image is {size[0]}x{size[1]}: "
                             f"images of one camera must have one size")
        found = board.detect(gray)
        if found is None:
            rejected.append(str(p))
            continue
        img.append(found[0])
        obj.append(found[1])
        used.append(str(p))
    if len(used) < 3:
        raise BoardError(f"the board ({board.describe()}) was found in {len(used)} of {len(paths)} images; "
                         f"at least 3 are needed. Not found in: {', '.join(rejected) or '-'}")
    return obj, img, used, rejected, size


def _jackknife(obj, img, size, flags: int, guess) -> dict[str, float]:
    """Leave-one-image-out standard deviation of fx, fy, cx, cy (px); ``guess``: the
    camera matrix to start from (None: OpenCV's own)."""
    jk = []
    for i in range(len(obj)):
        keep = [k for k in range(len(obj)) if k != i]
        r = cv2.calibrateCamera([obj[k] for k in keep], [img[k] for k in keep], size,
                                guess.copy() if guess is not None else None, None, flags=flags)
        jk.append([r[1][0, 0], r[1][1, 1], r[1][0, 2], r[1][1, 2]])
    jk = np.array(jk)
    n = len(jk)
    jstd = np.sqrt((n - 1) / n * np.sum((jk - jk.mean(axis=0)) ** 2, axis=0))
    return dict(zip(("fx", "fy", "cx", "cy"), map(float, jstd)))


def _doubts(K, d, size, std: dict, jackknife: dict, gain: float | None, centre, images: int,
            fix_principal_point: bool) -> list[str]:
    """What the calibration does not pin down: the principal point (``gain``: the RMS it
    costs to hold it at the centre), focal lengths and principal point that change with the
    image left out, distortion coefficients within their standard deviation."""
    flags_text: list[str] = []
    if gain is not None and gain < PP_RMS_GAIN_PX:
        flags_text.append(f"principal point ({K[0, 2]:.1f}, {K[1, 2]:.1f}) px is not pinned down by these "
                          f"{images} images: holding it at the image centre ({centre[0, 2]:.1f}, "
                          f"{centre[1, 2]:.1f}) costs only {gain:.3f} px of RMS reprojection error (standard "
                          f"deviations {std['cx']:.1f}, {std['cy']:.1f} px understate this); add images with "
                          f"the board tilted in several directions, or use --fix-principal-point")
    for key, value, scale in (("fx", K[0, 0], K[0, 0]), ("fy", K[1, 1], K[1, 1]),
                              ("cx", K[0, 2], size[0]), ("cy", K[1, 2], size[1])):
        if fix_principal_point and key in ("cx", "cy"):
            continue
        if jackknife[key] > JACKKNIFE_LIMIT * scale:
            flags_text.append(f"{key} = {value:.1f} px changes by {jackknife[key]:.1f} px (leave-one-image-out "
                              f"standard deviation) depending on which image is left out")
    for key, value in zip(("k1", "k2", "p1", "p2", "k3"), d[:5]):
        if key in std and std[key] > abs(value) / 2:
            flags_text.append(f"{key} = {value:.5f} is not significant (standard deviation {std[key]:.5f})")
    return flags_text


def camera_name_from(paths: Sequence[str | Path]) -> str:
    """A camera name from the images' folder (``int_cam01_img`` -> ``cam01``) or file names."""
    folder = Path(paths[0]).parent.name
    for text in (folder, Path(paths[0]).stem):
        m = re.search(r"(cam(?:era)?[_-]?\d+)", text, flags=re.I)
        if m:
            return m.group(1).lower().replace("camera", "cam").replace("_", "").replace("-", "")
    return folder or "cam1"
