"""A take's views served as live RTSP streams (H.264 over RTP) on loopback, at the take's
frame rate: what most IP cameras speak, for tests and demos of ``swarmcap live``.

``RtspServer(take)`` serves ``rtsp://127.0.0.1:PORT/<camera>`` for each camera; the clock,
lead-in, bounce and stalls are ``swarmcap.lab.played_take``'s. Each client gets its own H.264 encoder (libx264 through PyAV, no B-frames, a
key frame every second, the parameter sets in band), whose RTP packets FFmpeg's RTP muxer
cuts (RFC 6184) and this module sends interleaved on the RTSP connection (RTSP 1.0,
RFC 2326 section 10.12): RTP over TCP, which a client asking for UDP is told to use
(461 Unsupported Transport, after which FFmpeg's and most clients ask again for TCP).
"""
from __future__ import annotations

import socket
import socketserver
import struct
import threading

import cv2
import numpy as np

from .played_take import PlayedTake

#: what DESCRIBE answers: one H.264 video track, RTP payload type 96, parameter sets in band
SDP = ("v=0\r\no=- 0 0 IN IP4 127.0.0.1\r\ns=swarmcap\r\nc=IN IP4 127.0.0.1\r\nt=0 0\r\n"
       "m=video 0 RTP/AVP 96\r\na=rtpmap:96 H264/90000\r\na=fmtp:96 packetization-mode=1\r\n"
       "a=control:track1\r\n")
#: RTP packet size (bytes) handed to the muxer
PACKET = 1400
#: longest RTSP request read (bytes): a longer one closes the connection
MAX_REQUEST = 8192


class _Packets:
    """The file PyAV's RTP muxer writes to: each write is one RTP packet, sent interleaved."""

    def __init__(self, send):
        self.send = send

    def write(self, data) -> int:
        data = bytes(data)
        self.send(b"$\x00" + struct.pack(">H", len(data)) + data)
        return len(data)

    def flush(self) -> None:
        pass


