"""What a frame and a session look like on the wire: compact observations, images, rigs.

Observation, per frame (``encode_observation`` / ``decode_observation``):

- silhouettes bit-packed along x (``np.packbits``, 1 bit a pixel), ``V * H * ceil(W / 8)`` bytes;
- edge distances as 8-bit steps of ``(d_max + 2) / 255`` px, saturating at 255. The
  fitness only reads distances below ``d_max`` (bilinearly), and a distance transform
  changes by at most sqrt(2) between neighbouring pixels, so every texel a sample can
  read next to one below ``d_max`` is below ``d_max + 2``: saturation changes no score,
  and the rounding moves a distance by at most 0.03 px at ``d_max = 12``;
- the learned landmarks where the frame has them (``keypoints``: J, the count): their 2D
  targets ``(V, J, 2)`` float32 px and weights ``(V, J)`` float32, little-endian, exactly;
  so that a worker scores the f3 term on the same landmarks as the coordinator;
- optionally each buffer deflated (zlib level 1); inflating is bounded by the exact
  expected size, so a small message cannot expand into a large one.

Images, per frame (``encode_images``): each view (and mask) as PNG, so that a worker can
run the observation pipeline itself. Cameras and body (``rig_fields``): JSON numbers,
which round-trip float64 exactly.
"""
from __future__ import annotations

import math
import zlib
from dataclasses import asdict
from typing import Sequence

import cv2
import numpy as np

from swarmcap.world.settings import check_keys, field_names

from .protocol import ProtocolError, array_from, get_dict, get_float, get_int, get_list, get_str

EDGE_MARGIN_PX = 2.0
#: the most landmarks a frame may carry per view
MAX_KEYPOINTS = 64
COMPRESSIONS = ("none", "zlib")


def edge_step(d_max: float) -> float:
    """Pixels per 8-bit step of the edge distances."""
    return (float(d_max) + EDGE_MARGIN_PX) / 255.0


def _deflate(buf: bytes, compress: str) -> bytes:
    return zlib.compress(buf, 1) if compress == "zlib" else buf


def _inflate(buf: bytes, compress: str, size: int, what: str) -> bytes:
    if compress == "none":
        if len(buf) != size:
            raise ProtocolError(f"{what}: {len(buf)} bytes, expected {size}")
        return buf
    d = zlib.decompressobj()
    try:
        out = d.decompress(buf, size)
    except zlib.error as exc:
        raise ProtocolError(f"{what}: not a zlib stream ({exc})") from None
    if len(out) != size or d.unconsumed_tail or not d.eof:
        raise ProtocolError(f"{what}: inflates to a size other than {size} bytes")
    return out


# ---------------------------------------------------------------- observation
def _quantise(edge_distance: np.ndarray, step: float) -> np.ndarray:
    """Edge distances ``(V, H, W)`` px as 8-bit steps of ``step`` px (saturating at 255)."""
    q = np.empty(np.shape(edge_distance), np.uint8)
    np.clip(np.rint(np.asarray(edge_distance) * np.float32(1.0 / step)), 0, 255, out=q, casting="unsafe")
    return q


def as_received(obs, d_max: float):
    """The ``Observation`` a worker decodes from ``encode_observation(obs, d_max)``, made
    here without the round trip: the silhouettes are sent losslessly, so only the edge
    distances change (to their 8-bit steps)."""
    from dataclasses import replace

    step = edge_step(d_max)
    return replace(obs, edge_distance=_quantise(obs.edge_distance, step).astype(np.float32) * np.float32(step))


def encode_observation(obs, d_max: float, compress: str = "none") -> tuple[dict, list[bytes]]:
    """``(fields, buffers)`` of an ``Observation``: silhouettes and 8-bit edge distances."""
    if compress not in COMPRESSIONS:
        raise ValueError(f"compress must be one of {COMPRESSIONS}, got {compress!r}")
    V, H, W = obs.silhouette.shape
    bits = np.packbits(np.asarray(obs.silhouette) != 0, axis=-1)
    step = edge_step(d_max)
    q = _quantise(obs.edge_distance, step)
    fields_ = {"views": V, "height": H, "width": W, "scale": float(obs.scale), "edge_step": step,
               "compress": compress, "keypoints": 0}
    buffers = [_deflate(bits.tobytes(), compress), _deflate(q.tobytes(), compress)]
    if obs.keypoints is not None:
        fields_["keypoints"] = int(obs.keypoints.shape[1])
        buffers += [_deflate(np.ascontiguousarray(obs.keypoints, "<f4").tobytes(), compress),
                    _deflate(np.ascontiguousarray(obs.keypoint_weight, "<f4").tobytes(), compress)]
    return fields_, buffers


