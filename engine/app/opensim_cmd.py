"""``swarmcap opensim RUN --out DIR``: OpenSim's ScaleTool and inverse kinematics on a run.

A run of several people scales and solves each person on their own, into
``DIR/person<k>/`` (the files of a single-person run); ``DIR`` is replaced when every
person is done, so a failure leaves nothing half-written.
"""
from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

from .export_cmd import add_processing_options, is_several, prepared_people


def main(argv: list[str]) -> int:
    from tqdm import tqdm

    from ..export import opensim as osim
    from ..export.opensim import OpenSimUnavailable

    p = argparse.ArgumentParser(prog="swarmcap opensim", description=__doc__)
    p.add_argument("run", help="run folder written by swarmcap track --out")
    p.add_argument("--out", required=True, help="folder to write (replaced if it exists)")
    p.add_argument("--mass", type=float, default=70.0, help="subject mass in kg (default 70)")
    p.add_argument("--static-frame", type=int, help="frame used to scale the model (default: the first)")
    add_processing_options(p)
    args = p.parse_args(argv)
    people = prepared_people(args)
    several = is_several(people)
    steps = ["TRC", "marker set", "ScaleTool", "InverseKinematicsTool", "marker errors"]
    bar = tqdm(total=len(steps) * len(people), unit="step", desc="opensim")

    def progress(step: str) -> None:
        bar.set_postfix_str(step)
        if step != steps[0]:
            bar.update(1)

    out = Path(args.out).resolve()
    work = None
    results = []
    try:
        if several:
            osim.import_opensim()           # says how to install it before any folder is made
            out.parent.mkdir(parents=True, exist_ok=True)
            work = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
        for p in people:
            target = work / p.folder if several else out
            static = args.static_frame
            if several and static is not None and static not in set(int(f) for f in p.run.frames):
                static = None           # a person not there at the static frame is scaled on their first
            results.append((p, osim.run_opensim(p.run, target, mass_kg=args.mass, static_frame=static,
                                                progress=progress)))
            bar.update(1)
        if several:
            osim.move_into_place(work, out)
            work = None
    except OpenSimUnavailable as exc:
        bar.close()
        print(f"swarmcap opensim: error: {exc}", file=sys.stderr)
        return 3
    except RuntimeError as exc:      # OpenSim's own failures (its C++ exceptions arrive as RuntimeError)
        bar.close()
        print(f"swarmcap opensim: error: {exc}", file=sys.stderr)
        return 2
    finally:
        if work is not None:
            shutil.rmtree(work, ignore_errors=True)
    bar.close()
    for p, result in results:
        if several:
            print(f"person {p.id} ({p.folder}/):")
        _say(args.out if not several else str(Path(args.out) / p.folder), p.run, result.summary())
    return 0


def _say(out: str, run, s: dict) -> None:
    from ..export.opensim import MAX_LIMIT_M, RMS_LIMIT_M

    print(f"wrote {out}: model_scaled.osim, ik.mot ({s['frames']} frames at {run.fps:g} fps), marker_errors.csv")
    print(f"  smoothing: {run.smoothing.describe(run.fps)}; gaps: {run.gaps_text() or 'none'}")
    print(f"  IK marker error: RMS {s['rms_cm']['mean']:.2f} cm on average, worst frame {s['rms_cm']['max']:.2f} cm; "
          f"largest marker error {s['max_cm']['max']:.2f} cm ({s['worst_marker']} has the largest RMS)")
    verdict = "within" if s["passed"] else "OUTSIDE"
    print(f"  {verdict} OpenSim's guideline (RMS <= {100 * RMS_LIMIT_M:g} cm, max <= {100 * MAX_LIMIT_M:g} cm, "
          f"every frame)")