class RtspServer(PlayedTake):
    """See the module docstring and ``PlayedTake`` (host, port: where to listen; 0 picks a port)."""

    def __init__(self, images, names, fps, host: str = "127.0.0.1", port: int = 0, **kw):
        super().__init__(images, names, fps, **kw)
        h, w = self._frame(0, 0).shape[:2]
        if w % 2 or h % 2:
            raise ValueError(f"RTSP streams are H.264 4:2:0, which needs an even width and height; the views are "
                             f"{w}x{h}: serve them at another scale")
        server = self

        class Handler(socketserver.BaseRequestHandler):
            def handle(self):
                server._session(self.request)

        class TCP(socketserver.ThreadingTCPServer):
            allow_reuse_address = True
            daemon_threads = True

        self.rtsp = TCP((host, port), Handler)
        self.port = self.rtsp.server_address[1]

    def url(self, name: str) -> str:
        return f"rtsp://127.0.0.1:{self.port}/{name}"

    def _serve_threads(self) -> list[threading.Thread]:
        return [threading.Thread(target=self.rtsp.serve_forever, name="rtsp", daemon=True)]

    def _shutdown(self) -> None:
        self.rtsp.shutdown()
        self.rtsp.server_close()

    # ------------------------------------------------------------ one client
    def _session(self, sock: socket.socket) -> None:
        lock = threading.Lock()

        def send(data: bytes) -> None:
            with lock:
                sock.sendall(data)

        state = {"cam": None, "playing": False}
        buf = b""
        try:
            while not self.closed:
                chunk = sock.recv(4096)
                if not chunk:
                    return
                requests, buf = _split_requests(buf + chunk)
                if buf is None:                       # a request longer than MAX_REQUEST
                    return
                for method, url, fields in requests:
                    if not self._answer(method, url, fields, state, send):
                        return
        except OSError:
            return
        finally:
            try:
                sock.close()
            except OSError:
                pass

    def _answer(self, method: str, url: str, fields: dict, state: dict, send) -> bool:
        """Answer one request; False when the session ends (TEARDOWN)."""
        cseq = fields.get("cseq", "0")
        name = url.split("/")[3] if url.count("/") >= 3 else ""
        if method == "OPTIONS":
            send(_reply(cseq, "Public: OPTIONS, DESCRIBE, SETUP, PLAY, TEARDOWN"))
        elif name not in self.names:
            send(_reply(cseq, status="404 Not Found"))
        elif method == "DESCRIBE":
            state["cam"] = self.names.index(name)
            send(_reply(cseq, f"Content-Base: rtsp://127.0.0.1:{self.port}/{name}/\r\n"
                              f"Content-Type: application/sdp", SDP))
        elif method == "SETUP":
            state["cam"] = self.names.index(name)
            if "TCP" not in fields.get("transport", ""):
                send(_reply(cseq, status="461 Unsupported Transport"))
            else:
                send(_reply(cseq, "Transport: RTP/AVP/TCP;unicast;interleaved=0-1\r\nSession: 1"))
        elif method == "PLAY" and state["cam"] is not None and not state["playing"]:
            send(_reply(cseq, "Session: 1\r\nRange: npt=0.000-"))
            state["playing"] = True
            threading.Thread(target=self._play, args=(state["cam"], send), daemon=True).start()
        elif method == "TEARDOWN":
            send(_reply(cseq, "Session: 1"))
            return False
        else:
            send(_reply(cseq, status="455 Method Not Valid in This State"))
        return True

    def _play(self, cam: int, send) -> None:
        """Encode and send camera ``cam``'s frames, one per tick, until the client goes."""
        import av

        h, w = self._frame(cam, max(self.tick, 0)).shape[:2]
        out = av.open(_Packets(send), "w", format="rtp", options={"packetsize": str(PACKET)})
        stream = out.add_stream("libx264", rate=int(round(self.fps)),
                                options={"preset": "ultrafast", "tune": "zerolatency", "crf": "16",
                                         "x264-params": f"keyint={int(round(self.fps))}:repeat-headers=1"})
        stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
        n, last = 0, self.tick
        try:
            while not self.closed:
                last = self.next_tick(last)
                if self.stalled(cam):
                    continue
                frame = av.VideoFrame.from_ndarray(self._frame(cam, last), format="bgr24")
                frame.pts = n
                n += 1
                for packet in stream.encode(frame):
                    out.mux(packet)
                self.sent[cam] += 1
        except OSError:
            pass
        finally:
            try:
                out.close()
            except Exception:
                pass

    def _frame(self, cam: int, tick: int) -> np.ndarray:
        return cv2.imdecode(np.frombuffer(self.jpeg_at(cam, tick), np.uint8), cv2.IMREAD_COLOR)


def _split_requests(buf: bytes) -> tuple[list[tuple[str, str, dict]], bytes | None]:
    """The whole requests at the start of ``buf`` as ``(method, url, fields)`` (field names
    lower-case), the client's interleaved ``$`` frames (its RTCP) skipped, and the bytes
    left; None left when an unfinished request is over ``MAX_REQUEST``."""
    out = []
    while True:
        if buf[:1] == b"$":
            n = struct.unpack(">H", buf[2:4])[0] if len(buf) >= 4 else None
            if n is None or len(buf) < 4 + n:
                return out, buf
            buf = buf[4 + n:]
            continue
        end = buf.find(b"\r\n\r\n")
        if end < 0:
            return out, (None if len(buf) > MAX_REQUEST else buf)
        head, buf = buf[:end].decode("latin-1"), buf[end + 4:]
        lines = head.split("\r\n")
        method, url = (lines[0].split(" ") + ["", ""])[:2]
        out.append((method, url, {k.strip().lower(): v.strip() for k, _, v in (ln.partition(":") for ln in lines[1:])}))


def _reply(cseq: str, headers: str = "", body: str = "", status: str = "200 OK") -> bytes:
    text = f"RTSP/1.0 {status}\r\nCSeq: {cseq}\r\n"
    if headers:
        text += headers + "\r\n"
    if body:
        text += f"Content-Length: {len(body.encode())}\r\n\r\n{body}"
    else:
        text += "\r\n"
    return text.encode("latin-1")
