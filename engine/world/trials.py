"""Recordings in other tools' folder layouts, opened as they are shipped.

Layouts (the first that fits wins):

- **Pose2Sim trial**: ``videos/`` (one video or image folder per camera) and a
  ``calibration/`` folder in the trial or in its parent (the session);
- **Anipose session**: ``videos-raw/`` and ``calibration/calibration.toml`` (here or in the
  parent);
- **EasyMocap**: ``intri.yml`` and ``extri.yml`` beside ``videos/`` (or ``images/<camera>/``).

Rules, each stated in the take's ``notes`` or ``warnings`` when it applies:

- *Which calibration*: a calibration folder may hold several files (Pose2Sim keeps the
  Qualisys export beside its own TOML conversion). The camera system's export
  (Qualisys ``.qca.txt``) is read first, then TOML (Pose2Sim/Anipose), then EasyMocap YAML;
  two files of the same kind are ambiguous (an error: pass ``calibration=``). Any other
  calibration found is compared with the one read, and a difference is a warning.
- *Which video is which camera*: names are compared lower-case without punctuation
  (``cam_01`` is ``cam01.mp4``), else by the number in the name; a camera without a
  video is an error, a video without a camera is ignored with a warning.
- *Sizes*: a video up to 15 px narrower or shorter than its calibration (codecs pad frames
  to 16-px blocks and re-encoding crops that padding, at the right and bottom) keeps the
  calibration's pixel coordinates, and its frames are padded back with their edge pixels;
  a video at exactly 1/2, 1/4 or 1/8 of the calibration's size is taken as downscaled and
  its camera scaled to it; any other difference is an error naming both sizes.
- *Time*: every video must have the same number of frames and the same frame rate (from
  the file); image folders take ``fps`` from ``meta.toml`` (30 when absent, noted).
"""
from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .body import load_body
from .calibration import CalibrationError, load_calibration
from .cameras import CameraGroup
from .frame_sources import (IMAGE_SUFFIXES, VIDEO_SUFFIXES, FrameSource, ImageSource, TakeError, optional_joints,
                            read_meta, video_source)

log = logging.getLogger(__name__)

#: Largest crop (px) that the size rule takes for codec padding.
MAX_PADDING_PX = 15
DOWNSCALES = (0.5, 0.25, 0.125)
#: Calibrations that differ by more than these are reported: centre (mm), focal (relative), k1.
_AGREE_MM, _AGREE_FOCAL, _AGREE_K1 = 5.0, 0.005, 0.005


@dataclass(frozen=True)
class TrialLayout:
    """Where a recording keeps its views and calibration."""

    kind: str                  # "pose2sim" | "anipose" | "easymocap"
    views: Path                # folder of per-camera videos or image folders
    calibration: Path          # a calibration folder (pose2sim, anipose) or file (easymocap)


def _calibration_folder(root: Path) -> Path | None:
    for base in (root, root.parent):
        if (base / "calibration").is_dir():
            return base / "calibration"
    return None


def find_trial_layout(root: Path) -> TrialLayout | None:
    """The layout of ``root``, or None when it is none of those above."""
    if (root / "intri.yml").is_file() and (root / "extri.yml").is_file():
        views = root / "videos" if (root / "videos").is_dir() else root / "images"
        if views.is_dir():
            return TrialLayout("easymocap", views, root / "intri.yml")
    calib = _calibration_folder(root)
    if calib is not None and (root / "videos-raw").is_dir():
        return TrialLayout("anipose", root / "videos-raw", calib)
    if calib is not None and (root / "videos").is_dir():
        return TrialLayout("pose2sim", root / "videos", calib)
    return None


# ---------------------------------------------------------------- calibration

_KIND_ORDER = ("qualisys", "toml", "easymocap")


def _calibration_kind(path: Path) -> str | None:
    name = path.name.lower()
    if name.endswith(".qca.txt") or (name.endswith(".txt") and path.read_bytes()[:64].lstrip().startswith(b"<?xml")):
        return "qualisys"
    if name.endswith(".toml"):
        return "toml"
    if name == "intri.yml":
        return "easymocap"
    return None


def _differences(a: CameraGroup, b: CameraGroup) -> list[str]:
    if len(a) != len(b):
        return [f"{len(b)} cameras against {len(a)}"]
    out = []
    for ca, cb in zip(a, b):
        if (d := float(np.linalg.norm(ca.center - cb.center))) > _AGREE_MM:
            out.append(f"{cb.name}: centre {d:.0f} mm away")
        if abs(cb.matrix[0, 0] / ca.matrix[0, 0] - 1) > _AGREE_FOCAL:
            out.append(f"{cb.name}: focal {cb.matrix[0, 0]:.1f} px against {ca.matrix[0, 0]:.1f}")
        if abs(cb.dist[0] - ca.dist[0]) > _AGREE_K1:
            out.append(f"{cb.name}: k1 {cb.dist[0]:.5f} against {ca.dist[0]:.5f}")
    return out