def decode_observation(header: dict, buffers: Sequence[bytes], cameras, d_max: float):
    """The ``Observation`` of a frame message; ``cameras``: the session's full-size ``CameraGroup``."""
    from swarmcap.vision.observation import Observation
    from swarmcap.vision.preprocess import pack_bits_fast

    V = get_int(header, "views", 1, 64)
    H = get_int(header, "height", 1, 16384)
    W = get_int(header, "width", 1, 16384)
    scale = get_float(header, "scale", 1e-3, 1.0)
    step = get_float(header, "edge_step", 1e-6, 1e3)
    compress = get_str(header, "compress", 8, COMPRESSIONS)
    J = get_int(header, "keypoints", 0, MAX_KEYPOINTS) if "keypoints" in header else 0
    want = 4 if J else 2
    if len(buffers) != want:
        raise ProtocolError(f"an observation with {J} landmarks has {want} buffers (silhouettes, edge distances"
                            f"{', landmarks, their weights' if J else ''}), got {len(buffers)}")
    if V != len(cameras):
        raise ProtocolError(f"observation of {V} views for a session of {len(cameras)} cameras")
    if not math.isclose(step, edge_step(d_max), rel_tol=1e-9):
        raise ProtocolError(f"edge_step {step} does not match the session's d_max {d_max}")
    cams = cameras.scaled(scale)
    if any(c.size != (W, H) for c in cams):
        raise ProtocolError(f"observation is {W}x{H} but the cameras at scale {scale} are "
                            f"{', '.join(f'{c.size[0]}x{c.size[1]}' for c in cams)}")
    row = (W + 7) // 8
    bits = array_from(_inflate(buffers[0], compress, V * H * row, "silhouettes"), "u1", (V, H, row), "silhouettes")
    sil = np.unpackbits(bits, axis=-1, count=W)
    q = array_from(_inflate(buffers[1], compress, V * H * W, "edge distances"), "u1", (V, H, W), "edge distances")
    edt = q.astype(np.float32) * np.float32(step)
    kp = kw = None
    if J:
        kp = array_from(_inflate(buffers[2], compress, V * J * 2 * 4, "landmarks"), "<f4", (V, J, 2), "landmarks")
        kw = array_from(_inflate(buffers[3], compress, V * J * 4, "landmark weights"), "<f4", (V, J),
                        "landmark weights")
    try:
        return Observation(silhouette=sil, silhouette_bits=pack_bits_fast(sil),
                           silhouette_area=np.count_nonzero(sil.reshape(V, -1), axis=1).astype(np.int64),
                           edge_distance=edt, cameras=cams, scale=scale, keypoints=kp, keypoint_weight=kw)
    except ValueError as exc:            # e.g. a NaN landmark with a weight, or a negative weight
        raise ProtocolError(f"observation: {exc}") from None


