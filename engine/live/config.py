"""Live settings: the ``[live]`` table of a settings file, merged over the defaults here."""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Mapping

from ..world.settings import check_keys
from .websocket import parse_origin


@dataclass(frozen=True)
class LiveConfig:
    """How ``swarmcap live`` captures, starts and sends.

    fps: the cameras' frame rate (Hz); None takes it from the first camera that declares
    one, else measures it from the frames' arrivals (MJPEG over HTTP declares none). plate_seconds: seconds of the start from which the
    plates are learned and the person found. stall_s: a camera with no new frame for this
    long is reported stalled and tracked without until it delivers again.
    reconnect_s: wait between attempts to reopen a stream that failed.
    osc / vmc: ``host:port`` UDP receivers of plain OSC joints and of the VMC protocol
    ("" sends none). http_port: the page, its WebSocket and the live view, on
    ``http_host`` (loopback by default; 0 picks a free port, -1 serves none). view_fps: how often the
    live view (the model over the four views) is drawn and sent; 0 draws none.
    allowed_origins: web origins (``http://host:port``) besides the page's own whose
    pages may open the page's WebSocket; their hosts are accepted in ``Host`` too.
    """

    fps: float | None = None
    plate_seconds: float = 3.0
    stall_s: float = 0.5
    reconnect_s: float = 1.0
    osc: str = ""
    vmc: str = ""
    http_host: str = "127.0.0.1"
    http_port: int = 8765
    view_fps: float = 4.0
    allowed_origins: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.fps is not None and not self.fps > 0:
            raise ValueError(f"[live] fps must be > 0, got {self.fps!r}")
        if not self.plate_seconds > 0:
            raise ValueError(f"[live] plate_seconds must be > 0, got {self.plate_seconds!r}")
        if not self.stall_s > 0:
            raise ValueError(f"[live] stall_s must be > 0, got {self.stall_s!r}")
        if not self.reconnect_s >= 0:
            raise ValueError(f"[live] reconnect_s must be >= 0, got {self.reconnect_s!r}")
        if not -1 <= int(self.http_port) <= 65535:
            raise ValueError(f"[live] http_port must be 0..65535 (or -1: no page), got {self.http_port!r}")
        if self.view_fps < 0:
            raise ValueError(f"[live] view_fps must be >= 0, got {self.view_fps!r}")
        origins = self.allowed_origins
        if isinstance(origins, str) or not all(isinstance(o, str) for o in origins):
            raise ValueError(f"[live] allowed_origins must be a list of origins such as "
                             f"[\"http://studio.lan:8765\"], got {origins!r}")
        for origin in origins:
            try:
                parse_origin(origin)
            except ValueError as exc:
                raise ValueError(f"[live] allowed_origins: {exc}") from None
        object.__setattr__(self, "allowed_origins", tuple(origins))
        for name in ("osc", "vmc"):
            value = getattr(self, name)
            if value:
                parse_endpoint(value, f"[live] {name}")

    @classmethod
    def from_table(cls, table: Mapping[str, Any], source: str = "config") -> "LiveConfig":
        try:
            check_keys(table, {f.name for f in fields(cls)}, "[live] keys")
            return cls(**dict(table))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{source}: {exc}") from None

    def with_(self, **changes: Any) -> "LiveConfig":
        return replace(self, **changes)

    def to_dict(self) -> dict:
        return asdict(self)


def parse_endpoint(text: str, what: str = "endpoint") -> tuple[str, int]:
    """``"host:port"`` (or ``":port"``, meaning loopback) -> ``(host, port)``."""
    host, sep, port = str(text).rpartition(":")
    if not sep or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"{what}: expected HOST:PORT (e.g. 127.0.0.1:39539), got {text!r}")
    return host or "127.0.0.1", int(port)
