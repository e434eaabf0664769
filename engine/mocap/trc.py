"""TRC marker file reader (OpenSim / Motion Analysis), mapped to swarmcap joints.

A TRC file is tab separated: line 1 ``PathFileType ...``; line 2 the header keys
(``DataRate CameraRate NumFrames NumMarkers Units ...``) and line 3 their values;
line 4 ``Frame# Time`` and the marker names (each over three columns); line 5 the
``X1 Y1 Z1 ...`` labels; then one row per frame: frame number, time, and X Y Z per
marker. An empty cell is a missing value (NaN). Units are ``mm``, ``cm`` or ``m``.

Markers become joints through a marker map (TOML, see
``swarmcap/data/marker_maps/opensim_rajagopal.toml`` for the format). The Y-up
recording is rotated to the Z-up world before the map is applied, so map offsets
and regressions work in the world frame; then it is put on the floor (see
``swarmcap.mocap.motion``).
"""
from __future__ import annotations

import logging
import re
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ..world.pose import JOINT_INDEX, JOINT_NAMES
from .motion import Motion, put_on_floor, y_up_to_z_up

log = logging.getLogger(__name__)

_UNITS_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0}


@dataclass(frozen=True)
class Markers:
    """Raw TRC content: ``positions (T, M, 3)`` in mm (file frame), names, fps, source."""

    positions: np.ndarray
    names: tuple[str, ...]
    fps: float
    source: str

    def get(self, name: str) -> np.ndarray:
        return self.positions[:, self.names.index(name)]


def _split(line: str) -> list[str]:
    return line.rstrip("\r\n").split("\t")


def read_trc(path) -> Markers:
    """Parse a TRC file; ``ValueError`` naming the file and line on bad input."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8", errors="replace")
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc}") from None
    lines = re.split(r"\r\n|\r|\n", text)
    if len(lines) < 5:
        raise ValueError(f"{path}: too short for a TRC file ({len(lines)} lines)")
    if not lines[0].startswith("PathFileType"):
        raise ValueError(f"{path}:1: expected 'PathFileType', got {lines[0][:40]!r}")
    keys = [k.strip() for k in _split(lines[1]) if k.strip()]
    vals = [v.strip() for v in _split(lines[2]) if v.strip()]
    if len(keys) != len(vals) or not keys:
        raise ValueError(f"{path}:3: {len(vals)} header values for {len(keys)} header keys")
    header = dict(zip(keys, vals))
    for key in ("DataRate", "NumMarkers", "Units"):
        if key not in header:
            raise ValueError(f"{path}:2: header lacks {key!r}")
    try:
        fps = float(header["DataRate"])
        n_markers = int(header["NumMarkers"])
        n_frames = int(header["NumFrames"]) if "NumFrames" in header else None
    except ValueError:
        raise ValueError(f"{path}:3: non-numeric DataRate/NumMarkers/NumFrames in the header") from None
    if not (np.isfinite(fps) and fps > 0) or n_markers <= 0:
        raise ValueError(f"{path}:3: DataRate must be positive and NumMarkers at least 1")
    unit = header["Units"].lower()
    if unit not in _UNITS_MM:
        raise ValueError(f"{path}:3: unknown Units {header['Units']!r}; expected mm, cm or m")
    cols = _split(lines[3])
    if len(cols) < 2 or cols[0].strip() != "Frame#":
        raise ValueError(f"{path}:4: expected 'Frame#' and 'Time' columns, got {lines[3][:40]!r}")
    names = tuple(c.strip() for c in cols[2:] if c.strip())
    if len(names) != n_markers:
        raise ValueError(f"{path}:4: {len(names)} marker names but NumMarkers is {n_markers}")
    if len(set(names)) != len(names):
        raise ValueError(f"{path}:4: duplicate marker names")
    rows = _data_rows(path, lines, n_markers)
    if n_frames is not None and n_frames != len(rows):
        log.warning("%s: header says %d frames, file has %d", path, n_frames, len(rows))
    pos = np.array(rows).reshape(len(rows), n_markers, 3) * _UNITS_MM[unit]
    return Markers(positions=pos, names=names, fps=fps, source=str(path))


def _data_rows(path: Path, lines: list[str], n_markers: int) -> list[np.ndarray]:
    """The marker coordinates of each data row (from line 6; blank cells NaN), in the
    file's units; ``ValueError`` naming the line on a bad row, or with no rows."""
    width = 2 + 3 * n_markers
    rows = []
    for no, line in enumerate(lines[5:], start=6):
        if not line.strip():
            continue
        cells = _split(line)
        if len(cells) > width and all(not c.strip() for c in cells[width:]):
            cells = cells[:width]
        if len(cells) != width:
            raise ValueError(f"{path}:{no}: {len(cells)} columns, expected {width} (frame, time, 3 x {n_markers})")
        row = np.empty(3 * n_markers)
        for k, c in enumerate(cells[2:]):
            c = c.strip()
            if not c:
                row[k] = np.nan
                continue
            try:
                row[k] = float(c)
            except ValueError:
                raise ValueError(f"{path}:{no}: non-numeric value {c!r} in column {k + 3}") from None
        try:
            float(cells[1])
        except ValueError:
            raise ValueError(f"{path}:{no}: non-numeric time {cells[1]!r}") from None
        rows.append(row)
    if not rows:
        raise ValueError(f"{path}: no data rows")
    return rows


