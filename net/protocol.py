"""Wire format of everything swarmcap sends between machines.

Every message is a ZeroMQ multipart message of a JSON header and raw buffers::

    best (PUB/SUB between workers):  [BEST_TOPIC, header, pose]
    control (DEALER -> ROUTER):      [header, buffer, buffer, ...]

- ``header``: a UTF-8 JSON object that always has ``"v"`` (``VERSION``), ``"kind"``
  and ``"session"`` (the session id, ``""`` before a session exists);
- buffers: raw little-endian numpy arrays (``np.frombuffer``; their dtype and shape are
  fixed by the kind and the session) or encoded images.

Nothing from the network is unpickled or evaluated. A message that breaks a rule
raises :class:`ProtocolError` whose ``reason`` is one of ``REASONS``; receivers drop it
and count it under that reason, never crash.

Best messages carry ``session``, ``swarm``, ``frame``, ``round`` (the how-manieth
exchange of the frame, from 0), ``fitness``, ``layout`` (the fingerprint of the pose
layout), ``t`` (the sender's wall clock at publication, s), ``dtype`` and ``shape``; the
pose is ``8 * D`` bytes of float64.
"""
from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from .security import endpoint_host

# ---------------------------------------------------------------- constants
VERSION = 2
BEST_TOPIC = b"swarmcap.best"
DTYPE = "<f8"
MAX_HEADER_BYTES = 256 * 1024          # session headers carry cameras and settings
MAX_BEST_HEADER_BYTES = 1024
MAX_BUFFERS = 64
SESSION_RE = re.compile(r"^[0-9a-f]{8,64}$")

#: control kinds, coordinator -> worker
TO_WORKER = ("hello", "session", "frame", "heartbeat", "end")
#: control kinds, worker -> coordinator
TO_COORDINATOR = ("status", "ready", "refused", "result", "heartbeat", "ended", "leaving")

#: a frame is sent again (to the workers still up) at most MAX_ATTEMPTS - 1 times; on the
#: exchange, the bests of attempt a of frame t are tagged with frame t * MAX_ATTEMPTS + a,
#: so that an abandoned attempt's bests count as late
MAX_ATTEMPTS = 4

#: why a message was dropped (the receivers' counters use these names)
REASONS = ("malformed", "version", "oversized", "layout", "wrong_session", "outside_window", "late",
           "unexpected", "limits", "outside_limits")

BEST_KEYS = {"v", "kind", "session", "swarm", "frame", "round", "fitness", "layout", "t", "dtype", "shape"}


def layout_fingerprint(names: Sequence[str]) -> str:
    """12 hex digits naming a pose layout (its degree-of-freedom names in order)."""
    return hashlib.sha256(",".join(names).encode()).hexdigest()[:12]


def pose_layout_id() -> str:
    """Fingerprint of swarmcap's pose layout (``engine/data/pose_layout.toml``)."""
    from swarmcap.world.pose import LAYOUT

    return layout_fingerprint(LAYOUT.names)


class ProtocolError(ValueError):
    """A message that breaks the wire format; ``reason`` is one of ``REASONS``."""

    def __init__(self, message: str, reason: str = "malformed"):
        super().__init__(message)
        self.reason = reason


# ---------------------------------------------------------------- header fields
def _header(raw: bytes, limit: int) -> dict:
    if len(raw) > limit:
        raise ProtocolError(f"header of {len(raw)} bytes exceeds {limit}", "oversized")
    try:
        header = json.loads(bytes(raw).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ProtocolError(f"header is not UTF-8 JSON: {exc}") from None
    if not isinstance(header, dict):
        raise ProtocolError(f"header must be a JSON object, got {type(header).__name__}")
    if header.get("v") != VERSION:
        raise ProtocolError(f"protocol version {header.get('v')!r}, this node speaks {VERSION}", "version")
    return header


def get_int(header: dict, key: str, low: int = 0, high: int | None = None) -> int:
    """``header[key]`` as an int in [low, high], else ``ProtocolError`` naming the field."""
    value = header.get(key)
    if not isinstance(value, int) or isinstance(value, bool) or value < low or (high is not None and value > high):
        bound = f"in [{low}, {high}]" if high is not None else f">= {low}"
        raise ProtocolError(f"header field {key!r} must be an integer {bound}, got {value!r}")
    return value


def get_float(header: dict, key: str, low: float = -math.inf, high: float = math.inf) -> float:
    value = header.get(key)
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) \
            or not low <= value <= high:
        raise ProtocolError(f"header field {key!r} must be a finite number in [{low}, {high}], got {value!r}")
    return float(value)


