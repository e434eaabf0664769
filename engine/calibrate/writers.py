"""Calibration writers, the inverses of the readers in ``swarmcap.world``.

- ``anipose``: ``calibration.toml`` (one table per camera; translations in mm, or in
  metres as Anipose and Pose2Sim write them, with ``[metadata] units`` saying which);
- ``easymocap``: a folder with OpenCV FileStorage ``intri.yml`` (``K_``, ``dist_``,
  ``W_``/``H_``) and ``extri.yml`` (``R_`` Rodrigues, ``Rot_``, ``T_`` in metres);
- ``qualisys``: a ``.qca.txt`` XML as Qualisys Track Manager exports it, read back by
  ``swarmcap.world.qualisys`` (camera centre in mm, camera axes as rows of the rotation
  in Qualisys' y-up, looking-down-z convention, focal lengths and principal point in
  1/64 px, the image as ``fov_video``).

Every writer writes atomically; the EasyMocap pair is written into a temporary folder
and moved into place.
"""
from __future__ import annotations

import os
import shutil
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np

from ..world.atomic import current_umask, publish_permissions, write_text_atomic
from ..world.calibration import calibration_toml
from ..world.cameras import CameraGroup
from ..world.qualisys import SUBPIXELS

FORMATS = ("anipose", "easymocap", "qualisys")
_OPENCV_TO_QUALISYS = np.diag([1.0, -1.0, -1.0])


def anipose_text(group: CameraGroup, units: str = "mm") -> str:
    if units not in ("mm", "m"):
        raise ValueError(f"--units {units!r}: expected mm or m")
    if units == "mm":
        return calibration_toml(group)
    from ..world.cameras import Camera

    metres = CameraGroup(Camera(c.name, c.size, c.matrix, c.dist, c.rvec, c.tvec / 1000.0) for c in group)
    text = calibration_toml(metres)
    text = text.replace("translation (mm)", "translation (m)").replace('units = "mm"', 'units = "m"')
    return text


def write_easymocap(group: CameraGroup, folder: Path) -> None:
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
    try:
        fi = cv2.FileStorage(str(work / "intri.yml"), cv2.FILE_STORAGE_WRITE)
        fe = cv2.FileStorage(str(work / "extri.yml"), cv2.FILE_STORAGE_WRITE)
        for fs in (fi, fe):
            fs.startWriteStruct("names", cv2.FileNode_SEQ)
            for c in group:
                fs.write("", c.name)
            fs.endWriteStruct()
        for c in group:
            fi.write(f"K_{c.name}", c.matrix)
            fi.write(f"dist_{c.name}", c.dist.reshape(1, 5))
            fi.write(f"W_{c.name}", int(c.size[0]))
            fi.write(f"H_{c.name}", int(c.size[1]))
            fe.write(f"R_{c.name}", c.rvec.reshape(3, 1))
            fe.write(f"Rot_{c.name}", c.rotation)
            fe.write(f"T_{c.name}", (c.tvec / 1000.0).reshape(3, 1))
        fi.release()
        fe.release()
        for p in work.iterdir():
            publish_permissions(p)
        if folder.exists():
            for name in ("intri.yml", "extri.yml"):
                (folder / name).unlink(missing_ok=True)
            folder.mkdir(exist_ok=True)
            for p in work.iterdir():
                os.replace(p, folder / p.name)
            work.rmdir()
        else:
            os.chmod(work, 0o777 & ~current_umask())
            os.replace(work, folder)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise


def qualisys_text(group: CameraGroup) -> str:
    root = ET.Element("calibration", {"created": "swarmcap calibrate convert", "source": "swarmcap",
                                      "type": "regular"})
    ET.SubElement(root, "results", {"min-max-diff": "0.", "std-dev": "0."})
    cams = ET.SubElement(root, "cameras")
    for c in group:
        K = c.matrix
        R = _OPENCV_TO_QUALISYS @ c.rotation          # rows: the camera's axes, Qualisys convention
        centre = c.center
        cam = ET.SubElement(cams, "camera", {"active": "1", "serial": c.name, "viewrotation": "0",
                                             "model": "none", "avg-residual": "0"})
        w, h = c.size
        bounds = {"left": "0", "top": "0", "right": str(w - 1), "bottom": str(h - 1)}
        for tag in ("fov_marker", "fov_marker_max", "fov_video", "fov_video_max"):
            ET.SubElement(cam, tag, bounds)
        tr = {a: repr(float(v)) for a, v in zip("xyz", centre)}
        tr.update({f"r{i + 1}{j + 1}": repr(float(R[i, j])) for i in range(3) for j in range(3)})
        ET.SubElement(cam, "transform", tr)
        d = c.dist
        ET.SubElement(cam, "intrinsic", {
            "focalLengthU": repr(float(K[0, 0] * SUBPIXELS)), "focalLengthV": repr(float(K[1, 1] * SUBPIXELS)),
            "centerPointU": repr(float(K[0, 2] * SUBPIXELS)), "centerPointV": repr(float(K[1, 2] * SUBPIXELS)),
            "skew": repr(float(K[0, 1])), "radialDistortion1": repr(float(d[0])), "radialDistortion2": repr(float(d[1])),
            "radialDistortion3": repr(float(d[4])), "tangentalDistortion1": repr(float(d[2])),
            "tangentalDistortion2": repr(float(d[3])),
            "sensorMinU": "0", "sensorMinV": "0", "sensorMaxU": repr(float(w * SUBPIXELS)),
            "sensorMaxV": repr(float(h * SUBPIXELS))})
    ET.indent(root, space="  ")
    return "<?xml version='1.0' encoding='ASCII'?>\n" + ET.tostring(root, encoding="unicode") + "\n"


def write_calibration(group: CameraGroup, fmt: str, out: Path, units: str = "mm") -> None:
    if fmt == "anipose":
        write_text_atomic(out, anipose_text(group, units))
    elif fmt == "easymocap":
        write_easymocap(group, out)
    elif fmt == "qualisys":
        write_text_atomic(out, qualisys_text(group))
    else:
        raise ValueError(f"--to {fmt!r}: expected one of {', '.join(FORMATS)}")
