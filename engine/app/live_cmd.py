"""``swarmcap live``: four cameras in, poses out, in real time.

    swarmcap live --calibration calib.toml --cameras SRC1,SRC2,SRC3,SRC4 [--out runs/live]
                  [--vmc 127.0.0.1:39539] [--osc 127.0.0.1:9000] [--http 8765] [--plate-seconds 3]

Each source is a device (``/dev/video0`` or ``0``), a stream URL (``rtsp://``,
``http://``...) or a video file (played at its own frame rate), one per camera of the
calibration, in its order. The page (``http://127.0.0.1:8765/``) draws the model in 3D
and over the views, with the figures. Re-learn the plates and find the person again:
press r and Enter, send the process SIGUSR1, or use the page's button; stop with q and
Enter, Ctrl-C or SIGTERM: the run folder is completed either way.
"""
from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import tomllib
from importlib import resources
from dataclasses import replace
from pathlib import Path

from ..track.config import scale_argument
from ..runs.run_folder import LIVE, POSES, SUMMARY

log = logging.getLogger("swarmcap.live")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="swarmcap live", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--calibration", required=True, help="the cameras' calibration (any format swarmcap reads)")
    p.add_argument("--cameras", required=True,
                   help="one source per camera, comma-separated, in the calibration's order: /dev/video0, "
                        "rtsp://..., http://.../cam1.mjpg or a video file")
    p.add_argument("--out", default="runs/live", help="run folder written as the session goes (default runs/live)")
    p.add_argument("--config", help="TOML settings: the tracker's tables and [live], merged over the defaults")
    p.add_argument("--plate-seconds", type=float, dest="plate_seconds",
                   help="seconds at the start to learn the plates from (default 3)")
    p.add_argument("--fps", type=float, help="the cameras' frame rate (default: as the first camera declares it, else "
                   "measured from the frames' arrivals)")
    p.add_argument("--osc", help="send each frame's joints as plain OSC to HOST:PORT")
    p.add_argument("--vmc", help="send the VMC protocol (Unity, VSeeFace, Blender VMC add-ons) to HOST:PORT "
                                 "(VMC's usual port: 39539)")
    p.add_argument("--http", type=int, help="port of the live page and its WebSocket on loopback "
                                            "(default 8765; 0: any free port; -1: none)")
    p.add_argument("--http-host", dest="http_host",
                   help="address the page listens on (default 127.0.0.1). Any other serves the poses and the camera "
                        "pictures to whoever reaches it and has the page's URL, whose random token is printed at "
                        "the start; prefer an ssh tunnel (docs/live.md)")
    p.add_argument("--view-fps", type=float, dest="view_fps", help="pictures of the live view per second (0: none)")
    p.add_argument("--stall", type=float, dest="stall_s",
                   help="seconds without a frame after which a camera counts as stalled (default 0.5)")
    p.add_argument("--evidence", choices=("background", "masks", "keypoints", "all"),
                   help="what the fitness sees of the person (default: [evidence] kind; auto is background "
                        "subtraction live: the learned evidence costs about 250 ms a frame on two cores)")
    p.add_argument("--algorithm", choices=("pso", "apso", "rapso", "apf"))
    p.add_argument("--particles", type=int)
    p.add_argument("--iterations", type=int)
    p.add_argument("--scale", type=scale_argument, metavar="N", help="work on 1/N of the image size: 1, 2, 4 or 8")
    p.add_argument("--seed", type=int)
    p.add_argument("--body", help="the subject's body.toml (default: scaled to the person at the start)")
    p.add_argument("--device", help="OpenCL device: cpu, gpu or a name substring (default: PoCL CPU)")
    p.add_argument("--duration", type=float, help="stop after this many seconds of tracking")
    p.add_argument("--frames", type=int, help="stop after this many tracked frames")
    p.add_argument("--overwrite", action="store_true", help="replace a run already in --out")
    p.add_argument("--no-record", action="store_true", dest="no_record",
                   help="do not keep the tracked views as take/ in the run folder")
    return p


def live_defaults() -> dict:
    """``data/live.toml``: what live tracking sets over ``data/tracker.toml`` (a smaller swarm
    and start search, for a frame every 40 ms)."""
    return tomllib.loads(resources.files("swarmcap").joinpath("data/live.toml").read_text())


