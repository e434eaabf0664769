"""Multi-camera recordings ("takes") on disk.

A take is a folder::

    calibration.toml                 world frame in mm, Z up, floor at z = 0
    views/<camera>/NNNNNN.png|.jpg   one image per frame index (or views/<camera>.mp4|.avi|...)
    background/<camera>.png          optional empty scene
    masks/<camera>/NNNNNN.png        optional foreground masks (0/255), used instead of
                                     background subtraction
    meta.toml                        optional: fps, ...
    init.csv, ground_truth.csv       optional joints, header frame,person,joint,x,y,z (or frame,joint,x,y,z; mm)
    body.toml                        optional subject dimensions

The PARSEC / Brown layout (``CAM1..4/imageNNNN.bmp``, ``FG1..4``, ``CALIB/CameraK.cal``)
loads as a take too; its masks come from ``FG*``.

Reading at a reduced size: ``images(i, scale=0.25)`` gives the views at 1/4 of the
cameras' size (``round(size x scale)``, as ``Camera.scaled``). JPEG files are then decoded
near that size by libjpeg's scaled IDCT (``cv2.IMREAD_REDUCED_COLOR_2/4/8``) and brought to
it exactly (``swarmcap.world.scaled_decode``: an odd size decodes one pixel larger); videos
are decoded by PyAV (FFmpeg), MJPEG and MPEG-4 part 2 at 1/2, 1/4 or 1/8 themselves
(``lowres``), and scaled and converted to BGR in one swscale pass (area averaging); other
images are read whole and left to the caller (``Preprocessor`` resizes them). Video views
are read sequentially, one decoder per camera.
"""
from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .body import Body, load_body
from .calibration import load_calibration
from .cameras import CameraGroup
from .joints_csv import JointTrack, read_joints_csv
from .frame_sources import (IMAGE_SUFFIXES, VIDEO_SUFFIXES, FrameSource, ImageSource, TakeError, _read_image,
                            optional_joints, read_meta, video_source)
from .trials import find_trial_layout, load_trial

log = logging.getLogger(__name__)

