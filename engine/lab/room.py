"""The lab's look: procedural room textures, lighting, shadows, illumination drift and sensor noise.

All textures are made from a seeded ``numpy`` generator and sampled per camera pixel
by casting its ray against the room's box (floor, four walls, ceiling) and
``cv2.remap``. Images are composed in float32 BGR 0-255 and turned into uint8 by
``Sensor.expose`` (lens blur, gain, Gaussian + shot noise).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from .layout import Room
from .render import Hits, RayMap

#: Direction towards the main (distant) light: high, from the south-west.
LIGHT_DIR = np.array([-0.35, -0.45, 1.0]) / np.linalg.norm([-0.35, -0.45, 1.0])
AMBIENT = 0.45
DIFFUSE = 0.65
TEXEL = 5.0  # mm per texture pixel


@dataclass(frozen=True)
class NoiseConfig:
    """Image degradations. Gains are relative; noise sigmas in grey levels (0-255).

    sensor_sigma: read noise; shot: extra variance per grey level; blur_sigma: lens
    blur in full-size pixels (scaled with the image); gain_drift: amplitude of a slow
    global illumination change over the take (per camera phase); flicker: per-frame
    random gain; shadow: darkening of the floor in the subject's shadow (0 = none);
    shadow_blur: penumbra sigma in mm on the floor.
    """

    sensor_sigma: float = 2.5
    shot: float = 0.02
    blur_sigma: float = 2.0
    gain_drift: float = 0.06
    flicker: float = 0.015
    shadow: float = 0.35
    shadow_blur: float = 60.0


NOISE_PRESETS: dict[str, NoiseConfig] = {
    "none": NoiseConfig(sensor_sigma=0.0, shot=0.0, blur_sigma=0.0, gain_drift=0.0, flicker=0.0, shadow=0.0),
    "low": NoiseConfig(sensor_sigma=1.2, shot=0.01, blur_sigma=1.5, gain_drift=0.03, flicker=0.007, shadow=0.25),
    "medium": NoiseConfig(),
    "high": NoiseConfig(sensor_sigma=5.0, shot=0.04, blur_sigma=3.0, gain_drift=0.12, flicker=0.03, shadow=0.5),
}


def noise_config(noise: str | float | NoiseConfig) -> NoiseConfig:
    """A ``NoiseConfig`` from a preset name, a factor on "medium" (noise levels only), or itself."""
    if isinstance(noise, NoiseConfig):
        return noise
    if isinstance(noise, str):
        if noise in NOISE_PRESETS:
            return NOISE_PRESETS[noise]
        try:
            noise = float(noise)
        except ValueError:
            raise ValueError(f"unknown noise {noise!r}; choose one of {', '.join(NOISE_PRESETS)} or a factor") from None
    f = float(noise)
    if not (math.isfinite(f) and f >= 0):
        raise ValueError(f"noise factor must be a non-negative number, got {noise!r}")
    m = NOISE_PRESETS["medium"]
    return replace(m, sensor_sigma=m.sensor_sigma * f, shot=m.shot * f, gain_drift=m.gain_drift * f,
                   flicker=m.flicker * f)


# ---------------------------------------------------------------- textures

def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], cell: float) -> np.ndarray:
    """Value noise ``shape`` float32 in about [-1, 1] with features of ``cell`` texels."""
    h, w = shape
    gh, gw = max(2, int(h / cell) + 2), max(2, int(w / cell) + 2)
    grid = rng.uniform(-1, 1, (gh, gw)).astype(np.float32)
    return cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)


def floor_texture(rng: np.random.Generator, room: Room) -> np.ndarray:
    """Floor tiles (BGR float32, 0-255, ``TEXEL`` mm per pixel): 600 mm tiles, grout, mottling."""
    w, h = int(room.width / TEXEL), int(room.depth / TEXEL)
    base = np.array([150.0, 160.0, 168.0], np.float32)
    tile = int(600 / TEXEL)
    ty, tx = np.mgrid[0:h, 0:w]
    gains = rng.uniform(0.9, 1.08, (h // tile + 1, w // tile + 1)).astype(np.float32)
    tile_gain = gains[ty // tile, tx // tile]
    mottle = 1.0 + 0.06 * _smooth_noise(rng, (h, w), 40) + 0.03 * _smooth_noise(rng, (h, w), 6)
    img = base[None, None] * (tile_gain * mottle)[..., None]
    grout = ((ty % tile) < 2) | ((tx % tile) < 2)
    img[grout] = (95.0, 100.0, 105.0)
    return img.astype(np.float32)


def wall_texture(rng: np.random.Generator, length: float, room: Room, colour) -> np.ndarray:
    """A painted wall (BGR float32 0-255, ``TEXEL`` mm per pixel; rows from the ceiling down):
    plaster mottling, a skirting board, a door or a notice board, a cable trunking line."""
    w, h = int(length / TEXEL), int(room.height / TEXEL)
    img = np.empty((h, w, 3), np.float32)
    img[:] = colour
    img *= (1.0 + 0.05 * _smooth_noise(rng, (h, w), 60) + 0.02 * _smooth_noise(rng, (h, w), 5))[..., None]
    z = lambda mm: int(h - mm / TEXEL)                  # row of height mm
    x = lambda mm: int(mm / TEXEL)
    img[z(110):, :] = (70.0, 75.0, 80.0)                # skirting board
    img[z(1180):z(1150), :] *= 0.8                      # trunking
    for _ in range(int(rng.integers(1, 3))):
        x0 = float(rng.uniform(500, length - 1800))
        if rng.random() < 0.5:                          # a door
            cv2.rectangle(img, (x(x0), z(2100)), (x(x0 + 950), z(0)), (105.0, 125.0, 140.0), -1)
            cv2.rectangle(img, (x(x0), z(2100)), (x(x0 + 950), z(0)), (80.0, 90.0, 95.0), 6)
            cv2.circle(img, (x(x0 + 850), z(1050)), 8, (60.0, 60.0, 60.0), -1)
        else:                                           # a notice board with sheets
            cv2.rectangle(img, (x(x0), z(1900)), (x(x0 + 1400), z(1100)), (120.0, 140.0, 150.0), -1)
            for _ in range(6):
                px, py = float(rng.uniform(x0 + 50, x0 + 1150)), float(rng.uniform(1200, 1600))
                cv2.rectangle(img, (x(px), z(py + 290)), (x(px + 210), z(py)), (205.0, 210.0, 215.0), -1)
    return img


def _box_hit(rays: RayMap, room: Room):
    """Per pixel: the hit surface (0 floor, 1-4 walls S E N W, 5 ceiling), the hit point (H, W, 3)."""
    o, d = rays.origin, rays.dirs
    hx, hy = room.width / 2, room.depth / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        ts = np.stack([
            np.where(d[..., 2] < 0, (0.0 - o[2]) / d[..., 2], np.inf),
            np.where(d[..., 1] < 0, (-hy - o[1]) / d[..., 1], np.inf),
            np.where(d[..., 0] > 0, (hx - o[0]) / d[..., 0], np.inf),
            np.where(d[..., 1] > 0, (hy - o[1]) / d[..., 1], np.inf),
            np.where(d[..., 0] < 0, (-hx - o[0]) / d[..., 0], np.inf),
            np.where(d[..., 2] > 0, (room.height - o[2]) / d[..., 2], np.inf),
        ])
    surf = np.argmin(ts, axis=0)
    t = np.take_along_axis(ts, surf[None], 0)[0]
    return surf, o + t[..., None] * d


def _normals() -> np.ndarray:
    return np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0], [0, -1, 0], [1, 0, 0], [0, 0, -1]], float)


def light_falloff(points: np.ndarray, room: Room) -> np.ndarray:
    """Smooth spatial light distribution (ceiling lights over the centre), ``(...,)`` ~0.75-1.05."""
    r2 = (points[..., 0] ** 2 + points[..., 1] ** 2) / (0.6 * max(room.width, room.depth)) ** 2
    return 0.72 + 0.33 / (1.0 + r2)


@dataclass
class RoomTextures:
    floor: np.ndarray
    walls: list            # S, E, N, W (each read left to right as seen from inside)
    ceiling: np.ndarray

    @classmethod
    def make(cls, rng: np.random.Generator, room: Room) -> "RoomTextures":
        colours = [(185.0, 190.0, 192.0), (175.0, 185.0, 190.0), (190.0, 188.0, 180.0), (178.0, 183.0, 188.0)]
        walls = [wall_texture(rng, room.width if k % 2 == 0 else room.depth, room, colours[k]) for k in range(4)]
        ceiling = np.full((8, 8, 3), 215.0, np.float32)
        return cls(floor_texture(rng, room), walls, ceiling)


def render_background(rays: RayMap, room: Room, tex: RoomTextures) -> tuple[np.ndarray, np.ndarray]:
    """The empty lab seen by one camera: lit BGR ``(H, W, 3)`` float32 0-255 and the
    floor mask ``(H, W)`` bool (where shadows may fall)."""
    surf, p = _box_hit(rays, room)
    h, w = surf.shape
    out = np.zeros((h, w, 3), np.float32)
    hx, hy = room.width / 2, room.depth / 2
    # texture coordinates (texels) per surface
    coords = [
        ((p[..., 0] + hx) / TEXEL, (hy - p[..., 1]) / TEXEL),                     # floor
        ((p[..., 0] + hx) / TEXEL, (room.height - p[..., 2]) / TEXEL),            # south
        ((p[..., 1] + hy) / TEXEL, (room.height - p[..., 2]) / TEXEL),            # east
        ((hx - p[..., 0]) / TEXEL, (room.height - p[..., 2]) / TEXEL),            # north
        ((hy - p[..., 1]) / TEXEL, (room.height - p[..., 2]) / TEXEL),            # west
        (np.zeros((h, w)), np.zeros((h, w))),                                     # ceiling
    ]
    images = [tex.floor, *tex.walls, tex.ceiling]
    normals = _normals()
    for k in range(6):
        sel = surf == k
        if not np.any(sel):
            continue
        mx, my = (c.astype(np.float32) for c in coords[k])
        sampled = cv2.remap(images[k], mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        lit = AMBIENT + DIFFUSE * max(0.0, float(normals[k] @ LIGHT_DIR))
        out[sel] = sampled[sel] * lit
    out *= light_falloff(p, room)[..., None].astype(np.float32)
    return out, surf == 0


def shade_subject(hits: Hits, colours: np.ndarray, points_falloff: np.ndarray) -> np.ndarray:
    """Lambertian + ambient shading of the subject's pixels: ``(H, W, 3)`` float32 (0 off-body)."""
    lab = np.maximum(hits.label, 0)
    albedo = colours[lab].astype(np.float32)
    lam = np.clip(hits.normal @ LIGHT_DIR, 0.0, None)
    # a little sky light from above helps the undersides
    sky = 0.12 * np.clip(hits.normal[..., 2], 0.0, None)
    lit = (AMBIENT + sky + DIFFUSE * lam) * points_falloff
    out = albedo * lit[..., None].astype(np.float32)
    out[~hits.mask] = 0.0
    return out


