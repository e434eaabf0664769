"""``swarmcap sync RECORDING --out offsets.json``: each camera's time offset, from the person's motion."""
from __future__ import annotations

import argparse
import json
from pathlib import Path


def main(argv: list[str]) -> int:
    from ..calibrate.landmarks import cached_landmarks
    from ..calibrate.sync import find_offsets
    from ..world.atomic import write_text_atomic
    from ..world.take import load_take

    p = argparse.ArgumentParser(prog="swarmcap sync", description=__doc__)
    p.add_argument("recording", help="a take or trial folder")
    p.add_argument("--out", required=True, help='JSON to write: {"<camera>": offset in frames}, the first camera 0; '
                                                "frame i of a camera shows the common time i + offset")
    p.add_argument("--calibration", help="calibration to use instead of the recording's (its intrinsics undistort "
                                         "the landmarks)")
    p.add_argument("--use-poses", action="store_true", help="judge the offsets under the calibration's epipolar "
                                                            "geometry instead of one fitted to the landmarks")
    p.add_argument("--max-offset", type=int, default=10, help="search range in frames, each way (default 10)")
    p.add_argument("--frames", help="START:END of the frames used (default all)")
    p.add_argument("--landmarks", help="landmarks cache (.npz; default beside --out); reused when it fits")
    p.add_argument("--report", help="JSON report with the cost curves (default <out>.report.json)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    from .calibrate_cmd import _frames

    take = load_take(args.recording, calibration=args.calibration)
    frames = _frames(args.frames, 1, take.frame_count)
    out = Path(args.out)
    cache = Path(args.landmarks) if args.landmarks else out.with_name(out.stem + ".landmarks.npz")
    track = cached_landmarks(take, frames, cache, progress=not args.quiet)
    res = find_offsets(track, take.cameras, max_offset=args.max_offset, use_poses=args.use_poses)
    res.write(out)
    report = Path(args.report) if args.report else out.with_name(out.stem + ".report.json")
    write_text_atomic(report, json.dumps({"offsets": res.offsets, "confidence": res.confidence,
                                          "pair_offsets": res.pair_offsets, "loop_residual": res.loop_residual,
                                          "pairs": res.pairs, "cost_px": res.cost, "warnings": res.warnings},
                                         indent=1) + "\n")
    print(f"offsets of {len(res.offsets)} cameras from the person's motion over {len(frames)} frames "
          f"({'the calibration' if args.use_poses else 'a geometry fitted to the landmarks'}):")
    for name, o in res.offsets.items():
        print(f"  {name}: {o:+.2f} frames (confidence {res.confidence[name]:.2f})")
    for w in res.warnings:
        print(f"  ! {w}")
    print(f"wrote {out} and {report}")
    return 0