@dataclass
class Take:
    """A loaded take. ``images(i)`` and ``masks(i)`` give per-camera arrays of frame i."""

    path: Path
    cameras: CameraGroup
    frame_count: int
    fps: float
    meta: dict
    init: JointTrack | None
    ground_truth: JointTrack | None
    body: Body | None
    _views: list[FrameSource] = field(repr=False, default_factory=list)
    _masks: list[FrameSource] | None = field(repr=False, default=None)
    _backgrounds: list | None = field(repr=False, default=None)
    #: what the loader found and decided (layout, calibration file and units, size rules)
    notes: list[str] = field(default_factory=list)
    #: problems worth a user's attention that did not stop loading
    warnings: list[str] = field(default_factory=list)
    #: ground truth of each person in a take with several (lab ``people/person<k>/``),
    #: person 0 first (``ground_truth``); empty when the take has no per-person files
    people_truth: list[JointTrack] = field(default_factory=list)
    #: per camera, how many frames later its source is read than the take's frame index
    #: (time offsets, ``with_offsets``); None: in step
    _shift: list[int] | None = field(repr=False, default=None)

    def with_offsets(self, offsets: dict[str, float]) -> "Take":
        """The take with its cameras brought into step: ``offsets`` maps a camera name to its
        time offset in frames (its frame ``i`` shows the common time ``i + offset``, as
        ``swarmcap sync`` writes it; cameras not named: 0). Offsets are rounded to whole
        frames (frames dropped, none interpolated); the take's frame ``k`` is the common time
        ``k + max(offset)``, and it ends where the first camera does. The notes say so."""
        unknown = set(offsets) - set(self.cameras.names)
        if unknown:
            raise TakeError(f"{self.path}: time offsets for cameras the take lacks: {', '.join(sorted(unknown))} "
                            f"(cameras: {', '.join(self.cameras.names)})")
        whole = [int(round(float(offsets.get(n, 0.0)))) for n in self.cameras.names]
        first = max(whole)
        shift = [first - w for w in whole]
        count = self.frame_count - (max(whole) - min(whole))
        if count < 1:
            raise TakeError(f"{self.path}: time offsets {offsets} leave no frame that every camera shows")
        frac = [n for n in self.cameras.names if abs(float(offsets.get(n, 0.0)) - round(float(offsets.get(n, 0.0)))) > 1e-6]
        note = ("time offsets applied: " + ", ".join(f"{n} {w:+d}" for n, w in zip(self.cameras.names, whole))
                + f" frames; frame 0 is common time {first}; {count} of {self.frame_count} frames kept"
                + (f"; fractions rounded to whole frames ({', '.join(frac)})" if frac else ""))
        log.info("%s: %s", self.path, note)
        truth = [_track_from(t, first, count) for t in self.people_truth]
        gt, init = _track_from(self.ground_truth, first, count), _track_from(self.init, first, count)
        return Take(path=self.path, cameras=self.cameras, frame_count=count, fps=self.fps, meta=self.meta, init=init,
                    ground_truth=gt, body=self.body, _views=self._views, _masks=self._masks,
                    _backgrounds=self._backgrounds, notes=self.notes + [note], warnings=list(self.warnings),
                    people_truth=truth, _shift=shift)

    def _source_index(self, camera: int, i: int) -> int:
        return i + (self._shift[camera] if self._shift else 0)

    def _check_index(self, i: int) -> None:
        if not 0 <= i < self.frame_count:
            raise IndexError(f"{self.path}: frame {i} out of range 0..{self.frame_count - 1}")

    def _checked(self, img: np.ndarray, cam_index: int, what: str, i: int, scale: float | None = None) -> np.ndarray:
        cam = self.cameras[cam_index]
        size = cam.size if scale is None else (round(cam.size[0] * scale), round(cam.size[1] * scale))
        if (img.shape[1], img.shape[0]) != size:
            said = "calibration says" if scale is None else f"calibration at scale {scale:g} says"
            raise TakeError(f"{self.path}: {what} of camera {cam.name!r} at frame {i} is "
                            f"{img.shape[1]}x{img.shape[0]}, {said} {size[0]}x{size[1]}")
        return img

    def images(self, i: int, scale: float | None = None) -> list[np.ndarray]:
        """Images of frame ``i``, one per camera (uint8, BGR or gray).

        scale: when given (0.5, 0.25, 0.125), views that can be decoded at that size
        (JPEG files, videos) come at ``scale`` of the cameras' size, the others at full
        size; ``swarmcap.vision.preprocess.Preprocessor`` takes either."""
        self._check_index(i)
        return [self.image(k, i, scale) for k in range(len(self._views))]

    def image(self, camera: int, i: int, scale: float | None = None) -> np.ndarray:
        """Image of camera index ``camera`` at frame ``i`` (see ``images``); one camera's
        views may be read from one thread at a time, different cameras in parallel."""
        self._check_index(i)
        src = self._views[camera]
        j = self._source_index(camera, i)
        if scale is not None and src.reduces(scale):
            return self._checked(src.read(j, scale), camera, "image", i, scale)
        return self._checked(src.read(j), camera, "image", i)

    def close(self) -> None:
        """Close open video decoders (reopened when read again)."""
        for src in self._views:
            src.close()

    def masks(self, i: int) -> list[np.ndarray] | None:
        """Foreground masks of frame ``i`` (uint8, 0/255), or None when the take has none."""
        if self._masks is None:
            return None
        self._check_index(i)
        out = []
        for k, src in enumerate(self._masks):
            m = src.read(self._source_index(k, i))
            if m.ndim == 3:
                m = m[..., 0]
            out.append(self._checked(np.where(m > 127, 255, 0).astype(np.uint8), k, "mask", i))
        return out

    def backgrounds(self) -> list[np.ndarray] | None:
        return self._backgrounds

    def with_start(self, init: JointTrack | None = None, body: Body | None = None) -> "Take":
        """This take with start joints ``init`` and/or a ``body`` given from outside (``--init``,
        ``--body``): a new ``Take`` over the same views (close one of the two, not both)."""
        return replace(self, **{k: v for k, v in (("init", init), ("body", body)) if v is not None})