# ---------------------------------------------------------------- marker maps

def _maps_dir():
    return resources.files("swarmcap").joinpath("data/marker_maps")


def load_marker_map(spec) -> tuple[dict, str]:
    """A marker map (parsed TOML, its source) from a path or a bundled map name."""
    p = Path(str(spec))
    if not p.suffix and not p.exists():
        text = _maps_dir().joinpath(f"{spec}.toml")
        if not text.is_file():
            raise ValueError(f"no marker map named {spec!r}")
        source, content = f"marker map {spec}", text.read_text()
    else:
        source = str(p)
        try:
            content = p.read_text()
        except OSError as exc:
            raise ValueError(f"{p}: cannot read marker map: {exc}") from None
    try:
        data = tomllib.loads(content)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{source}: {exc}") from None
    _validate_map(data, source)
    return data, source


def _validate_map(data: dict, source: str) -> None:
    joints = data.get("joints")
    if not isinstance(joints, dict) or not joints:
        raise ValueError(f"{source}: no [joints.*] tables")
    for name, spec in joints.items():
        if name not in JOINT_INDEX:
            raise ValueError(f"{source}: unknown joint {name!r}; known: {', '.join(JOINT_NAMES)}")
        kinds = [k for k in ("markers", "regression", "joints") if k in spec]
        if len(kinds) != 1:
            raise ValueError(f"{source}: joints.{name} needs exactly one of markers, regression, joints")
        if "markers" in spec:
            w = spec.get("weights", [1.0 / len(spec["markers"])] * len(spec["markers"]))
            if len(w) != len(spec["markers"]) or not spec["markers"]:
                raise ValueError(f"{source}: joints.{name}: markers and weights differ in length")
            if abs(sum(w) - 1.0) > 1e-6:
                raise ValueError(f"{source}: joints.{name}: weights must sum to 1, got {sum(w)}")
        if "regression" in spec:
            if spec["regression"] not in ("harrington", "bell") or spec.get("side") not in ("l", "r"):
                raise ValueError(f"{source}: joints.{name}: regression must be harrington/bell with side l/r")
        if "joints" in spec:
            bad = [j for j in spec["joints"] if j not in joints or "joints" in joints[j]]
            if bad or not spec["joints"]:
                raise ValueError(f"{source}: joints.{name}: joints must name marker-based joints of this map")
        if ("offset_mm" in spec or "regression" in spec) and "pelvis_frame" not in data:
            raise ValueError(f"{source}: joints.{name} needs a [pelvis_frame]")
        if "offset_mm" in spec and len(spec["offset_mm"]) != 3:
            raise ValueError(f"{source}: joints.{name}: offset_mm must be [right, forward, up]")


def required_markers(data: dict) -> set[str]:
    need = set()
    if "pelvis_frame" in data:
        need |= set(data["pelvis_frame"].values())
    for spec in data["joints"].values():
        need |= set(spec.get("markers", []))
    return need