def read_trial_calibration(layout: TrialLayout, explicit: Path | None = None) -> tuple[CameraGroup, list[str], list[str]]:
    """The trial's cameras, with notes and warnings (see the module's rules)."""
    notes: list[str] = []
    warnings: list[str] = []
    if explicit is not None:
        group = load_calibration(explicit)
        return group, [f"calibration: {explicit} (given)", *group.notes], warnings
    if layout.calibration.is_file():
        group = load_calibration(layout.calibration)
        return group, [f"calibration: {layout.calibration}", *group.notes], warnings
    found: dict[str, list[Path]] = {}
    for p in sorted(layout.calibration.iterdir()):
        if p.is_file() and (kind := _calibration_kind(p)) is not None:
            found.setdefault(kind, []).append(p)
    if not found:
        raise TakeError(f"{layout.calibration}: no calibration file (.qca.txt, .toml or intri.yml/extri.yml)")
    kind = next(k for k in _KIND_ORDER if k in found)
    if len(found[kind]) > 1:
        raise TakeError(f"{layout.calibration}: {len(found[kind])} calibrations of one kind "
                        f"({', '.join(p.name for p in found[kind])}); choose one with --calibration")
    chosen = found[kind][0]
    try:
        group = load_calibration(chosen)
    except CalibrationError as exc:
        raise TakeError(str(exc)) from None
    others = [p for k in _KIND_ORDER if k != kind for p in found.get(k, [])]
    notes.append(f"calibration: {chosen}" + (f" (read first of {1 + len(others)}: the camera system's own export "
                                              "before conversions)" if others else ""))
    notes += group.notes
    for other in others:
        try:
            alt = load_calibration(other)
        except CalibrationError as exc:
            warnings.append(f"{other.name}: not readable, ignored ({exc})")
            continue
        diff = _differences(group, alt)
        if diff:
            warnings.append(f"{other.name} differs from {chosen.name}, which is used: " + "; ".join(diff))
        else:
            notes.append(f"{other.name} agrees with {chosen.name}")
    return group, notes, warnings


# ---------------------------------------------------------------- views