def load_settings(path: str | None):
    """``(TrackerConfig, LiveConfig)``: a TOML file's tables (its ``[live]`` table for the
    latter) merged, table by table, over ``data/live.toml`` over ``data/tracker.toml``."""
    from ..live.config import LiveConfig
    from ..net.settings import Settings

    data: dict = {}
    if path is not None:
        try:
            data = tomllib.loads(Path(path).read_text())
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise ValueError(f"{path}: cannot read settings: {exc}") from None
    live = data.pop("live", {})
    tables = live_defaults()
    for name, table in data.items():
        tables[name] = {**tables.get(name, {}), **table} if isinstance(table, dict) else table
    source = "data/live.toml" + (f" < {path}" if path is not None else "")
    # every table checked ([cluster] too, which live tracking does not use), the tracker's kept
    return Settings.from_tables(tables, source).tracker, LiveConfig.from_table(live, str(path or "defaults"))


def settings_from_args(args: argparse.Namespace):
    config, live = load_settings(args.config)
    changes = {k: v for k, v in {"algorithm": args.algorithm, "particles": args.particles,
                                 "iterations": args.iterations, "seed": args.seed, "scale": args.scale}.items()
               if v is not None}
    if args.evidence is not None:
        changes["evidence"] = replace(config.evidence, kind=args.evidence)
    config = config.with_(**changes)
    live_changes = {k: getattr(args, k) for k in ("plate_seconds", "fps", "osc", "vmc", "http_host", "view_fps",
                                                   "stall_s") if getattr(args, k) is not None}
    if args.http is not None:
        live_changes["http_port"] = args.http
    return config, live.with_(**live_changes) if live_changes else live


def _keys(session) -> None:
    """r + Enter: re-learn; q + Enter: stop (when stdin is a terminal)."""
    def read():
        for line in sys.stdin:
            key = line.strip().lower()
            if key == "r":
                session.relearn()
            elif key == "q":
                session.stop()
                return

    if sys.stdin is not None and sys.stdin.isatty():
        threading.Thread(target=read, name="live-keys", daemon=True).start()


def main(argv: list[str] | None = None) -> int:
    from ..live.session import LiveSession
    from ..world.calibration import load_calibration

    args = _parser().parse_args(argv)
    config, live = settings_from_args(args)
    cameras = load_calibration(args.calibration)
    sources = [s for s in args.cameras.split(",") if s.strip()]
    body = None
    if args.body:
        from ..world.body import load_body

        body = load_body(args.body)
    from ..live.record import clear_run_folder

    clear_run_folder(Path(args.out), args.overwrite)
    session = LiveSession(cameras, sources, config, live, args.out, body=body, device=args.device,
                          progress=False, record_views=not args.no_record)
    if threading.current_thread() is threading.main_thread():
        if hasattr(signal, "SIGUSR1"):
            signal.signal(signal.SIGUSR1, lambda *a: session.relearn())
        signal.signal(signal.SIGTERM, lambda *a: session.stop())
    _keys(session)
    print(f"swarmcap live: {len(sources)} cameras; plates from the first {live.plate_seconds:g} s; "
          f"r + Enter re-learns, q + Enter stops", flush=True)
    try:
        summary = session.run(duration_s=args.duration, frames=args.frames)
    except KeyboardInterrupt:
        session.stop()
        summary = session.figures.summary()
    lat = summary["latency_ms"]
    fps = summary["fps_held"]
    print(f"{summary['frames_tracked']} frames tracked at {fps or 0:.1f} fps; latency median "
          f"{lat['median'] or 0:.0f} ms, p95 {lat['p95'] or 0:.0f} ms; {summary['frames_dropped']} frames dropped "
          f"({summary['dropped_pct']:.1f} %)")
    written = [Path(args.out) / name for name in (POSES, SUMMARY, LIVE)] if args.out else []
    written = [str(p) for p in written if p.exists()]
    if written:
        print(f"wrote {', '.join(written)}")
    elif args.out:
        print(f"no poses: nothing was tracked, so nothing was written to {args.out}")
    return 0
