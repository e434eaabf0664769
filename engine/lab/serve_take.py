"""Serve a take's views as live cameras on loopback, for trying ``swarmcap live`` without
cameras: ``python -m swarmcap.lab.serve_take TAKE [--rtsp] [--lead-in S] [--bounce]``
(HTTP MJPEG by default, RTSP with H.264 with ``--rtsp``)."""
from __future__ import annotations

import argparse
import json
import sys
import time

from ..world.take import load_take
from .mjpeg_server import MjpegServer
from .rtsp_server import RtspServer


def main(argv: list[str] | None = None) -> int:
    """``python -m swarmcap.lab.serve_take TAKE [--rtsp]``: serve a take's views as live
    MJPEG streams (or RTSP, H.264) on loopback, for trying ``swarmcap live`` without
    cameras. Prints one JSON line: the port, the URLs and ``t0``, the ``time.monotonic()``
    of tick 0; serves until stdin closes."""
    p = argparse.ArgumentParser(prog="python -m swarmcap.lab.serve_take", description=main.__doc__)
    p.add_argument("take")
    p.add_argument("--port", type=int, default=0)
    p.add_argument("--lead-in", type=float, default=0.0, dest="lead_in",
                   help="seconds of the take's empty-scene plates before the take")
    p.add_argument("--frames", type=int, help="serve only the first N frames (looped)")
    p.add_argument("--scale", type=float, help="serve the views at this share of their size (as a camera's "
                   "substream; the same aspect ratio)")
    p.add_argument("--bounce", action="store_true", help="play forwards then backwards instead of looping")
    p.add_argument("--rtsp", action="store_true", help="RTSP streams (H.264 over RTP) instead of HTTP MJPEG")
    args = p.parse_args(argv)
    server_class = RtspServer if args.rtsp else MjpegServer
    if args.scale is not None and not 0 < args.scale <= 1:
        p.error(f"--scale must be in (0, 1], got {args.scale:g}")
    server = server_class.from_take(load_take(args.take), frames=args.frames, scale=args.scale,
                                    lead_in_s=args.lead_in, port=args.port, bounce=args.bounce)
    server.start()
    while server.tick < 0:
        time.sleep(0.001)
    print(json.dumps({"port": server.port, "urls": server.urls, "t0": server.t0, "fps": server.fps,
                      "lead_in_ticks": server.lead_ticks, "frames": server.count,
                      "bounce": server.bounce}), flush=True)
    try:
        sys.stdin.read()              # until stdin closes
    except KeyboardInterrupt:
        pass
    server.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