def read_offsets(source, root: Path | None = None) -> dict[str, float]:
    """Time offsets ``{camera: frames}``: a table (``offsets = {cam02 = 1.5}`` in meta.toml) or
    a JSON file as ``swarmcap sync`` writes it (a path relative to ``root`` when not absolute)."""
    import json

    if isinstance(source, dict):
        data, where = source, "meta.toml offsets"
    else:
        path = Path(source)
        if root is not None and not path.is_absolute() and not path.exists():
            path = Path(root) / path
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise TakeError(f"{path}: unreadable time offsets ({exc})") from None
        where = str(path)
    if not isinstance(data, dict) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                             and np.isfinite(v) for v in data.values()):
        raise TakeError(f"{where}: time offsets must map camera names to numbers of frames, got {data!r}")
    return {str(k): float(v) for k, v in data.items()}


def _track_from(track: JointTrack | None, first: int, count: int) -> JointTrack | None:
    """``track`` with its frames renumbered from ``first`` (those before it or past ``count`` dropped)."""
    if track is None or first == 0:
        return track
    keep = (track.frames >= first) & (track.frames < first + count)
    return JointTrack(frames=track.frames[keep] - first, names=track.names, joints=track.joints[keep])


def _load_parsec(root: Path) -> Take:
    """PARSEC/Brown layout; bodytrack's ``InitialPose.txt`` and ``BodyShapeParameters.txt``,
    when present, give ``init`` (frame 0) and ``body`` (see ``swarmcap.world.parsec``)."""
    cam_dirs = sorted((p for p in root.glob("CAM*") if p.is_dir()), key=lambda p: int(p.name[3:] or 0))
    cameras = load_calibration(root / "CALIB", size=None)
    if len(cam_dirs) != len(cameras):
        raise TakeError(f"{root}: {len(cam_dirs)} CAM folders but {len(cameras)} calibration files in CALIB")
    views = [ImageSource(d) for d in cam_dirs]
    masks = []
    for d in cam_dirs:
        fg = root / d.name.replace("CAM", "FG")
        if not fg.is_dir():
            raise TakeError(f"{fg}: foreground folder missing for {d.name}")
        masks.append(ImageSource(fg))
    count = _consistent_count(root, views + masks)
    from .parsec import BodytrackError, read_parsec_start
    from .pose import JOINT_NAMES

    try:
        start = read_parsec_start(root)
    except BodytrackError as exc:
        raise TakeError(str(exc)) from None
    meta = {"layout": "parsec"}
    notes = ["layout: PARSEC/Brown sequence (CAM*/, FG*/, CALIB/*.cal)", *cameras.notes, "masks: FG*/"]
    init = body = None
    if start is not None:
        meta["start"] = "bodytrack InitialPose.txt, BodyShapeParameters.txt"
        notes.append("start: bodytrack's InitialPose.txt (frame 0) and BodyShapeParameters.txt (body), converted")
        init = JointTrack(frames=np.array([0]), names=JOINT_NAMES, joints=start.joints[None])
        body = start.body
    return Take(path=root, cameras=cameras, frame_count=count, fps=float(read_meta(root / "meta.toml").get("fps", 30.0)),
                meta=meta, init=init, ground_truth=None, body=body, _views=views, _masks=masks, notes=notes)


def _consistent_count(root: Path, sources: list) -> int:
    counts = {len(s) for s in sources}
    if len(counts) != 1:
        detail = ", ".join(f"{getattr(s, 'folder', getattr(s, 'path', '?'))}: {len(s)}" for s in sources)
        raise TakeError(f"{root}: views have different frame counts ({detail})")
    return counts.pop()


