"""Benchmark of the OpenCL fitness kernels.

    python -m swarmcap.bench.kernels [--json FILE] [--repeats 15] [--hypotheses 6000]
                                     [--occlusion] [--resolutions 480x270,...]

Times, for each resolution (240x135, 480x270, 960x540; four synthetic corner cameras,
a silhouette rendered from a known pose), 6000 hypotheses near that pose:
kinematics, the scoring kernel (projection into the view, rasterisation, reductions,
edge samples) and the whole ``evaluate`` (upload, both kernels, read back, combination),
after warm-up; median and spread over repeats, pinned seed; wall time and the
process's CPU time (all threads: on a loaded machine the CPU time moves much less
than the wall time). Also times the numpy oracle on a small batch.

Each stage is timed for two builds, alternately in the same run: w3 = 0 against w3 = 1
(keypoints), or with ``--occlusion`` occlusion off against on (``FitnessConfig.occlusion``,
the observation ``with_hidden`` a second person in front: the silhouette shifted by half
its width in each view).
"""
from __future__ import annotations

import argparse
import sys
import time


from .common import metadata, print_table, threads, timeit, write_json

RESOLUTIONS = ((240, 135), (480, 270), (960, 540))
FULL_SIZE = (1920, 1080)


def hidden_by_a_neighbour(silhouette):
    """``(V, H, W)`` bool: the silhouettes ``(V, H, W)`` shifted right by half the width of
    their boxes, a second person standing in front of the first, half across them."""
    import numpy as np

    sil = np.asarray(silhouette) != 0
    hid = np.zeros_like(sil)
    for v, s in enumerate(sil):
        xs = np.flatnonzero(s.any(axis=0))
        if len(xs):
            dx = max((xs[-1] - xs[0] + 1) // 2, 1)
            hid[v, :, dx:] = s[:, :-dx]
    return hid


def run(hypotheses: int = 6000, repeats: int = 15, warmup: int = 3, device=None, resolutions=RESOLUTIONS,
        oracle_poses: int = 8, out=sys.stdout, occlusion: bool = False):
    """Run the benchmark; returns (rows, metadata)."""
    import cv2
    import numpy as np

    from swarmcap.world.body import default_body
    from swarmcap.fitness.host import Fitness, FitnessConfig
    from swarmcap.fitness.oracle import oracle_terms
    from swarmcap.vision.keypoints import KEYPOINTS
    from swarmcap.world.kinematics import forward_kinematics, rest_pose
    from swarmcap.world.pose import JOINT_INDEX
    from swarmcap.lab.model_scenes import corner_cameras, model_observation, perturbed_poses

    body = default_body()
    cams = corner_cameras(*FULL_SIZE)
    t0 = time.perf_counter()
    fit = Fitness(cams, body, device=device)
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    fit3 = Fitness(cams, body, device=device, config=FitnessConfig(occlusion=True) if occlusion else FitnessConfig(w3=1.0))
    build3_s = time.perf_counter() - t0
    dev = f"{fit.device.platform.name.strip()} / {fit.device.name.strip()}"
    nthreads = threads(fit.device)
    pose = rest_pose(body)
    poses = perturbed_poses(pose, hypotheses, seed=0)
    joints = forward_kinematics(pose, body).joints[0][[JOINT_INDEX[j] for j in KEYPOINTS.joints]]
    n = len(poses)

    def stages_of(f, o):
        def geometry():
            f.launch_geometry(poses, project=False)
            f.queue.finish()

        def scoring():
            f.launch_scoring(n)
            f.queue.finish()

        def whole():
            f.evaluate(o, poses)

        return (("kinematics", geometry), ("projection+raster+reduction", scoring), ("evaluate", whole))

    rows = []
    for w, h in resolutions:
        obs = model_observation(cams, w / FULL_SIZE[0], pose, body)
        kp = np.stack([cv2.projectPoints(joints, c.rvec, c.tvec, c.matrix, c.dist)[0].reshape(-1, 2)
                       for c in obs.cameras])
        if occlusion:
            obs3 = obs.with_hidden(hidden_by_a_neighbour(obs.silhouette))
            labels = ({"w3": "0", "occlusion": "off"}, {"w3": "0", "occlusion": "on"})
        else:
            obs3 = obs.with_keypoints(kp, np.ones(kp.shape[:2]))
            labels = ({"w3": "0"}, {"w3": "1"})
        runs = ((labels[0], fit, obs, stages_of(fit, obs)), (labels[1], fit3, obs3, stages_of(fit3, obs3)))
        for i in range(3):
            for label, f, o, stages in runs:   # the two builds stage by stage, same run
                f.set_observation(o)
                f.launch_geometry(poses, project=False)
                f.queue.finish()
                stage, fn = stages[i]
                t = timeit(fn, repeats=repeats, warmup=warmup)
                rows.append({"resolution": f"{w}x{h}", "stage": stage, **label, "views": len(cams),
                             "hypotheses": n, "median_ms": t.median * 1e3, "cpu_ms": t.cpu_median * 1e3,
                             "iqr_ms": t.iqr * 1e3, "min_ms": t.min * 1e3, "max_ms": t.max * 1e3,
                             "repeats": t.repeats, "hypotheses_per_s": n / t.median, "device": dev,
                             "threads": nthreads})
    # the numpy oracle, on a small batch at 480x270
    w, h = 480, 270
    obs = model_observation(cams, w / FULL_SIZE[0], pose, body)
    if occlusion:
        obs = obs.with_hidden(hidden_by_a_neighbour(obs.silhouette))
    small = poses[:oracle_poses]
    scaled = cams.scaled(w / FULL_SIZE[0])
    t = timeit(lambda: oracle_terms(obs, scaled, small, body, fit3.config if occlusion else fit.config),
               repeats=3, warmup=1)
    rows.append({"resolution": f"{w}x{h}", "stage": "numpy oracle", "w3": "0",
                 **({"occlusion": "on"} if occlusion else {}), "views": len(cams),
                 "hypotheses": len(small), "median_ms": t.median * 1e3, "cpu_ms": t.cpu_median * 1e3,
                 "iqr_ms": t.iqr * 1e3,
                 "min_ms": t.min * 1e3, "max_ms": t.max * 1e3, "repeats": t.repeats,
                 "hypotheses_per_s": len(small) / t.median, "device": "numpy (1 thread)", "threads": 1})
    meta = metadata(fit.device)
    meta["build_and_warmup_s"] = build_s
    other = "occlusion" if occlusion else "w3"
    meta[f"build_and_warmup_{other}_s"] = build3_s
    meta["config"] = {k: getattr(fit.config, k) for k in fit.config.__dataclass_fields__}
    meta["build_options"] = list(getattr(fit, "build_options", ()))
    meta[f"build_options_{other}"] = list(getattr(fit3, "build_options", ()))
    if occlusion:
        meta["hidden"] = "the silhouette shifted right by half its box width, in every view"
        meta["hidden_fraction"] = [float(x) for x in
                                   (1 - obs.care.reshape(len(cams), -1).mean(axis=1))]
    return rows, meta


COLUMNS = (("resolution", "resolution", "s"), ("stage", "stage", "s"), ("w3", "w3", "s"), ("hypotheses", "N", "d"),
           ("median_ms", "median ms", ".2f"), ("cpu_ms", "CPU ms", ".2f"), ("iqr_ms", "IQR ms", ".2f"),
           ("min_ms", "min ms", ".2f"),
           ("max_ms", "max ms", ".2f"), ("hypotheses_per_s", "hypotheses/s", ",.0f"), ("threads", "threads", "d"))


def _resolutions(text: str) -> tuple[tuple[int, int], ...]:
    out = []
    for item in text.split(","):
        try:
            w, h = (int(x) for x in item.lower().split("x"))
        except ValueError:
            raise argparse.ArgumentTypeError(f"--resolutions: {item!r} is not WxH (e.g. 480x270)") from None
        if (w, h) not in RESOLUTIONS:
            raise argparse.ArgumentTypeError(f"--resolutions: {item!r} is not one of "
                                             f"{', '.join(f'{a}x{b}' for a, b in RESOLUTIONS)}")
        out.append((w, h))
    return tuple(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m swarmcap.bench.kernels", description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="FILE", help="write rows and metadata as JSON")
    ap.add_argument("--hypotheses", type=int, default=6000)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--device", default=None, help="OpenCL device (cpu, gpu, a name substring, P:D)")
    ap.add_argument("--occlusion", action="store_true",
                    help="time occlusion off against on (instead of w3 = 0 against w3 = 1)")
    ap.add_argument("--resolutions", type=_resolutions, default=RESOLUTIONS, metavar="WxH[,WxH...]",
                    help="image sizes of the observation (default 240x135,480x270,960x540)")
    ap.add_argument("--oracle-poses", "--reference-poses", dest="oracle_poses", type=int, default=8,
                    help="poses the numpy oracle scores (slow)")
    args = ap.parse_args(argv)
    rows, meta = run(args.hypotheses, args.repeats, args.warmup, args.device, resolutions=args.resolutions,
                     oracle_poses=args.oracle_poses, occlusion=args.occlusion)
    print(f"# fitness kernels on {rows[0]['device']}, {rows[0]['threads']} threads, commit {meta['commit']}")
    columns = COLUMNS[:3] + (("occlusion", "occlusion", "s"),) + COLUMNS[3:] if args.occlusion else COLUMNS
    print_table(rows, columns)
    if args.json:
        write_json(args.json, rows, meta, "kernels")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