def _pelvis_frame(get, pf: dict):
    """Origin ``(T, 3)``, axes right/forward/up ``(T, 3)`` each, PW and PD ``(T,)``."""
    ar, al, pr, pl = (get(pf[k]) for k in ("asis_r", "asis_l", "psis_r", "psis_l"))
    origin = 0.5 * (ar + al)
    back = 0.5 * (pr + pl)
    pw = np.linalg.norm(ar - al, axis=1)
    x = (ar - al) / pw[:, None]
    fwd = origin - back
    y = fwd - np.sum(fwd * x, axis=1, keepdims=True) * x
    pd = np.linalg.norm(y, axis=1)
    y = y / pd[:, None]
    z = np.cross(x, y)
    return origin, (x, y, z), pw, pd


def apply_marker_map(markers: Markers, data: dict, source: str, positions: np.ndarray) -> np.ndarray:
    """Joints ``(T, 15, 3)`` from marker ``positions (T, M, 3)`` (world frame) by the map."""
    need = required_markers(data)
    missing = sorted(need - set(markers.names))
    if missing:
        raise ValueError(f"{markers.source}: markers {', '.join(missing)} required by {source} are not in the file")
    T = positions.shape[0]

    def get(name: str) -> np.ndarray:
        return positions[:, markers.names.index(name)]

    frame = _pelvis_frame(get, data["pelvis_frame"]) if "pelvis_frame" in data else None
    joints = np.full((T, len(JOINT_NAMES), 3), np.nan)
    specs = data["joints"]
    with np.errstate(invalid="ignore", divide="ignore"):
        for name, spec in specs.items():
            if "markers" in spec:
                w = spec.get("weights", [1.0 / len(spec["markers"])] * len(spec["markers"]))
                p = sum(wi * get(m) for wi, m in zip(w, spec["markers"]))
                if "offset_mm" in spec:
                    _, axes, _, _ = frame
                    p = p + sum(o * a for o, a in zip(spec["offset_mm"], axes))
            elif "regression" in spec:
                origin, (x, y, z), pw, pd = frame
                sign = 1.0 if spec["side"] == "r" else -1.0
                if spec["regression"] == "harrington":
                    lat, fwd, up = 0.33 * pw + 7.3, -0.24 * pd - 9.9, -0.30 * pw - 10.9
                else:
                    lat, fwd, up = 0.36 * pw, -0.19 * pw, -0.30 * pw
                p = origin + (sign * lat)[:, None] * x + fwd[:, None] * y + up[:, None] * z
            else:
                continue
            joints[:, JOINT_INDEX[name]] = p
        for name, spec in specs.items():
            if "joints" in spec:
                joints[:, JOINT_INDEX[name]] = np.mean([joints[:, JOINT_INDEX[j]] for j in spec["joints"]], axis=0)
    return joints


def guess_marker_map(names) -> str:
    """Name of the bundled marker map whose markers the file has; ``ValueError`` if none."""
    have = set(names)
    for f in sorted(_maps_dir().iterdir(), key=lambda f: f.name):
        if f.name.endswith(".toml"):
            data, _ = load_marker_map(f.name[:-5])
            if required_markers(data) <= have:
                return f.name[:-5]
    raise ValueError("no bundled marker map fits these markers; pass markers=<map.toml>")


def load_trc(path, markers=None, up: str = "y") -> Motion:
    """Read a TRC file as a ``Motion`` (mm, Z up, on the floor).

    ``markers``: marker map (TOML path or bundled name); guessed from the marker names
    when None. ``up``: the file's vertical axis, "y" (OpenSim) or "z".
    """
    raw = read_trc(path)
    if markers is None:
        try:
            markers = guess_marker_map(raw.names)
        except ValueError as exc:
            raise ValueError(f"{raw.source}: {exc}") from None
    data, source = load_marker_map(markers)
    if up == "y":
        pos = y_up_to_z_up(raw.positions)
    elif up == "z":
        pos = raw.positions
    else:
        raise ValueError(f"up must be 'y' or 'z', got {up!r}")
    joints = apply_marker_map(raw, data, source, pos)
    joints = put_on_floor(joints, raw.source)
    return Motion(joints=joints, fps=raw.fps, source=raw.source)
