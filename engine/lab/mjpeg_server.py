"""A take's views served as live MJPEG streams over HTTP on loopback, at the take's frame
rate (``swarmcap.lab.played_take``: one clock, lead-in, bounce, stalls).

``MjpegServer(take)`` serves ``http://127.0.0.1:PORT/<camera>.mjpg`` for each camera
(``multipart/x-mixed-replace``, which OpenCV's FFmpeg reads).
"""
from __future__ import annotations

import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

from .played_take import JPEG_QUALITY, PlayedTake, frame_shown

__all__ = ["MjpegServer", "frame_shown", "JPEG_QUALITY"]

BOUNDARY = "swarmcapframe"


class MjpegServer(PlayedTake):
    """See the module docstring and ``PlayedTake`` (host, port: where to listen; 0 picks a port)."""

    def __init__(self, images: list[list[bytes]], names: list[str], fps: float, host: str = "127.0.0.1",
                 port: int = 0, **kw):
        super().__init__(images, names, fps, **kw)
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):           # quiet
                pass

            def do_GET(self):
                name = self.path.lstrip("/").removesuffix(".mjpg")
                if name not in server.names:
                    self.send_error(404)
                    return
                server._stream(self, server.names.index(name))

        self.httpd = ThreadingHTTPServer((host, port), Handler)
        self.httpd.daemon_threads = True
        self.port = self.httpd.server_address[1]

    def url(self, name: str) -> str:
        return f"http://127.0.0.1:{self.port}/{name}.mjpg"

    def _serve_threads(self) -> list[threading.Thread]:
        return [threading.Thread(target=self.httpd.serve_forever, name="mjpeg-http", daemon=True)]

    def _shutdown(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()

    def _stream(self, handler, cam: int) -> None:
        handler.send_response(200)
        handler.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
        handler.send_header("Cache-Control", "no-store")
        handler.send_header("Connection", "close")
        handler.end_headers()
        last = self.tick
        try:
            while not self.closed:
                last = self.next_tick(last)
                if self.stalled(cam):
                    continue
                data = self.jpeg_at(cam, last)
                handler.wfile.write(f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(data)}\r\n\r\n"
                                    .encode() + data + b"\r\n")
                handler.wfile.flush()
                self.sent[cam] += 1
        except (BrokenPipeError, ConnectionResetError, OSError):
            return