def get_str(header: dict, key: str, max_len: int = 256, choices: Sequence[str] | None = None) -> str:
    value = header.get(key)
    if not isinstance(value, str) or len(value) > max_len or (choices is not None and value not in choices):
        what = f"one of {list(choices)}" if choices is not None else f"a string of at most {max_len} characters"
        raise ProtocolError(f"header field {key!r} must be {what}, got {str(value)[:80]!r}")
    return value


def get_list(header: dict, key: str, kind: type | tuple[type, ...], max_len: int = 4096) -> list:
    value = header.get(key)
    if not isinstance(value, list) or len(value) > max_len or \
            not all(isinstance(v, kind) and not isinstance(v, bool) for v in value):
        kinds = kind if isinstance(kind, tuple) else (kind,)
        raise ProtocolError(f"header field {key!r} must be a list of at most {max_len} "
                            f"{' or '.join(k.__name__ for k in kinds)}")
    return value


def get_dict(header: dict, key: str) -> dict:
    value = header.get(key)
    if not isinstance(value, dict):
        raise ProtocolError(f"header field {key!r} must be an object, got {type(value).__name__}")
    return value


def array_from(buffer: bytes, dtype: str, shape: tuple[int, ...], what: str) -> np.ndarray:
    """A copy of ``buffer`` as an array of ``dtype`` and ``shape``; the byte count must match exactly."""
    dt = np.dtype(dtype)
    need = dt.itemsize * int(np.prod(shape, dtype=np.int64))
    if len(buffer) != need:
        raise ProtocolError(f"{what}: {len(buffer)} bytes, shape {list(shape)} of {dtype} needs {need}")
    return np.frombuffer(bytes(buffer), dtype=dt).reshape(shape).copy()


def finite_array(buffer: bytes, dtype: str, shape: tuple[int, ...], what: str) -> np.ndarray:
    arr = array_from(buffer, dtype, shape, what)
    if not np.all(np.isfinite(arr)):
        raise ProtocolError(f"{what} has non-finite values")
    return arr


# ---------------------------------------------------------------- control messages
@dataclass(frozen=True)
class Message:
    """A decoded control message: ``kind``, ``session``, the whole ``header`` and raw ``buffers``."""

    kind: str
    session: str
    header: dict
    buffers: tuple[bytes, ...]

    @property
    def nbytes(self) -> int:
        return sum(len(b) for b in self.buffers)


def pack(kind: str, session: str, fields: dict[str, Any] | None = None, buffers: Sequence[bytes] = ()) -> list:
    """Frames of a control message (header first); buffers may be bytes or numpy arrays."""
    header = {"v": VERSION, "kind": kind, "session": session, **(fields or {})}
    out = [json.dumps(header, separators=(",", ":"), allow_nan=False).encode()]
    for b in buffers:
        out.append(np.ascontiguousarray(b).data if isinstance(b, np.ndarray) else b)
    return out


def unpack(frames: Sequence[bytes], kinds: Sequence[str], max_bytes: int) -> Message:
    """Parse a control message of one of ``kinds``, at most ``max_bytes`` in all."""
    if not frames:
        raise ProtocolError("empty message")
    total = sum(len(f) for f in frames)
    if total > max_bytes:
        raise ProtocolError(f"message of {total} bytes exceeds the limit of {max_bytes}", "oversized")
    if len(frames) > 1 + MAX_BUFFERS:
        raise ProtocolError(f"{len(frames) - 1} buffers, at most {MAX_BUFFERS} allowed")
    header = _header(frames[0], MAX_HEADER_BYTES)
    kind = get_str(header, "kind", 32)
    if kind not in kinds:
        raise ProtocolError(f"unknown message kind {kind!r} here (expected one of {list(kinds)})")
    session = get_str(header, "session", 64)
    if session and not SESSION_RE.match(session):
        raise ProtocolError(f"session id must be 8-64 lowercase hex digits, got {session[:80]!r}")
    return Message(kind=kind, session=session, header=header, buffers=tuple(bytes(f) for f in frames[1:]))


# ---------------------------------------------------------------- best messages
@dataclass(frozen=True)
class BestMessage:
    """One published best: session id, swarm id, frame index, exchange round, fitness
    (lower is better), pose ``(D,)``, the sender's wall-clock time of publication ``sent`` (s)."""

    swarm: int
    frame: int
    fitness: float
    pose: np.ndarray
    session: str = ""
    sent: float = 0.0
    round: int = 0