@dataclass(frozen=True)
class Sensor:
    """Image formation after the scene: lens blur, exposure gain, noise, quantisation."""

    noise: NoiseConfig
    scale: float           # image scale against the full-size rig (blur scales with it)

    def gain(self, frame: int, frames: int, camera: int, rng: np.random.Generator) -> float:
        """Global gain of one frame: a slow drift over the take plus flicker."""
        phase = 1.3 * camera
        period = max(frames, 25) / 25.0 * 1.5              # about one and a half cycles per take
        drift = self.noise.gain_drift * math.sin(2 * math.pi * frame / (25.0 * period) + phase)
        return 1.0 + drift + self.noise.flicker * float(rng.uniform(-1, 1))

    def expose(self, radiance: np.ndarray, gain: float, rng: np.random.Generator, sigma_factor: float = 1.0) -> np.ndarray:
        """BGR float32 0-255 ``(H, W, 3)`` -> uint8 image."""
        img = radiance
        s = self.noise.blur_sigma * self.scale
        if s > 0.05:
            img = cv2.GaussianBlur(img, (0, 0), s)
        img = img * np.float32(gain)
        if self.noise.sensor_sigma > 0 or self.noise.shot > 0:
            std = np.sqrt(self.noise.sensor_sigma ** 2 + self.noise.shot * np.clip(img, 0, None)) * sigma_factor
            img = img + std * rng.standard_normal(img.shape, dtype=np.float32)
        return np.clip(np.rint(img), 0, 255).astype(np.uint8)
