"""The lab takes that the demo and the accuracy benchmark use, rendered once into a cache.

Each is a bundled real recording (two walks, and CMU 49_19: a person standing and
moving the arms) placed on one of the paper's two paths, rendered at
``render_scale`` of 1920x1080 (0.5: 960x540), so that tracking at take scale 1/2 works
on 480x270 images, 1/4 of the paper's full resolution as in its Tables 3-4.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

@dataclass(frozen=True)
class LabTake:
    """One standard lab take: a bundled ``motion`` placed on ``path`` ("straight" or
    "diagonal"), worn by the ``subject`` preset varied by ``seed`` (``swarmcap.lab.subject``),
    its first ``frames`` frames at 25 fps (None: all).

    chosen: what was chosen on this take, i.e. the settings or fixes whose choice looked at
    its errors (short names; the README's "Accuracy" sections say how). An empty tuple
    means held out: nothing was ever chosen on it.
    """

    motion: str
    path: str
    chosen: tuple[str, ...]
    subject: str = "average"
    seed: int = 0
    frames: int | None = None

    @property
    def held_out(self) -> bool:
        return not self.chosen


#: Chosen on all four walk takes, before the tuning / held-out split: RAPSO's smoothing
#: ("every") and loop ("1..K"), the arm radii, Sigma_0 of the arms, the edge weight w2.
_WALKS = ("rapso smoothing", "rapso loop", "arm radii", "arm Sigma_0", "edge weight w2")
#: Chosen on the CMU 02_01 walks only (the tuning takes): the edge band, Canny thresholds
#: and d_max (kept), larger arm Sigma_0 and w2 = 2 (rejected).
_TUNING = ("edge band", "canny thresholds", "d_max")
#: The limb-swap check of the recovery (``swarmcap.track.recovery``): made looking at the
#: lost runs of CMU straight (per frame), its size chosen there; checked against the target
#: (no frame over 70 mm over 10 seeds) on the four walks.
_RECOVERY = ("limb-swap check",)

STANDARD_TAKES: dict[str, LabTake] = {
    "cmu_straight": LabTake("cmu_02_01/02_01.amc", "straight", _WALKS + _TUNING + _RECOVERY),
    "cmu_diagonal": LabTake("cmu_02_01/02_01.amc", "diagonal", _WALKS + _TUNING + _RECOVERY),
    "opensim_straight": LabTake("opensim_rajagopal_walk/motion_capture_walk.trc", "straight", _WALKS + _RECOVERY),
    "opensim_diagonal": LabTake("opensim_rajagopal_walk/motion_capture_walk.trc", "diagonal", _WALKS + _RECOVERY),
    "cmu49_straight": LabTake("cmu_49_19/49_19.amc", "straight", ()),
    "cmu49_diagonal": LabTake("cmu_49_19/49_19.amc", "diagonal", ()),
    # never looked at before their one measurement: another subject (slim, girths and
    # clothes of seed 7) doing the first 60 frames (2.4 s) of CMU 49_19's arm movements
    "cmu49slim_straight": LabTake("cmu_49_19/49_19.amc", "straight", (), subject="slim", seed=7, frames=60),
    "cmu49slim_diagonal": LabTake("cmu_49_19/49_19.amc", "diagonal", (), subject="slim", seed=7, frames=60),
}
#: Takes whose errors tuned the settings (edge band, Canny thresholds, d_max, ...).
TUNING_TAKES = ("cmu_straight", "cmu_diagonal")
#: Takes that nothing was chosen on.
HELD_OUT_TAKES = tuple(n for n, t in STANDARD_TAKES.items() if t.held_out)
RENDER_SCALE = 0.5


def standard_take(name: str, root: str | Path = "runs/takes", render_scale: float = RENDER_SCALE, seed: int | None = None,
                  frames: int | None = None, progress: bool = True, image_format: str = "png",
                  codec: str = "h264") -> Path:
    """Path of a standard lab take under ``root``, rendering it first if it is not there.

    seed: the subject's and the noise's (default: the take's own); frames: the first N
    (default: the take's). image_format: "png" (lossless, the accuracy benchmark's), "jpeg"
    or "mp4" (as cameras deliver them; see ``swarmcap.lab.synth``); codec: the mp4's
    ("h264" or "mpeg4")."""
    from .synth import make_take
    from ..mocap import bundled

    if name not in STANDARD_TAKES:
        raise KeyError(f"unknown standard take {name!r}; known: {', '.join(STANDARD_TAKES)}")
    spec = STANDARD_TAKES[name]
    seed = spec.seed if seed is None else seed
    frames = spec.frames if frames is None else frames
    suffix = (f"_{frames}f" if frames else "") + ("" if image_format == "png" else f"_{image_format}")
    suffix += "_mpeg4" if image_format == "mp4" and codec == "mpeg4" else ""
    folder = Path(root) / f"{name}_x{render_scale:g}_s{seed}{suffix}"
    if not (folder / "calibration.toml").exists():
        if progress:
            print(f"rendering lab take {name} into {folder} (once)", flush=True)
        make_take(bundled(spec.motion), folder, frames=frames, path=spec.path, scale=render_scale,
                  subject=spec.subject, seed=seed,
                  progress=progress, image_format=image_format, codec=codec)
    return folder