def encode(swarm: int, frame: int, pose: np.ndarray, fitness: float, session: str = "",
           layout: str | None = None, sent: float = 0.0, round: int = 0) -> list[bytes]:
    """The three frames of a best-particle message."""
    arr = np.ascontiguousarray(pose, dtype=DTYPE).ravel()
    header = {"v": VERSION, "kind": "best", "session": session, "swarm": int(swarm), "frame": int(frame),
              "round": int(round), "fitness": float(fitness), "layout": layout if layout is not None else pose_layout_id(),
              "t": float(sent), "dtype": DTYPE, "shape": [int(arr.size)]}
    return [BEST_TOPIC, json.dumps(header, separators=(",", ":")).encode(), arr.tobytes()]


def decode(frames: Sequence[bytes], dim: int, layout: str | None = None) -> BestMessage:
    """Parse and check a received best against the expected pose size ``dim`` and ``layout``."""
    if len(frames) != 3:
        raise ProtocolError(f"expected 3 frames (topic, header, payload), got {len(frames)}")
    topic, raw_header, payload = frames
    if topic != BEST_TOPIC:
        raise ProtocolError(f"unknown topic {bytes(topic[:32])!r}")
    header = _header(raw_header, MAX_BEST_HEADER_BYTES)
    if set(header) != BEST_KEYS:
        raise ProtocolError(f"header must have exactly the keys {sorted(BEST_KEYS)}, got {sorted(header)}")
    if header["kind"] != "best":
        raise ProtocolError(f"kind must be 'best', got {header['kind']!r}")
    session = get_str(header, "session", 64)
    expected_layout = layout if layout is not None else pose_layout_id()
    if header["layout"] != expected_layout:
        raise ProtocolError(f"pose layout {str(header['layout'])[:40]!r}, this node uses {expected_layout!r}",
                            "layout")
    if header["dtype"] != DTYPE:
        raise ProtocolError(f"dtype must be {DTYPE!r}, got {header['dtype']!r}")
    if header["shape"] != [dim]:
        raise ProtocolError(f"shape must be [{dim}], got {header['shape']!r}", "layout")
    fitness = get_float(header, "fitness")
    sent = get_float(header, "t", 0.0)
    pose = finite_array(payload, DTYPE, (dim,), "pose")
    return BestMessage(swarm=get_int(header, "swarm"), frame=get_int(header, "frame"), fitness=fitness, pose=pose,
                       session=session, sent=sent, round=get_int(header, "round"))


# ---------------------------------------------------------------- typed control records
#: a host name or address, as a worker may advertise its bests' host
_HOST_RE = re.compile(r"[A-Za-z0-9_.:\[\]-]+")


@dataclass(frozen=True)
class WorkerStatus:
    """A worker's ``status`` answer: its bests' port and host ("" : the control host), its
    CURVE public key (None: plain TCP), the session it serves ("": none)."""

    publish_port: int
    publish_host: str
    public_key: str | None
    busy_session: str

    @classmethod
    def parse(cls, header: dict) -> "WorkerStatus":
        """Peers are given the port, host and key: each must be sane."""
        port = get_int(header, "publish_port", 1, 65535)
        host = get_str(header, "publish_host", 255)
        if host and not _HOST_RE.fullmatch(host):
            raise ProtocolError(f"publish_host {host[:80]!r} is not a host name or address")
        key = header.get("public_key")
        if key is not None and not (isinstance(key, str) and len(key) == 40):
            raise ProtocolError("public_key must be 40 Z85 characters or null")
        return cls(port, host, key, get_str(header, "busy_session", 64))


@dataclass(frozen=True)
class SessionTimers:
    """The heartbeat period and the silence after which a session is dropped (s), of a ``session``."""

    heartbeat_s: float
    timeout_s: float

    @classmethod
    def parse(cls, header: dict) -> "SessionTimers":
        heartbeat = get_float(header, "heartbeat_s", 0.01, 60.0)
        return cls(heartbeat, get_float(header, "timeout_s", 2 * heartbeat, 3600.0))