# ---------------------------------------------------------------- images
def _png(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", np.asarray(img), [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise ValueError("cv2.imencode could not write a PNG")
    return buf.tobytes()


def encode_images(images: Sequence[np.ndarray], masks: Sequence[np.ndarray] | None = None) -> tuple[dict, list[bytes]]:
    """``(fields, buffers)`` of one frame's images (and masks) as lossless PNG."""
    bufs = [_png(im) for im in images]
    if masks is not None:
        bufs += [_png(m) for m in masks]
    return {"views": len(images), "masks": masks is not None}, bufs


def decode_png(buf: bytes, size: tuple[int, int], what: str) -> np.ndarray:
    if not buf.startswith(b"\x89PNG\r\n\x1a\n"):
        raise ProtocolError(f"{what} is not a PNG")
    # the header's width and height, checked before decoding so that no picture bomb is inflated
    w, h = int.from_bytes(buf[16:20], "big"), int.from_bytes(buf[20:24], "big")
    if (w, h) != tuple(size):
        raise ProtocolError(f"{what} is {w}x{h}, the camera is {size[0]}x{size[1]}")
    img = cv2.imdecode(np.frombuffer(buf, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None or (img.shape[1], img.shape[0]) != tuple(size) or img.dtype != np.uint8:
        raise ProtocolError(f"{what} does not decode to a {size[0]}x{size[1]} 8-bit image")
    return img


def decode_images(header: dict, buffers: Sequence[bytes], cameras) -> tuple[list[np.ndarray], list[np.ndarray] | None]:
    V = get_int(header, "views", 1, 64)
    masks = header.get("masks")
    if not isinstance(masks, bool):
        raise ProtocolError("header field 'masks' must be true or false")
    if V != len(cameras) or len(buffers) != V * (2 if masks else 1):
        raise ProtocolError(f"{len(buffers)} image buffers for {len(cameras)} cameras (masks: {masks})")
    images = [decode_png(b, c.size, f"image of {c.name}") for b, c in zip(buffers[:V], cameras)]
    mks = [decode_png(b, c.size, f"mask of {c.name}") for b, c in zip(buffers[V:], cameras)] if masks else None
    return images, mks


# ---------------------------------------------------------------- rig: cameras and body
def rig_fields(cameras, body) -> dict:
    """Cameras (full size) and body as JSON-ready numbers."""
    cams = [{"name": c.name, "size": list(c.size), "matrix": c.matrix.tolist(), "dist": c.dist.tolist(),
             "rvec": c.rvec.tolist(), "tvec": c.tvec.tolist()} for c in cameras]
    return {"cameras": cams, "body": {"lengths": {k: float(v) for k, v in body.lengths.items()},
                                      "radii": {k: [float(a), float(b)] for k, (a, b) in body.radii.items()}}}


def cameras_from(header: dict):
    from swarmcap.world.cameras import Camera, CameraGroup

    raw = header.get("cameras")
    if not isinstance(raw, list) or not 1 <= len(raw) <= 64:
        raise ProtocolError("header field 'cameras' must be a list of 1-64 cameras")
    cams = []
    for i, c in enumerate(raw):
        if not isinstance(c, dict) or set(c) != {"name", "size", "matrix", "dist", "rvec", "tvec"}:
            raise ProtocolError(f"camera {i} must have exactly name, size, matrix, dist, rvec, tvec")
        try:
            cams.append(Camera(name=get_str(c, "name", 128), size=tuple(get_list(c, "size", int, 2)),
                               matrix=np.array(c["matrix"], dtype=np.float64), dist=np.array(c["dist"], np.float64),
                               rvec=np.array(c["rvec"], np.float64), tvec=np.array(c["tvec"], np.float64)))
        except (TypeError, ValueError) as exc:
            raise ProtocolError(f"camera {i}: {exc}") from None
    return CameraGroup(cams)


def body_from(header: dict):
    from swarmcap.world.body import Body

    raw = get_dict(header, "body")
    try:
        lengths = {str(k): float(v) for k, v in get_dict(raw, "lengths").items()}
        radii = {str(k): (float(v[0]), float(v[1])) for k, v in get_dict(raw, "radii").items() if len(v) == 2}
        return Body(lengths=lengths, radii=radii)
    except (TypeError, ValueError, KeyError) as exc:
        raise ProtocolError(f"body: {exc}") from None


def dataclass_from(cls, table, what: str):
    """``cls(**table)`` for a frozen settings dataclass, with unknown keys and bad values as ProtocolError."""
    if not isinstance(table, dict):
        raise ProtocolError(f"{what} must be an object")
    check_keys(table, field_names(cls), f"{what} keys", error=ProtocolError)
    try:
        return cls(**table)
    except (TypeError, ValueError) as exc:
        raise ProtocolError(f"{what}: {exc}") from None


def dataclass_fields(obj) -> dict:
    return asdict(obj)
