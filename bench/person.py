"""The per-view person observation (``swarmcap.vision.person``): cost and landmark accuracy.

On the bundled Pose2Sim balancing trial, frames 0-49 (the frames with a reference; they are
TUNING frames: the crop factor was chosen on them), with crops from the reference's joints
projected into each view:

- time per view and per frame (4 views) of ``observe_person`` on 2 cores, for each way of
  spreading the views (one network on 2 OpenCV threads; two networks in two worker threads on 1
  OpenCV thread each; two on 2 each), beside one view on one thread (the baseline, same run);
  landmark-network inference (which also gives the mask), the mask's warp back to the image, and
  the selfie segmenter, separately; median and quartiles after warm-up, on frame 0's images;
- per-joint pixel offset (median, 90th percentile) of BlazePose's landmarks against the
  reference's projected joints at 1/4 scale (also divided by the crop side), what the fitness
  takes as per-landmark tolerance;
- the crop side factor (x hip-to-shoulder distance): offsets and whether the whole body fits;
- the input scale (1/2, 1/4, 1/8): offsets in full-resolution pixels.

BlazePose sometimes swaps every left and right of a person facing the camera (cam02, frames
39-49 here); the offsets are given as they come and with those swaps undone.

``--parts runtime``: LiteRT (XNNPACK) against OpenCV's DNN module, interleaved round by round
in one process: one BlazePose crop and one selfie segmentation on one thread each (LiteRT
also on two), a whole frame of 4 views as ``observe_person`` runs it (two network copies on
one thread each, one copy on two threads), and the outputs' largest differences over the
crops of every 5th reference frame (landmarks in crop px, probabilities).

``--parts e2e``: the whole trial tracked by ``swarmcap track --scale 4`` with the default
(learned) evidence, ``[evidence] runtime = "opencv"`` and ``"litert"`` alternating
(``--e2e-repeats`` pairs, every second pair in the other order), each run's per-frame medians
from its ``summary.json``;
``--e2e-compare workers``: LiteRT with the views on two worker threads and on one,
alternating (the person models of a frame run while the OpenCL kernels optimise the frame
before; ``person_evidence.person_workers`` chose from it); ``--e2e-compare base``: OpenCV's
DNN on two workers, as the person models ran before LiteRT, against the defaults.

``python -m swarmcap.bench.person --json bench/results/person.json``
``python -m swarmcap.bench.person --parts runtime --json bench/results/person_runtime.json``
``python -m swarmcap.bench.person --parts e2e --json bench/results/person_e2e.json``
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from .common import metadata, print_table, write_json

LIMB_JOINTS = ("shoulder_l", "shoulder_r", "elbow_l", "elbow_r", "wrist_l", "wrist_r",
               "hip_l", "hip_r", "knee_l", "knee_r", "ankle_l", "ankle_r")


def reference_views(frames: Sequence[int], scale: float = 0.25, folder: Path | None = None):
    """The balancing trial's images and reference joints at ``scale``: yields
    ``(frame, images [V x (H, W, 3)], joints_px (V, 15, 2))`` per frame of ``frames`` (0-49)."""
    import cv2

    from swarmcap.mocap.keypoints import read_keypoints
    from swarmcap.world.recordings import bundled_recording
    from swarmcap.world.take import load_take

    folder = folder or bundled_recording("pose2sim_balancing")
    take = load_take(folder)
    reference = read_keypoints(folder / "reference_frames_0-49.trc", take.cameras).as_model_joints()
    cams = take.cameras.scaled(scale)
    try:
        for f in frames:
            imgs = []
            for cam, img in zip(cams, take.images(f, scale=scale)):
                w, h = cam.size
                if img.shape[:2] != (h, w):        # sources that do not scale on decode
                    img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
                imgs.append(img)
            yield f, imgs, cams.project(reference[f])
    finally:
        take.close()


def joint_crops(joints_px: np.ndarray, factor: float | None = None) -> list:
    """One ``Crop.from_joints`` per view from ``joints_px`` (V, 15, 2) in ``JOINT_NAMES`` order."""
    from swarmcap.vision.crops import TORSO_FACTOR, Crop
    from swarmcap.world.pose import JOINT_INDEX

    hips = [JOINT_INDEX["hip_l"], JOINT_INDEX["hip_r"]]
    shoulders = [JOINT_INDEX["shoulder_l"], JOINT_INDEX["shoulder_r"]]
    return [Crop.from_joints(j[hips], j[shoulders], factor=factor or TORSO_FACTOR) for j in joints_px]


def offsets(views, joints_px: np.ndarray) -> np.ndarray:
    """(V, 12) px: each limb landmark's distance to the projected reference joint (NaN if not ok)."""
    from swarmcap.vision.person import LANDMARK_OF_JOINT
    from swarmcap.world.pose import JOINT_INDEX

    out = np.full((len(views), len(LIMB_JOINTS)), np.nan)
    for v, pv in enumerate(views):
        for k, j in enumerate(LIMB_JOINTS):
            out[v, k] = np.hypot(*(pv.landmarks[LANDMARK_OF_JOINT[j]] - joints_px[v, JOINT_INDEX[j]]))
    return out