def _key(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", name.lower())


def _number(name: str) -> int | None:
    m = re.findall(r"\d+", name)
    return int(m[-1]) if m else None


def _view_entries(folder: Path) -> dict[str, Path]:
    """Camera-ish name -> video file or image folder, in ``folder``."""
    out: dict[str, Path] = {}
    for p in sorted(folder.iterdir()):
        if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES:
            out[p.stem] = p
        elif p.is_dir() and any(q.suffix.lower() in IMAGE_SUFFIXES for q in p.iterdir()):
            out[p.name] = p
    return out


def match_views(cameras: CameraGroup, entries: dict[str, Path], where: Path) -> tuple[list[Path], list[str]]:
    """One view per camera, in camera order, and the warnings of the match."""
    by_key = {_key(n): p for n, p in entries.items()}
    chosen: list[Path | None] = [by_key.get(_key(c.name)) for c in cameras]
    if any(p is None for p in chosen):
        by_number = {}
        for n, p in entries.items():
            by_number.setdefault(_number(n), []).append(p)
        for k, cam in enumerate(cameras):
            if chosen[k] is None and (num := _number(cam.name)) is not None and len(by_number.get(num, [])) == 1:
                chosen[k] = by_number[num][0]
    missing = [c.name for c, p in zip(cameras, chosen) if p is None]
    if missing:
        have = ", ".join(p.name for p in entries.values()) or "nothing"
        raise TakeError(f"{where}: no video for camera(s) {', '.join(repr(m) for m in missing)} named in the "
                        f"calibration (found: {have})")
    if len(set(chosen)) != len(chosen):
        raise TakeError(f"{where}: two cameras matched the same video ({', '.join(str(p.name) for p in chosen)})")
    warnings = [f"{p.name}: no camera of that name in the calibration; ignored"
                for p in entries.values() if p not in chosen]
    return chosen, warnings


class _PaddedSource:
    """Frames padded at the right and bottom with their edge pixels (codec padding undone)."""

    def __init__(self, source: FrameSource, size: tuple[int, int]):
        self.source, self.size = source, size
        self.fps = getattr(source, "fps", None)
        self._dw, self._dh = size[0] - source.size[0], size[1] - source.size[1]

    def __len__(self) -> int:
        return len(self.source)

    def reduces(self, scale: float | None) -> bool:
        """Whether ``read(i, scale)`` decodes at ``scale`` (as the wrapped source does)."""
        return bool(self.source.reduces(scale))

    def read(self, i: int, scale: float | None = None) -> np.ndarray:
        """Frame ``i`` padded back to the calibration's size, or to its size at ``scale``
        when the source decodes at that scale."""
        if scale is not None and self.reduces(scale):
            img = self.source.read(i, scale)
            w, h = max(1, round(self.size[0] * scale)), max(1, round(self.size[1] * scale))
            dw, dh = w - img.shape[1], h - img.shape[0]
            if dw < 0 or dh < 0:
                return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
            return cv2.copyMakeBorder(img, 0, dh, 0, dw, cv2.BORDER_REPLICATE)
        img = self.source.read(i)
        return cv2.copyMakeBorder(img, 0, self._dh, 0, self._dw, cv2.BORDER_REPLICATE)

    def close(self) -> None:
        self.source.close()


def _frame_size(source) -> tuple[int, int]:
    if getattr(source, "size", None):
        return source.size
    img = source.read(0)
    source.size = (img.shape[1], img.shape[0])
    return source.size


def fit_sizes(cameras: CameraGroup, sources: list, paths: list[Path]) -> tuple[CameraGroup, list, list[str]]:
    """Apply the size rule; returns the cameras, the (wrapped) sources and the warnings."""
    cams, out, warnings = [], [], []
    for cam, src, path in zip(cameras, sources, paths):
        (w, h), (cw, ch) = _frame_size(src), cam.size
        if (w, h) == (cw, ch):
            cams.append(cam)
            out.append(src)
        elif 0 <= cw - w <= MAX_PADDING_PX and 0 <= ch - h <= MAX_PADDING_PX:
            warnings.append(f"{path.name}: {w}x{h}, calibration {cam.name!r} says {cw}x{ch}; taken as codec "
                            f"padding cropped at the right/bottom: pixel coordinates kept, frames padded back "
                            f"by {cw - w} x {ch - h} px")
            cams.append(cam)
            out.append(_PaddedSource(src, (cw, ch)))
        elif (f := next((f for f in DOWNSCALES if (round(cw * f), round(ch * f)) == (w, h)), None)) is not None:
            warnings.append(f"{path.name}: {w}x{h} is {f:g} of the calibration's {cw}x{ch}: camera scaled to it")
            cams.append(cam.scaled(f))
            out.append(src)
        else:
            raise TakeError(f"{path}: frames are {w}x{h} but calibration camera {cam.name!r} is {cw}x{ch}; "
                            f"only codec padding (up to {MAX_PADDING_PX} px) or exact 1/2, 1/4, 1/8 downscales "
                            "are reconciled")
    return CameraGroup(cams, cameras.notes), out, warnings


def _timing(sources: list, paths: list[Path], root: Path, meta: dict) -> tuple[int, float, list[str]]:
    counts = [len(s) for s in sources]
    if len(set(counts)) != 1:
        detail = ", ".join(f"{p.name}: {n}" for p, n in zip(paths, counts))
        raise TakeError(f"{root}: views have different numbers of frames ({detail})")
    rates = [getattr(s, "fps", None) for s in sources]
    notes = []
    if all(r for r in rates):
        if max(rates) - min(rates) > 0.01:
            detail = ", ".join(f"{p.name}: {r:g} fps" for p, r in zip(paths, rates))
            raise TakeError(f"{root}: views have different frame rates ({detail})")
        fps = float(np.mean(rates))
        notes.append(f"{counts[0]} frames at {fps:g} fps (from the videos)")
    else:
        fps = float(meta.get("fps", 30.0))
        notes.append(f"{counts[0]} frames at {fps:g} fps ({'meta.toml' if 'fps' in meta else 'not stored: assumed'})")
    return counts[0], fps, notes


def load_trial(root: Path, layout: TrialLayout, calibration: Path | None = None) -> dict:
    """A recording of one of this module's layouts: the fields of its ``Take``
    (``swarmcap.world.take.load_take`` makes the take of them)."""
    cameras, notes, warnings = read_trial_calibration(layout, calibration)
    notes.insert(0, f"layout: {layout.kind} ({layout.views.name}/ + {layout.calibration.name})")
    paths, match_warnings = match_views(cameras, _view_entries(layout.views), layout.views)
    warnings += match_warnings
    sources = [video_source(p) if p.is_file() else ImageSource(p) for p in paths]
    cameras, sources, size_warnings = fit_sizes(cameras, sources, paths)
    warnings += size_warnings
    meta = read_meta(root / "meta.toml")
    count, fps, time_notes = _timing(sources, paths, root, meta)
    notes += time_notes
    for w in warnings:
        log.warning("%s: %s", root, w)
    for n in notes:
        log.info("%s: %s", root, n)
    body = load_body(root / "body.toml") if (root / "body.toml").exists() else None
    return dict(path=root, cameras=cameras, frame_count=count, fps=fps, meta={"layout": layout.kind, **meta},
                init=optional_joints(root / "init.csv"), ground_truth=optional_joints(root / "ground_truth.csv"),
                body=body, _views=sources, notes=notes, warnings=warnings)