@dataclass(frozen=True)
class SessionRequest:
    """The fields of a ``session`` message that are not the rig: the pose layout must be this
    node's; scale (of the working images, (0, 1]), seed, sigma ``(D,)`` (> 0), what each
    frame carries (``send``), the exchange's window (frames), lockstep and its wait (s).
    The settings tables (``swarm``, ``fitness``, ``preprocess``) and the rig stay in
    ``header`` for ``swarmcap.net.compact`` to read."""

    scale: float
    seed: int
    sigma: np.ndarray
    send: str
    window: int
    lockstep: bool
    lockstep_wait_s: float
    header: dict

    @classmethod
    def parse(cls, header: dict) -> "SessionRequest":
        from swarmcap.world.pose import LAYOUT

        if get_str(header, "layout", 64) != pose_layout_id() or get_int(header, "dim") != LAYOUT.size:
            raise ProtocolError(f"pose layout {header.get('layout')!r} of {header.get('dim')!r} values; this worker "
                                f"uses {pose_layout_id()!r} of {LAYOUT.size}", "layout")
        scale = get_float(header, "scale", 1e-3, 1.0)
        seed = get_int(header, "seed")
        sigma = np.array(get_list(header, "sigma", (int, float), LAYOUT.size), dtype=np.float64)
        if sigma.shape != (LAYOUT.size,) or not np.all(np.isfinite(sigma)) or np.any(sigma <= 0):
            raise ProtocolError(f"sigma must be {LAYOUT.size} positive numbers")
        send = get_str(header, "send", 16, ("observation", "images"))
        window = get_int(header, "window", 0, 100)
        lockstep = header.get("lockstep")
        if not isinstance(lockstep, bool):
            raise ProtocolError("header field 'lockstep' must be true or false")
        wait_s = get_float(header, "lockstep_wait_ms", 0.0, 3.6e6) / 1e3
        return cls(scale, seed, sigma, send, window, lockstep, wait_s, header)


def frame_key(header: dict) -> tuple[int, int]:
    """``(frame, attempt)`` of a ``frame`` or ``result`` header."""
    return get_int(header, "frame"), get_int(header, "attempt", 0, MAX_ATTEMPTS - 1)


@dataclass(frozen=True)
class FrameRequest:
    """A ``frame`` message against its session's ``swarms`` sub-swarms: frame index, attempt,
    the sub-swarm ids to run (distinct, sorted), the peers ``(bests endpoint, public key or
    None, their ids)``, the encoded observation or images (``data``), the centre pose ``(D,)``."""

    frame: int
    attempt: int
    swarm_ids: tuple[int, ...]
    peers: tuple[tuple[str, str | None, list], ...]
    data: dict
    center: np.ndarray

    @classmethod
    def parse(cls, msg: Message, swarms: int, dim: int) -> "FrameRequest":
        h = msg.header
        frame, attempt = frame_key(h)
        ids = tuple(get_list(h, "swarm_ids", int, swarms))
        if not ids or len(set(ids)) != len(ids) or min(ids) < 0 or max(ids) >= swarms:
            raise ProtocolError(f"swarm_ids must be distinct ids in [0, {swarms}), got {list(ids)[:16]}")
        peers = []
        for p in get_list(h, "peers", list, swarms):
            if len(p) != 3 or not isinstance(p[0], str) or not (p[1] is None or isinstance(p[1], str)) \
                    or not isinstance(p[2], list) or not all(isinstance(i, int) for i in p[2]):
                raise ProtocolError("peers must be [endpoint, public key or null, [swarm ids]]")
            try:
                endpoint_host(p[0])
            except ValueError as exc:
                raise ProtocolError(str(exc)) from None
            peers.append((p[0], p[1], p[2]))
        if not msg.buffers:
            raise ProtocolError("a frame needs the centre pose as its first buffer")
        center = finite_array(msg.buffers[0], "<f8", (dim,), "centre pose")
        data = h.get("data")
        if not isinstance(data, dict):
            raise ProtocolError("a frame needs its 'data' fields (the observation or images)")
        return cls(frame, attempt, tuple(sorted(ids)), tuple(peers), data, center)


@dataclass(frozen=True)
class ResultAnswer:
    """A worker's ``result``: its best fitness (finite) and pose ``(D,)`` (finite, within the
    joint limits, else ``ProtocolError`` with reason ``outside_limits``); ``header`` holds
    the figures (``swarm_ids``, ``init_fitness``, ``ms``, ``evaluations``, ``exchange``)."""

    fitness: float
    pose: np.ndarray
    header: dict

    @classmethod
    def parse(cls, msg: Message) -> "ResultAnswer":
        from swarmcap.world.pose import LAYOUT

        pose = finite_array(msg.buffers[0] if msg.buffers else b"", "<f8", (LAYOUT.size,), "best pose")
        try:
            fitness = float(msg.header["fitness"])
        except (KeyError, TypeError, ValueError):
            raise ProtocolError("result: fitness is missing or not a number") from None
        if not np.isfinite(fitness):
            raise ProtocolError("fitness is not finite")
        if not LAYOUT.within(pose):
            raise ProtocolError("best pose is outside the joint limits", "outside_limits")
        return cls(fitness, pose, msg.header)
