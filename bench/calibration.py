"""Calibration from the person (``swarmcap.calibrate.extrinsics``, ``swarmcap.calibrate.sync``)
against the Qualisys calibration of the bundled Pose2Sim balancing trial.

- **Extrinsics**: the cameras placed from the videos alone (BlazePose landmarks of all 100
  frames), with the trial's own checkerboard intrinsics (``calibrate_intrinsics`` on
  ``calibration/intrinsics/``) and, to separate the poses from the intrinsics, with
  Qualisys's intrinsics; each camera's rotation (deg) and centre (mm) error after one
  similarity (``compare_rigs``), and after a rigid motion only, the scale then coming from
  the person's height (1.72 m, as a user would type it).
- **Sync**: views shifted by whole and fractional frames (the landmark series resampled,
  ``sync.shifted``), the offsets found again, under a geometry fitted to the landmarks and
  under Qualisys's; the error of each offset against the shift (frames), and the offsets of
  the unshifted recording (in sync: 0).

The landmarks are found once and kept in ``--cache`` (an ``.npz``).

``python -m swarmcap.bench.calibration --json bench/results/calib_person.json``
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from swarmcap.calibrate.extrinsics import ExtrinsicsConfig, calibrate_extrinsics, compare_rigs
from swarmcap.calibrate.intrinsics import Board, calibrate_intrinsics
from swarmcap.calibrate.landmarks import cached_landmarks
from swarmcap.calibrate.sync import SyncError, find_offsets, shifted
from swarmcap.world.calibration import load_calibration
from swarmcap.world.cameras import Camera, CameraGroup
from swarmcap.world.recordings import bundled_recording
from swarmcap.world.take import load_take

from .common import metadata, print_table, write_json

HEIGHT_M = 1.72
SHIFTS = ({}, {"cam02": 3.0}, {"cam03": -7.0}, {"cam04": 10.0}, {"cam02": 1.0, "cam04": -5.0},
          {"cam03": 2.5}, {"cam02": -4.25, "cam03": 6.75})


def _checkerboard(root: Path, names) -> CameraGroup:
    board = Board.parse("4x7", 60.0)
    cams = []
    for n in names:
        images = sorted((root / "calibration" / "intrinsics" / f"int_{n}_img").glob("*.jpg"))
        cams.append(calibrate_intrinsics(images, board, n).camera)
    return CameraGroup(cams)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--json", help="write the results here")
    p.add_argument("--cache", default=str(Path.home() / ".cache" / "swarmcap" / "balancing_landmarks.npz"),
                   help="landmarks cache (.npz)")
    p.add_argument("--skip-sync", action="store_true")
    args = p.parse_args(argv)
    root = bundled_recording("pose2sim_balancing")
    take = load_take(root)
    qualisys = take.cameras
    Path(args.cache).parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    track = cached_landmarks(take, range(take.frame_count), args.cache, progress=False)
    landmark_s = time.perf_counter() - t0
    rows = []
    intrinsics = {"checkerboard": _checkerboard(root, qualisys.names),
                  "qualisys": CameraGroup(Camera(c.name, c.size, c.matrix, c.dist) for c in qualisys)}
    for what, cams in intrinsics.items():
        t0 = time.perf_counter()
        res = calibrate_extrinsics(track, cams, ExtrinsicsConfig(height_mm=1000 * HEIGHT_M))
        secs = time.perf_counter() - t0
        for scaled in (True, False):
            cmp = compare_rigs(res.cameras, qualisys, with_scale=scaled)
            for name in qualisys.names:
                rows.append({"what": "extrinsics", "intrinsics": what,
                             "alignment": "similarity" if scaled else f"rigid, scale from height {HEIGHT_M} m",
                             "camera": name, "rotation_deg": cmp[name]["rotation_deg"],
                             "centre_mm": cmp[name]["centre_mm"],
                             "reprojection_median_px": res.per_camera[name]["median"],
                             "similarity_scale": cmp["_similarity"]["scale"], "seconds": secs})
        print(f"\nextrinsics with {what} intrinsics ({secs:.0f} s; warnings: {res.warnings or 'none'})")
    print_table([r for r in rows if r["what"] == "extrinsics"],
                [("intrinsics", "intrinsics", "s"), ("alignment", "alignment", "s"), ("camera", "camera", "s"),
                 ("rotation_deg", "rotation deg", ".2f"), ("centre_mm", "centre mm", ".0f"),
                 ("reprojection_median_px", "reproj. median px", ".1f"), ("similarity_scale", "scale", ".3f")])
    if not args.skip_sync:
        sync_rows = []
        for geometry in ("fitted", "qualisys"):
            for shift in SHIFTS:
                truth = {n: float(shift.get(n, 0.0)) for n in qualisys.names}
                try:
                    res = find_offsets(shifted(track, shift) if shift else track, qualisys, max_offset=12,
                                       use_poses=geometry == "qualisys")
                except SyncError as exc:
                    sync_rows.append({"what": "sync", "geometry": geometry, "shift": str(shift), "error": str(exc)})
                    continue
                for n in qualisys.names[1:]:
                    sync_rows.append({"what": "sync", "geometry": geometry, "shift": str(shift) or "none",
                                      "camera": n, "true": truth[n], "found": res.offsets[n],
                                      "error_frames": res.offsets[n] - truth[n], "confidence": res.confidence[n]})
        print("\nsync: offsets found against the shifts (frames)")
        print_table([r for r in sync_rows if "camera" in r],
                    [("geometry", "geometry", "s"), ("shift", "shift", "s"), ("camera", "camera", "s"),
                     ("true", "true", ".2f"), ("found", "found", ".2f"), ("error_frames", "error", "+.2f"),
                     ("confidence", "conf.", ".2f")])
        for geometry in ("fitted", "qualisys"):
            errs = np.array([abs(r["error_frames"]) for r in sync_rows if r.get("geometry") == geometry and "camera" in r])
            if len(errs):
                print(f"  {geometry}: |error| median {np.median(errs):.2f}, max {errs.max():.2f} frames; "
                      f"{np.mean(errs <= 0.25):.0%} within 0.25 frame")
        rows += sync_rows
    if args.json:
        meta = metadata()
        meta["landmark_seconds"] = landmark_s
        meta["note"] = ("the Qualisys calibration is the reference; BlazePose (cv2.dnn) landmarks of all 100 frames; "
                        f"scale from the person's height {HEIGHT_M} m; sync shifts resample the landmark series")
        write_json(args.json, rows, meta, "calib_person")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
