"""Qualisys Track Manager calibrations (``.qca.txt``, XML) as a ``CameraGroup``.

One ``<camera>`` element per camera (``serial`` names it), with:

- ``<transform x y z r11 .. r33>``: the camera centre in the world (mm) and a rotation
  whose rows are the camera's axes in Qualisys' camera convention (y up, looking down -z);
  OpenCV's world-to-camera rotation is ``diag(1, -1, -1) @ R``;
- ``<intrinsic>``: ``focalLengthU/V`` and ``centerPointU/V`` in sub-pixel units of 1/64 px,
  ``radialDistortion1..3`` and ``tangentalDistortion1..2`` on normalised coordinates (the
  OpenCV model's k1, k2, k3, p1, p2);
- ``<fov_video left right top bottom>``: the image, inclusive pixel bounds.

Only ``viewrotation="0"`` is supported (a rotated sensor is an error naming the camera).
"""
from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from .cameras import Camera, CameraGroup, rotation_to_rvec

#: Qualisys stores focal lengths and principal points in 1/64 pixel.
SUBPIXELS = 64.0
#: Qualisys camera axes (y up, looking along -z) to OpenCV's (y down, looking along +z).
_QUALISYS_TO_OPENCV = np.diag([1.0, -1.0, -1.0])


class QualisysError(ValueError):
    """A malformed ``.qca.txt``; the message names the file, camera and field."""


def _float(elem: ET.Element, key: str, source: str, cam: str, default: float | None = None) -> float:
    text = elem.get(key)
    if text is None:
        if default is not None:
            return default
        raise QualisysError(f"{source}: camera {cam!r}: <{elem.tag}> lacks attribute {key!r}")
    try:
        value = float(text)
    except ValueError:
        raise QualisysError(f"{source}: camera {cam!r}: <{elem.tag} {key}={text!r}> is not a number") from None
    if not np.isfinite(value):
        raise QualisysError(f"{source}: camera {cam!r}: <{elem.tag} {key}> is not finite")
    return value


def _child(elem: ET.Element, tag: str, source: str, cam: str) -> ET.Element:
    child = elem.find(tag)
    if child is None:
        raise QualisysError(f"{source}: camera {cam!r}: missing <{tag}>")
    return child


def read_qualisys(path: str | os.PathLike) -> CameraGroup:
    """Cameras of a ``.qca.txt``, in camera order of the file; active cameras only."""
    path = Path(path)
    source = str(path)
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise QualisysError(f"{source}: not a readable Qualisys calibration: {exc}") from None
    if root.tag != "calibration":
        raise QualisysError(f"{source}: root element is <{root.tag}>, expected <calibration>")
    cameras = []
    for k, elem in enumerate(root.iter("camera")):
        name = elem.get("serial") or f"cam{k + 1}"
        if elem.get("active", "1") != "1":
            continue
        if elem.get("viewrotation", "0") not in ("0", ""):
            raise QualisysError(f"{source}: camera {name!r}: viewrotation={elem.get('viewrotation')!r} "
                                "(rotated sensors) is not supported")
        tr = _child(elem, "transform", source, name)
        centre = np.array([_float(tr, a, source, name) for a in "xyz"])
        R = np.array([[_float(tr, f"r{i}{j}", source, name) for j in (1, 2, 3)] for i in (1, 2, 3)])
        world_to_cam = _QUALISYS_TO_OPENCV @ R
        try:
            rvec = rotation_to_rvec(world_to_cam, name)
        except ValueError as exc:
            raise QualisysError(f"{source}: <transform>: {exc}") from None
        intr = _child(elem, "intrinsic", source, name)
        fu, fv = (_float(intr, f"focalLength{a}", source, name) / SUBPIXELS for a in "UV")
        cu, cv = (_float(intr, f"centerPoint{a}", source, name) / SUBPIXELS for a in "UV")
        skew = _float(intr, "skew", source, name, default=0.0)
        k1, k2, k3 = (_float(intr, f"radialDistortion{i}", source, name, default=0.0) for i in (1, 2, 3))
        p1, p2 = (_float(intr, f"tangentalDistortion{i}", source, name, default=0.0) for i in (1, 2))
        fov = _child(elem, "fov_video", source, name)
        width = int(_float(fov, "right", source, name) - _float(fov, "left", source, name) + 1)
        height = int(_float(fov, "bottom", source, name) - _float(fov, "top", source, name) + 1)
        K = np.array([[fu, skew, cu], [0.0, fv, cv], [0.0, 0.0, 1.0]])
        try:
            cameras.append(Camera(name=name, size=(width, height), matrix=K, dist=[k1, k2, p1, p2, k3],
                                  rvec=rvec, tvec=-world_to_cam @ centre))
        except ValueError as exc:
            raise QualisysError(f"{source}: {exc}") from None
    if not cameras:
        raise QualisysError(f"{source}: no active <camera> elements")
    return CameraGroup(cameras)