def load_take(path: str | os.PathLike, calibration: str | os.PathLike | None = None) -> Take:
    """Open a recording folder: a swarmcap take, a PARSEC/Brown sequence, or a Pose2Sim,
    Anipose or EasyMocap trial as those tools lay it out (``swarmcap.world.trials``).

    calibration: a calibration file to use instead of the one the folder holds (trial
    layouts only).
    """
    root = Path(path)
    if not root.is_dir():
        raise TakeError(f"{root}: not a take folder")
    if (root / "CALIB").is_dir() and any(root.glob("CAM*")):
        return _load_parsec(root)
    calib = root / "calibration.toml"
    if not calib.exists() or not (root / "views").is_dir():
        layout = find_trial_layout(root)
        if layout is not None:
            return Take(**load_trial(root, layout, Path(calibration) if calibration is not None else None))
    if not calib.exists():
        raise TakeError(f"{calib}: missing (a take needs calibration.toml and views/; also read: Pose2Sim "
                        "trials (videos/ + calibration/), Anipose sessions (videos-raw/ + calibration/), "
                        "EasyMocap folders (intri.yml, extri.yml, videos/), PARSEC sequences)")
    cameras = load_calibration(calib)
    views = _views(root, cameras)
    masks = _masks(root, cameras)
    count = _consistent_count(root, views + (masks or []))
    backgrounds = _backgrounds(root, cameras)
    meta = read_meta(root / "meta.toml")
    fps = meta.get("fps", 25.0)
    if not isinstance(fps, (int, float)) or fps <= 0:
        raise TakeError(f"{root / 'meta.toml'}: fps must be a positive number, got {fps!r}")
    body = load_body(root / "body.toml") if (root / "body.toml").exists() else None
    notes = ["layout: swarmcap take (calibration.toml + views/)", *cameras.notes,
             f"{count} frames at {float(fps):g} fps ({'meta.toml' if 'fps' in meta else 'not stored: assumed'})"]
    notes += [f"{what}: {name}" for what, name in (("backgrounds", "background/"), ("masks", "masks/"))
              if (root / name).is_dir()]
    truth = optional_joints(root / "ground_truth.csv")
    people = _people_truth(root, truth)
    if people:
        notes.append(f"people: {len(people)} with ground truth (people/person<k>/ beside person 0's files)")
    return Take(path=root, cameras=cameras, frame_count=count, fps=float(fps), meta=meta,
                init=optional_joints(root / "init.csv"), ground_truth=truth,
                body=body, _views=views, _masks=masks, _backgrounds=backgrounds, notes=notes, people_truth=people)


def _views(root: Path, cameras) -> list:
    """The image source of each camera's view: ``views/<camera>/`` or a video beside it."""
    views = []
    for cam in cameras:
        folder = root / "views" / cam.name
        videos = [root / "views" / f"{cam.name}{s}" for s in VIDEO_SUFFIXES]
        if folder.is_dir():
            views.append(ImageSource(folder))
        elif (video := next((v for v in videos if v.exists()), None)) is not None:
            views.append(video_source(video))
        else:
            raise TakeError(f"{folder}: missing view of camera {cam.name!r} (no folder or video)")
    return views


def _masks(root: Path, cameras) -> list | None:
    """Each camera's masks, ``masks/<camera>/``, or None without ``masks/``."""
    if not (root / "masks").is_dir():
        return None
    masks = []
    for cam in cameras:
        folder = root / "masks" / cam.name
        if not folder.is_dir():
            raise TakeError(f"{folder}: masks/ exists but has no folder for camera {cam.name!r}")
        masks.append(ImageSource(folder))
    return masks


def _backgrounds(root: Path, cameras) -> list | None:
    """Each camera's empty-scene plate, ``background/<camera>.<ext>``, or None without ``background/``."""
    if not (root / "background").is_dir():
        return None
    backgrounds = []
    for cam in cameras:
        bg = next((root / "background" / f"{cam.name}{s}" for s in IMAGE_SUFFIXES
                   if (root / "background" / f"{cam.name}{s}").exists()), None)
        if bg is None:
            raise TakeError(f"{root / 'background'}: no background image for camera {cam.name!r}")
        img = _read_image(bg)
        if (img.shape[1], img.shape[0]) != cam.size:
            raise TakeError(f"{bg}: background is {img.shape[1]}x{img.shape[0]}, calibration says "
                            f"{cam.size[0]}x{cam.size[1]}")
        backgrounds.append(img)
    return backgrounds


def _people_truth(root: Path, person0: JointTrack | None) -> list[JointTrack]:
    """Person 0's ground truth and ``people/person1/ground_truth.csv``, ``person2``, ... in
    order, or [] when there is no ``people/`` folder."""
    folder = root / "people"
    if not folder.is_dir():
        return []
    if person0 is None:
        raise TakeError(f"{folder}: other people's ground truth without person 0's ({root / 'ground_truth.csv'})")
    out = [person0]
    while (path := folder / f"person{len(out)}" / "ground_truth.csv").exists():
        out.append(read_joints_csv(path))
    if len(out) == 1:
        raise TakeError(f"{folder}: no person1/ground_truth.csv")
    return out


def bundled_parsec() -> Path:
    """Path of the bundled PARSEC sequenceB (2 frames, 4 real cameras)."""
    from importlib import resources

    return Path(str(resources.files("swarmcap").joinpath("data/parsec_sequenceB")))