def flip_free(views, joints_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(V, 12) px offsets with each view's left/right swap taken out where BlazePose swapped the
    sides (the mirrored landmarks fit at least twice as well), and (V,) whether it did."""
    e = offsets(views, joints_px)
    em = offsets([pv.mirrored() for pv in views], joints_px)
    flipped = np.nansum(em, axis=1) < 0.5 * np.nansum(e, axis=1)
    return np.where(flipped[:, None], em, e), flipped


def _body_inside(crop, joints_px: np.ndarray, margin: float = 0.05) -> bool:
    """Whether every reference joint of one view lies inside the crop (5% of the side clear of each edge)."""
    from swarmcap.vision.crops import CROP_SIDE

    p = crop.image_to_crop(joints_px)
    lo, hi = margin * CROP_SIDE, (1 - margin) * CROP_SIDE
    return bool(np.all((p >= lo) & (p <= hi)))


def _stats(x: np.ndarray) -> dict:
    x = x[np.isfinite(x)]
    return {"median": float(np.median(x)), "p90": float(np.percentile(x, 90)), "n": int(x.size)}


def _ms(x) -> dict:
    q1, med, q3 = np.percentile(1e3 * np.asarray(x), [25, 50, 75])
    return {"median": float(med), "q1": float(q1), "q3": float(q3), "min": float(1e3 * min(x)),
            "max": float(1e3 * max(x)), "repeats": len(x)}


def runtime_rows(data, repeats: int, warmup: int = 3) -> list[dict]:
    """LiteRT against OpenCV DNN on the reference frames ``data`` (see the module docstring)."""
    import cv2

    from swarmcap.vision.inference import resolve_runtime
    from swarmcap.vision.person import PersonModels, observe_person

    if resolve_runtime("auto") != "litert":
        print("LiteRT does not import here: no runtime comparison")
        return []
    imgs0, crops0 = data[0][1], joint_crops(data[0][2])
    cut0 = [c.cut(i) for c, i in zip(crops0, imgs0)]
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    cv_threads = cv2.getNumThreads()
    load_before = os.getloadavg()[0]
    # (name, runtime, workers, LiteRT threads per network, OpenCV threads)
    configs = (("opencv 1x1", "opencv", 1, 1, 1), ("litert 1x1", "litert", 1, 1, 1), ("litert 1x2", "litert", 1, 2, 1),
               ("opencv 2x1", "opencv", 2, 1, 1), ("litert 2x1", "litert", 2, 1, 1))
    models = {name: PersonModels(threads=w, runtime=rt, network_threads=nt) for name, rt, w, nt, _ in configs}
    crop_cases = {"blazepose_crop": lambda m: m.landmarks(cut0[:1]), "selfie_view": lambda m: m.segment_all(imgs0[0])}
    frame_case = lambda m: observe_person(imgs0, crops0, m)          # noqa: E731
    times = {(name, k): [] for name, *_ in configs for k in (*crop_cases, "frame")}
    for r in range(warmup + repeats):
        for name, rt, w, nt, ct in configs:
            cv2.setNumThreads(ct)
            m = models[name]
            cases = dict(crop_cases) if w == 1 else {}
            cases["frame"] = frame_case
            for k, fn in cases.items():
                t0 = time.perf_counter()
                fn(m)
                if r >= warmup:
                    times[(name, k)].append(time.perf_counter() - t0)
    cv2.setNumThreads(cv_threads)
    # outputs: every 5th reference frame's 4 crops, OpenCV against LiteRT
    cv, lt = models["opencv 1x1"], models["litert 1x1"]
    diff = {"points_px": 0.0, "z": 0.0, "visibility": 0.0, "presence": 0.0, "mask": 0.0, "selfie": 0.0}
    n = 0
    for f, imgs, joints in data[::5]:
        cut = [c.cut(i) for c, i in zip(joint_crops(joints), imgs)]
        for a, b in zip(cv.landmarks(cut), lt.landmarks(cut)):
            diff["points_px"] = max(diff["points_px"], float(np.abs(a.points - b.points).max()))
            diff["z"] = max(diff["z"], float(np.abs(a.z - b.z).max()))
            diff["visibility"] = max(diff["visibility"], float(np.abs(a.visibility - b.visibility).max()))
            diff["presence"] = max(diff["presence"], abs(a.presence - b.presence))
            diff["mask"] = max(diff["mask"], float(np.abs(a.mask - b.mask).max()))
            n += 1
        for img in imgs:
            diff["selfie"] = max(diff["selfie"], float(np.abs(cv.segment_all(img) - lt.segment_all(img)).max()))
    for m in models.values():
        m.close()
    out = []
    for name, rt, w, nt, ct in configs:
        row = {"what": "runtime", "config": name, "runtime": rt, "workers": w, "litert_threads": nt if rt == "litert" else None,
               "cv2_threads": ct, "cores": cores, "views": len(imgs0), "image": f"{imgs0[0].shape[1]}x{imgs0[0].shape[0]}"}
        for k in (*crop_cases, "frame"):
            if times[(name, k)]:
                row[k + "_ms"] = _ms(times[(name, k)])
        out.append(row)
    out.append({"what": "runtime_outputs", "crops": n, "max_abs_diff": diff,
                "load_average_before": load_before, "load_average_after": os.getloadavg()[0]})
    flat = [{**r, **{k: r[k]["median"] for k in ("blazepose_crop_ms", "selfie_view_ms", "frame_ms") if k in r},
             "frame_iqr": r["frame_ms"]["q3"] - r["frame_ms"]["q1"]} for r in out[:-1]]
    print_table(flat, [("config", "runtime workers x threads", "s"), ("blazepose_crop_ms", "BlazePose ms/crop", ".2f"),
                       ("selfie_view_ms", "selfie ms/view", ".2f"), ("frame_ms", "frame ms (4 views)", ".1f"),
                       ("frame_iqr", "iqr", ".1f")])
    print(f"largest |OpenCV - LiteRT| over {n} crops: " + ", ".join(f"{k} {v:.2g}" for k, v in diff.items())
          + f"; load average {load_before:.1f} -> {out[-1]['load_average_after']:.1f} on {cores} cores")
    return out


#: the person models made with this many worker threads, then ``swarmcap track`` (bench only)
_WORKERS_MAIN = ("import sys\nimport swarmcap.vision.person_evidence as pe\nmake = pe.PersonModels\n"
                 "pe.PersonModels = lambda *a, **k: make(*a, **{**k, 'threads': int(sys.argv[1])})\n"
                 "from swarmcap.app.cli import main\nsys.exit(main(sys.argv[2:]))")


def e2e_rows(repeats: int, compare: str = "runtime") -> list[dict]:
    """The balancing trial tracked end to end on each runtime (or LiteRT with 2 or 1 worker
    threads), alternating (module docstring)."""
    import json
    import subprocess
    import sys
    import tempfile

    from swarmcap.vision.person_evidence import person_workers
    from swarmcap.world.recordings import bundled_recording

    folder = bundled_recording("pose2sim_balancing")
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        # (runtime, worker threads; None: the default, person_workers())
        cases = {"runtime": (("opencv", None), ("litert", None)), "workers": (("litert", 2), ("litert", 1)),
                 "base": (("opencv", 2), ("litert", None))}[compare]
        for r in range(repeats):
            for runtime, workers in (cases if r % 2 == 0 else cases[::-1]):      # A B B A ...
                config = Path(tmp) / f"{runtime}.toml"
                config.write_text(f'[evidence]\nruntime = "{runtime}"\n')
                run_dir = Path(tmp) / f"{runtime}{workers}_{r}"
                load = os.getloadavg()[0]
                t0 = time.perf_counter()
                track = ["track", str(folder), "--scale", "4", "--out", str(run_dir), "--restart", "--quiet",
                         "--config", str(config)]
                head = [sys.executable, "-m", "swarmcap.app.cli"] if workers is None else \
                    [sys.executable, "-c", _WORKERS_MAIN, str(workers)]
                subprocess.run(head + track, check=True)
                wall = time.perf_counter() - t0
                summary = json.loads((run_dir / "summary.json").read_text())
                ms = summary["ms_per_frame"]
                workers = workers or person_workers()
                row = {"what": "e2e", "runtime": runtime, "workers": workers, "repeat": r, "frames": summary["frames"],
                       "process_s": wall, "load_average_before": load, "fitness_mean": summary["fitness_mean"],
                       **{k + "_ms": ms[k] for k in ("wall", "wall_mean", "read", "observation", "optimisation", "total")}}
                print(f"{runtime}, {workers} workers, run {r}: wall {ms['wall']:.0f} ms/frame (observation {ms['observation']:.0f}, "
                      f"optimisation {ms['optimisation']:.0f}, read {ms['read']:.0f}); {wall:.0f} s, "
                      f"fitness {summary['fitness_mean']:.3f}, load {load:.1f}")
                out.append(row)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m swarmcap.bench.person", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--json", help="write the results here")
    p.add_argument("--frames", type=int, default=50, help="reference frames 0..N-1 for the accuracy (default 50)")
    p.add_argument("--repeats", type=int, default=15, help="timed calls per figure (default 15)")
    p.add_argument("--parts", default="timing,accuracy,scale",
                   help="which parts to run: timing,accuracy,scale (the default), runtime, e2e")
    p.add_argument("--e2e-repeats", type=int, default=2, help="e2e: runs of each runtime, alternating (default 2)")
    p.add_argument("--e2e-compare", choices=("runtime", "workers", "base"), default="runtime",
                   help="e2e: OpenCV against LiteRT (default), LiteRT's views on 2 worker threads against 1, "
                        "or OpenCV on 2 workers (as before LiteRT) against the defaults")
    args = p.parse_args(argv)

    import cv2

    from swarmcap.vision.crops import TORSO_FACTOR
    from swarmcap.vision.person import PersonModels, observe_person

    rows: list[dict] = []
    parts = set(args.parts.split(","))
    if parts == {"e2e"}:
        return _write(args, e2e_rows(args.e2e_repeats, args.e2e_compare))
    frames = list(range(args.frames))
    data = list(reference_views(frames, 0.25))
    imgs0, joints0 = data[0][1], data[0][2]
    crops0 = joint_crops(joints0)
    cut0 = [c.cut(i) for c, i in zip(crops0, imgs0)]

    parts = set(args.parts.split(","))
    known = {"timing", "accuracy", "scale", "runtime", "e2e"}
    if parts - known:
        raise SystemExit(f"--parts: unknown {sorted(parts - known)}")
    if "e2e" in parts:
        rows += e2e_rows(args.e2e_repeats, args.e2e_compare)
        if parts == {"e2e"}:
            return _write(args, rows)
    if "runtime" in parts:
        rows += runtime_rows(data, args.repeats)
    if "timing" in parts:
        # ---- cost (frame 0's four views, pinned); the configurations interleaved round by round,
        # so that the load of a shared machine falls on all of them alike
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
        load_before = os.getloadavg()[0]
        pools = {1: PersonModels(threads=1), 2: PersonModels(threads=2)}
        configs = ((1, 1), (1, 2), (2, 1), (2, 2))
        cases = {"one_view": lambda m: observe_person(imgs0[:1], crops0[:1], m),
                 "frame": lambda m: observe_person(imgs0, crops0, m),
                 "landmark_net_frame": lambda m: m.landmarks(cut0)}
        times = {(c, k): [] for c in configs for k in cases}
        cpu = {(c, k): [] for c in configs for k in cases}
        mask = pools[1].landmarks(cut0[:1])[0].mask
        side = {"mask_paste_view": lambda: crops0[0].paste(mask, imgs0[0].shape),
                "selfie_view": lambda: pools[1].segment_all(imgs0[0])}
        side_times = {k: [] for k in side}
        warmup = 3
        for r in range(warmup + args.repeats):
            for c in configs:
                cv2.setNumThreads(c[1])
                for k, fn in cases.items():
                    if k == "one_view" and c != (1, 1):
                        continue
                    c0, t0 = time.process_time(), time.perf_counter()
                    fn(pools[c[0]])
                    if r >= warmup:
                        times[(c, k)].append(time.perf_counter() - t0)
                        cpu[(c, k)].append(time.process_time() - c0)
            cv2.setNumThreads(1)
            for k, fn in side.items():
                t0 = time.perf_counter()
                fn()
                if r >= warmup:
                    side_times[k].append(time.perf_counter() - t0)
        for m in pools.values():
            m.close()
        cv2.setNumThreads(cores)

        def ms(x):
            q1, med, q3 = np.percentile(1e3 * np.asarray(x), [25, 50, 75])
            return {"median": float(med), "q1": float(q1), "q3": float(q3), "min": float(1e3 * min(x)),
                    "max": float(1e3 * max(x)), "repeats": len(x)}

        timing_rows = []
        for c in configs:
            row = {"what": "timing", "runtime": pools[1].runtime, "workers": c[0], "cv2_threads": c[1], "cores": cores, "views": len(imgs0),
                   "image": f"{imgs0[0].shape[1]}x{imgs0[0].shape[0]}"}
            for k in cases:
                if times[(c, k)]:
                    row[k + "_ms"] = ms(times[(c, k)])
                    row[k + "_cpu_ms"] = float(1e3 * np.median(cpu[(c, k)]))    # all threads of the process
            row["view_ms"] = row["frame_ms"]["median"] / len(imgs0)
            timing_rows.append(row)
        side_row = {"what": "timing_parts", "cv2_threads": 1, **{k + "_ms": ms(v) for k, v in side_times.items()},
                    "load_average_before": load_before, "load_average_after": os.getloadavg()[0]}
        rows += timing_rows + [side_row]
        flat = [{**r, **{k: r[k]["median"] for k in ("frame_ms", "landmark_net_frame_ms")},
                 "frame_iqr": r["frame_ms"]["q3"] - r["frame_ms"]["q1"],
                 "one_view": r.get("one_view_ms", {}).get("median")} for r in timing_rows]
        print_table(flat, [("workers", "workers", "d"), ("cv2_threads", "cv2 thr", "d"),
                           ("frame_ms", "frame ms (4 views)", ".1f"), ("frame_iqr", "iqr", ".1f"),
                           ("view_ms", "ms/view", ".1f"), ("landmark_net_frame_ms", "net only ms/frame", ".1f"),
                           ("frame_cpu_ms", "CPU ms/frame", ".1f"), ("one_view", "1 view, 1 thread", ".1f")])
        print(f"mask warp back {side_row['mask_paste_view_ms']['median']:.2f} ms/view, selfie segmentation "
              f"{side_row['selfie_view_ms']['median']:.1f} ms/view (1 thread); load average {load_before:.1f} -> "
              f"{side_row['load_average_after']:.1f} on {cores} cores")

    if "accuracy" in parts:
        # ---- accuracy at 1/4 scale, crop factor
        acc_rows = []
        with PersonModels(threads=2) as models:
            for factor in (3.5, 4.0, 4.5, 5.0, 5.5, 6.0):
                errs, free, rel, fits, bad, flips = [], [], [], 0, 0, []
                for f, imgs, joints in data:
                    crops = joint_crops(joints, factor)
                    views = observe_person(imgs, crops, models)
                    e = offsets(views, joints)
                    ef, flipped = flip_free(views, joints)
                    errs.append(e)
                    free.append(ef)
                    flips += [(f, v) for v in np.flatnonzero(flipped)]
                    rel.append(ef / np.array([c.size for c in crops])[:, None])
                    fits += sum(_body_inside(c, j) for c, j in zip(crops, joints))
                    bad += sum(not v.ok for v in views)
                E, F, R = np.concatenate(errs), np.concatenate(free), np.concatenate(rel)
                row = {"what": "accuracy", "scale": 0.25, "factor": factor, "frames": f"0-{frames[-1]} (tuning)",
                       "views": int(E.shape[0]), "views_not_ok": bad, "body_inside_fraction": fits / E.shape[0],
                       "views_left_right_swapped": len(flips),
                       "all_median_px": float(np.nanmedian(E)), "all_p90_px": float(np.nanpercentile(E, 90)),
                       "flip_free_median_px": float(np.nanmedian(F)), "flip_free_p90_px": float(np.nanpercentile(F, 90))}
                if factor == TORSO_FACTOR:
                    row["swapped_views"] = [f"frame {f} view {v}" for f, v in flips]
                    row["per_joint_px"] = {j: _stats(E[:, k]) for k, j in enumerate(LIMB_JOINTS)}
                    row["per_joint_flip_free_px"] = {j: _stats(F[:, k]) for k, j in enumerate(LIMB_JOINTS)}
                    row["per_joint_flip_free_of_crop_side"] = {j: _stats(R[:, k]) for k, j in enumerate(LIMB_JOINTS)}
                acc_rows.append(row)
        rows += acc_rows
        print_table(acc_rows, [("factor", "factor", ".1f"), ("views_not_ok", "not ok", "d"),
                               ("body_inside_fraction", "body inside", ".3f"), ("views_left_right_swapped", "swapped", "d"),
                               ("all_median_px", "median px", ".2f"), ("all_p90_px", "p90 px", ".2f"),
                               ("flip_free_median_px", "median px, swaps undone", ".2f"),
                               ("flip_free_p90_px", "p90 px, swaps undone", ".2f")])
        chosen = next(r for r in acc_rows if r["factor"] == TORSO_FACTOR)
        print_table([{"joint": j, **s, **{"f_" + k: v for k, v in chosen["per_joint_flip_free_px"][j].items()}}
                     for j, s in chosen["per_joint_px"].items()],
                    [("joint", "joint (1/4 scale)", "s"), ("median", "median px", ".2f"), ("p90", "p90 px", ".2f"),
                     ("f_median", "median, swaps undone", ".2f"), ("f_p90", "p90, swaps undone", ".2f")])

    if "scale" in parts:
        # ---- input scale (every 5th frame), offsets in full-resolution px
        scale_rows = []
        with PersonModels(threads=2) as models:
            for scale in (0.5, 0.25, 0.125):
                errs = []
                for f, imgs, joints in reference_views(frames[::5], scale):
                    errs.append(flip_free(observe_person(imgs, joint_crops(joints), models), joints)[0] / scale)
                E = np.concatenate(errs)     # left/right swaps undone
                scale_rows.append({"what": "scale", "scale": scale, "frames": f"0-{frames[-1]} every 5th (tuning)",
                                   "image": f"{imgs[0].shape[1]}x{imgs[0].shape[0]}",
                                   "median_fullres_px": float(np.nanmedian(E)),
                                   "p90_fullres_px": float(np.nanpercentile(E, 90)), "not_ok": int(np.isnan(E[:, 0]).sum())})
        rows += scale_rows
        print_table(scale_rows, [("scale", "scale", ".3f"), ("image", "image", "s"),
                                 ("median_fullres_px", "median px (full res)", ".1f"),
                                 ("p90_fullres_px", "p90 px (full res)", ".1f"), ("not_ok", "not ok", "d")])
    return _write(args, rows)


def _write(args, rows: list[dict]) -> int:
    if args.json:
        meta = metadata()
        meta["note"] = ("frames 0-49 of the balancing trial are tuning frames (crop factor chosen on them); "
                        "the reference is Pose2Sim's OpenPose triangulation, not ground truth")
        write_json(args.json, rows, meta, "person")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
