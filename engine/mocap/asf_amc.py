"""Acclaim ASF (skeleton) and AMC (motion) reader, as used by the CMU mocap database.

ASF gives every bone a rest ``direction`` (unit vector, global frame), a ``length``,
an ``axis`` (Euler angles with their order, e.g. ``0 0 20 XYZ``: the bone's local
frame C relative to the global frame) and its ``dof`` list (e.g. ``rx ry rz``). AMC
gives, per frame, one line per bone with a value for each dof in that order (the root
uses the ASF ``:root order``, e.g. ``TX TY TZ RX RY RZ``).

Forward kinematics (Acclaim convention): for a bone b with parent p,
``W_b = W_p * C_b * M_b * C_b^-1`` where ``M_b`` composes the AMC rotations in dof
order (the first listed is applied first; scipy extrinsic Euler with that sequence),
and C_b composes the ``axis`` angles in their stated order the same way. The bone runs
from the end of its parent (the root position for the root's children) to
``start + W_b (direction * length)``.

Units: lengths are in ASF units; ``:units length L`` means one unit is ``1/L`` inch
(``L = 0.45``: 56.44 mm). Angles are degrees or radians per ``:units angle`` (ASF)
and ``:DEGREES``/``:RADIANS`` (AMC). The Y-up result is rotated to swarmcap's Z-up world
and put on the floor (see ``swarmcap.mocap.motion``).

Mapping of CMU bones to swarmcap joints (checked against the CMU ``02.asf``):

=========== ==============================================================
hip_l/_r    end of ``lhipjoint`` / ``rhipjoint`` (hip joint centres)
pelvis      midpoint of the two hip joint centres. The CMU root sits about
            100 mm above it (the ``hipjoint`` bones run down from the root), while
            swarmcap's pelvis joint is the mid-hip point of the body model, so the
            mid-hip point is used to keep the recording consistent with the model.
knee        end of ``femur``;   ankle: end of ``tibia``
neck        end of ``lowerneck`` (= start of ``upperneck``). The clavicles start at
            the end of ``thorax`` and rise about 50 mm to the shoulders; the end of
            ``lowerneck`` is about 90 mm above the thorax end, so the shoulders sit
            below the neck as in the body model.
head_top    end of ``head``
shoulder    end of ``clavicle``;   elbow: end of ``humerus``;   wrist: end of ``radius``
=========== ==============================================================
"""
from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..world.pose import JOINT_INDEX, JOINT_NAMES
from .motion import Motion, put_on_floor, y_up_to_z_up

log = logging.getLogger(__name__)

MM_PER_INCH = 25.4

#: swarmcap joint -> the ASF bone whose end point it is (pelvis is derived, see above).
CMU_JOINT_BONES: dict[str, str] = {
    "hip_l": "lhipjoint", "hip_r": "rhipjoint",
    "knee_l": "lfemur", "knee_r": "rfemur",
    "ankle_l": "ltibia", "ankle_r": "rtibia",
    "neck": "lowerneck", "head_top": "head",
    "shoulder_l": "lclavicle", "shoulder_r": "rclavicle",
    "elbow_l": "lhumerus", "elbow_r": "rhumerus",
    "wrist_l": "lradius", "wrist_r": "rradius",
}

_ROT_DOFS = ("rx", "ry", "rz")
_ALL_DOFS = ("rx", "ry", "rz", "tx", "ty", "tz", "l")


@dataclass
class Bone:
    """One ASF bone: rest direction (unit, global), length (ASF units), axis, dofs."""

    name: str
    direction: np.ndarray = field(default_factory=lambda: np.zeros(3))
    length: float = 0.0
    axis: np.ndarray = field(default_factory=lambda: np.zeros(3))
    axis_order: str = "XYZ"
    dofs: tuple[str, ...] = ()
    line: int = 0


@dataclass
class Skeleton:
    """A parsed ASF file.

    ``mm_per_unit``: millimetres per ASF length unit; ``angle_unit``: "deg" or "rad";
    ``root_order``: AMC value order of the root (e.g. ("tx", "ty", "tz", "rx", "ry", "rz"));
    ``children``: parent name -> child names; ``bones``: name -> ``Bone`` (root excluded).
    """

    source: str
    mm_per_unit: float
    angle_unit: str
    root_order: tuple[str, ...]
    root_axis_order: str
    root_position: np.ndarray
    root_orientation: np.ndarray
    bones: dict[str, Bone]
    children: dict[str, list[str]]

    def order(self) -> list[str]:
        """Bone names parents-first (breadth first from the root)."""
        out, queue = [], list(self.children.get("root", []))
        while queue:
            b = queue.pop(0)
            out.append(b)
            queue.extend(self.children.get(b, []))
        return out

    def dofs(self, bone: str) -> tuple[str, ...]:
        return self.root_order if bone == "root" else self.bones[bone].dofs

    def length_mm(self, bone: str) -> float:
        return self.bones[bone].length * self.mm_per_unit


def _lines(path: Path) -> list[tuple[int, str]]:
    """(line number, text without comment and surrounding blanks) for non-empty lines."""
    try:
        text = path.read_bytes().decode("utf-8", errors="replace")
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc}") from None
    out = []
    for no, raw in enumerate(re.split(r"\r\n|\r|\n", text), start=1):
        s = raw.split("#", 1)[0].strip()
        if s:
            out.append((no, s))
    return out


def _floats(tokens: list[str], n: int, where: str) -> np.ndarray:
    if len(tokens) != n:
        raise ValueError(f"{where}: expected {n} numbers, got {len(tokens)}: {' '.join(tokens)!r}")
    try:
        return np.array([float(t) for t in tokens], dtype=np.float64)
    except ValueError:
        raise ValueError(f"{where}: non-numeric value in {' '.join(tokens)!r}") from None


def _order(token: str, where: str) -> str:
    t = token.upper()
    if len(t) != 3 or sorted(t) != ["X", "Y", "Z"]:
        raise ValueError(f"{where}: bad rotation order {token!r}; expected a permutation of XYZ")
    return t


_ASF_SECTIONS = ("version", "name", "units", "documentation", "root", "bonedata", "hierarchy", "skin")
_ROOT_ORDER = ("tx", "ty", "tz", "rx", "ry", "rz")


class _AsfReader:
    """One ASF file being read, line by line: a method per section, errors naming file and line."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.units = {"length": 1.0, "angle": "deg", "mass": 1.0}
        self.root = {"order": _ROOT_ORDER, "axis": "XYZ", "position": np.zeros(3), "orientation": np.zeros(3)}
        self.bones: dict[str, Bone] = {}
        self.children: dict[str, list[str]] = {}
        self.section: str | None = None
        self.bone: Bone | None = None
        self.in_limits = False
        self.hierarchy_open = False
        self.seen_hierarchy = False

    def line(self, no: int, s: str) -> None:
        where = f"{self.path}:{no}"
        tok = s.split()
        if s.startswith(":"):
            self._section(tok, where)
            return
        if self.section is None:
            raise ValueError(f"{where}: expected an ASF section keyword (':version', ':units', ...), got {s!r}")
        read = {"units": self._units, "root": self._root, "bonedata": self._bonedata,
                "hierarchy": self._hierarchy}.get(self.section)
        if read is not None:                 # documentation, version, name, skin: skipped
            read(no, s, tok, where)

    def _section(self, tok: list[str], where: str) -> None:
        key = tok[0][1:].lower()
        if self.bone is not None:
            raise ValueError(f"{where}: section {tok[0]} inside bone {self.bone.name!r} (missing 'end')")
        self.section = key
        if key not in _ASF_SECTIONS:
            raise ValueError(f"{where}: unknown ASF section {tok[0]!r}")
        if key == "hierarchy":
            self.seen_hierarchy = True

    def _units(self, no: int, s: str, tok: list[str], where: str) -> None:
        if len(tok) != 2:
            raise ValueError(f"{where}: expected 'key value' in :units, got {s!r}")
        if tok[0] == "angle":
            if tok[1].lower() not in ("deg", "rad"):
                raise ValueError(f"{where}: angle unit must be deg or rad, got {tok[1]!r}")
            self.units["angle"] = tok[1].lower()
            return
        try:
            self.units[tok[0]] = float(tok[1])
        except ValueError:
            raise ValueError(f"{where}: non-numeric unit {s!r}") from None

    def _root(self, no: int, s: str, tok: list[str], where: str) -> None:
        key = tok[0].lower()
        if key == "order":
            order = tuple(t.lower() for t in tok[1:])
            bad = [t for t in order if t not in _ROOT_ORDER]
            if bad or len(set(order)) != len(order):
                raise ValueError(f"{where}: bad root order {s!r}")
            self.root["order"] = order
        elif key == "axis":
            if len(tok) != 2:
                raise ValueError(f"{where}: expected 'axis XYZ', got {s!r}")
            self.root["axis"] = _order(tok[1], where)
        elif key in ("position", "orientation"):
            self.root[key] = _floats(tok[1:], 3, where)
        else:
            raise ValueError(f"{where}: unknown root field {tok[0]!r}")

    def _bonedata(self, no: int, s: str, tok: list[str], where: str) -> None:
        key = tok[0].lower()
        if self.bone is None:
            if key != "begin":
                raise ValueError(f"{where}: expected 'begin' of a bone, got {s!r}")
            self.bone = Bone(name="", line=no)
            self.in_limits = False
            return
        if key == "end":
            self._end_bone()
            return
        if key == "limits" or (self.in_limits and s.startswith("(")):
            self.in_limits = True
            return
        self.in_limits = False
        self._bone_field(self.bone, key, s, tok, where)

    def _end_bone(self) -> None:
        bone, path = self.bone, self.path
        if not bone.name:
            raise ValueError(f"{path}:{bone.line}: bone without a name")
        if bone.name in self.bones or bone.name == "root":
            raise ValueError(f"{path}:{bone.line}: duplicate bone {bone.name!r}")
        n = np.linalg.norm(bone.direction)
        if not n > 0:
            raise ValueError(f"{path}:{bone.line}: bone {bone.name!r} has a zero direction")
        bone.direction = bone.direction / n
        self.bones[bone.name] = bone
        self.bone = None

    @staticmethod
    def _bone_field(bone: Bone, key: str, s: str, tok: list[str], where: str) -> None:
        if key in ("id", "bodymass", "cofmass"):
            return
        if key == "name":
            if len(tok) != 2:
                raise ValueError(f"{where}: expected 'name NAME', got {s!r}")
            bone.name = tok[1]
        elif key == "direction":
            bone.direction = _floats(tok[1:], 3, where)
        elif key == "length":
            bone.length = float(_floats(tok[1:], 1, where)[0])
            if bone.length < 0:
                raise ValueError(f"{where}: negative bone length")
        elif key == "axis":
            if len(tok) != 5:
                raise ValueError(f"{where}: expected 'axis a b c ORDER', got {s!r}")
            bone.axis = _floats(tok[1:4], 3, where)
            bone.axis_order = _order(tok[4], where)
        elif key == "dof":
            dofs = tuple(t.lower() for t in tok[1:])
            bad = [d for d in dofs if d not in _ALL_DOFS]
            if bad:
                raise ValueError(f"{where}: unknown dof {bad[0]!r}")
            if any(d not in _ROT_DOFS for d in dofs):
                raise ValueError(f"{where}: translation/length dofs are not supported ({s!r})")
            bone.dofs = dofs
        else:
            raise ValueError(f"{where}: unknown bone field {tok[0]!r}")

    def _hierarchy(self, no: int, s: str, tok: list[str], where: str) -> None:
        key = tok[0].lower()
        if key in ("begin", "end"):
            self.hierarchy_open = key == "begin"
            return
        if not self.hierarchy_open:
            raise ValueError(f"{where}: hierarchy line outside begin/end: {s!r}")
        parent = tok[0]
        if parent != "root" and parent not in self.bones:
            raise ValueError(f"{where}: hierarchy names unknown bone {parent!r}")
        for child in tok[1:]:
            if child not in self.bones:
                raise ValueError(f"{where}: hierarchy names unknown bone {child!r}")
            self.children.setdefault(parent, []).append(child)

    def skeleton(self) -> Skeleton:
        """The skeleton read, once every line is in."""
        path = self.path
        if self.bone is not None:
            raise ValueError(f"{path}:{self.bone.line}: bone {self.bone.name or '?'} has no 'end'")
        if not self.seen_hierarchy or not self.children:
            raise ValueError(f"{path}: no :hierarchy section")
        if not self.bones:
            raise ValueError(f"{path}: no :bonedata bones")
        length_unit = float(self.units["length"])
        if not length_unit > 0:
            raise ValueError(f"{path}: :units length must be positive, got {length_unit}")
        return Skeleton(
            source=str(path),
            mm_per_unit=MM_PER_INCH / length_unit,
            angle_unit=str(self.units["angle"]),
            root_order=tuple(self.root["order"]),
            root_axis_order=str(self.root["axis"]),
            root_position=np.asarray(self.root["position"]),
            root_orientation=np.asarray(self.root["orientation"]),
            bones=self.bones,
            children=self.children,
        )


def parse_asf(path) -> Skeleton:
    """Parse an ASF skeleton file; ``ValueError`` naming the file and line on bad input."""
    path = Path(path)
    reader = _AsfReader(path)
    for no, s in _lines(path):
        reader.line(no, s)
    return reader.skeleton()


def parse_amc(path, skeleton: Skeleton) -> tuple[dict[str, np.ndarray], bool]:
    """Parse an AMC file against ``skeleton``.

    Returns (bone name -> values ``(T, n_dofs)`` in file order, degrees flag). Every
    frame must give every bone that has dofs (and the root); errors name file and line.
    """
    path = Path(path)
    lines = _lines(path)
    degrees = skeleton.angle_unit == "deg"
    expect = {"root": len(skeleton.root_order)}
    expect.update({name: len(b.dofs) for name, b in skeleton.bones.items()})
    needed = {name for name, n in expect.items() if n > 0}
    frames: list[dict[str, list[float]]] = []
    frame_line: list[int] = []
    current: dict[str, list[float]] | None = None
    frame_number = -1
    for no, s in lines:
        where = f"{path}:{no}"
        if s.startswith(":"):
            if frames:
                raise ValueError(f"{where}: header keyword {s!r} after the first frame")
            key = s.upper()
            if key == ":DEGREES":
                degrees = True
            elif key == ":RADIANS":
                degrees = False
            continue
        tok = s.split()
        if len(tok) == 1 and tok[0].isdigit():
            if current is not None:
                _check_frame(current, needed, path, frame_line[-1])
            n = int(tok[0])
            if frames and n != frame_number + 1:
                log.warning("%s: frame %d follows frame %d", where, n, frame_number)
            frame_number = n
            current = {}
            frames.append(current)
            frame_line.append(no)
            continue
        if current is None:
            raise ValueError(f"{where}: expected a frame number, got {s!r}")
        name = tok[0]
        if name not in expect:
            raise ValueError(f"{where}: unknown bone {name!r} (not in {skeleton.source})")
        if name in current:
            raise ValueError(f"{where}: bone {name!r} given twice in one frame")
        current[name] = list(_floats(tok[1:], expect[name], f"{where} ({name})"))
    if current is None:
        raise ValueError(f"{path}: no frames")
    _check_frame(current, needed, path, frame_line[-1])
    out = {name: np.array([f[name] for f in frames], dtype=np.float64).reshape(len(frames), expect[name])
           for name in needed}
    return out, degrees


def _check_frame(frame: dict, needed: set[str], path: Path, line: int) -> None:
    missing = sorted(needed - frame.keys())
    if missing:
        raise ValueError(f"{path}:{line}: frame lacks bone(s) {', '.join(missing)}")


def _euler(seq: str, angles: np.ndarray, degrees: bool) -> Rotation:
    """Extrinsic rotations ``(T,)``, ``angles (T, len(seq))``: the first axis applied first."""
    if len(seq) == 0:
        return Rotation.identity(angles.shape[0])
    return Rotation.from_euler(seq.lower(), angles, degrees=degrees)


def forward_kinematics_asf(skeleton: Skeleton, values: dict[str, np.ndarray], degrees: bool):
    """Bone end points (name -> ``(T, 3)``, ASF units, ASF frame) and root positions ``(T, 3)``."""
    asf_deg = skeleton.angle_unit == "deg"
    root_vals = values["root"]
    T = root_vals.shape[0]
    order = skeleton.root_order
    pos = np.tile(skeleton.root_position, (T, 1))
    for k, axis in enumerate("xyz"):
        if f"t{axis}" in order:
            pos[:, k] = root_vals[:, order.index(f"t{axis}")]
    rot_idx = [i for i, d in enumerate(order) if d.startswith("r")]
    seq = "".join(order[i][1] for i in rot_idx)
    C = Rotation.from_euler(skeleton.root_axis_order.lower(), skeleton.root_orientation, degrees=asf_deg)
    M = _euler(seq, root_vals[:, rot_idx], degrees)
    W = {"root": C * M * C.inv()}
    ends = {"root": pos}
    for name in skeleton.order():
        bone = skeleton.bones[name]
        parent = next(p for p, cs in skeleton.children.items() if name in cs)
        Cb = Rotation.from_euler(bone.axis_order.lower(), bone.axis, degrees=asf_deg)
        if bone.dofs:
            Mb = _euler("".join(d[1] for d in bone.dofs), values[name], degrees)
            W[name] = W[parent] * (Cb * Mb * Cb.inv())
        else:
            W[name] = W[parent]
        ends[name] = ends[parent] + W[name].apply(bone.direction * bone.length)
    return ends, pos


def find_skeleton(amc: Path) -> Path:
    """The ASF beside an AMC: CMU naming (``35_01.amc`` -> ``35.asf``), else the only ``.asf``."""
    stem = amc.stem.split("_")[0]
    for cand in (amc.with_name(stem + ".asf"), amc.with_name(stem + ".ASF"), amc.with_suffix(".asf")):
        if cand.is_file():
            return cand
    found = sorted(amc.parent.glob("*.asf")) + sorted(amc.parent.glob("*.ASF"))
    if len(found) == 1:
        return found[0]
    raise ValueError(f"{amc}: no skeleton found ({stem}.asf beside it); pass skeleton=")


#: Frames per second of CMU AMC files (the format does not store it).
CMU_FPS = 120.0


def load_amc(path, skeleton=None, fps: float = CMU_FPS) -> Motion:
    """Read an AMC (with its ASF) as a ``Motion`` (mm, Z up, on the floor); see module doc.

    ``skeleton``: an ASF path or a parsed ``Skeleton``; found beside the AMC when None.
    ``fps``: AMC files do not store their rate; CMU recordings are 120 fps.
    """
    path = Path(path)
    if skeleton is None:
        skeleton = find_skeleton(path)
    skel = skeleton if isinstance(skeleton, Skeleton) else parse_asf(skeleton)
    missing = [b for b in CMU_JOINT_BONES.values() if b not in skel.bones]
    values, degrees = parse_amc(path, skel)
    ends, _ = forward_kinematics_asf(skel, values, degrees)
    T = values["root"].shape[0]
    joints = np.full((T, len(JOINT_NAMES), 3), np.nan)
    for joint, bone in CMU_JOINT_BONES.items():
        if bone in ends:
            joints[:, JOINT_INDEX[joint]] = ends[bone]
    joints[:, JOINT_INDEX["pelvis"]] = 0.5 * (joints[:, JOINT_INDEX["hip_l"]] + joints[:, JOINT_INDEX["hip_r"]])
    if missing:
        log.warning("%s: skeleton lacks bone(s) %s; those joints are NaN", skel.source, ", ".join(missing))
    joints = y_up_to_z_up(joints * skel.mm_per_unit)
    joints = put_on_floor(joints, str(path))
    return Motion(joints=joints, fps=fps, source=str(path))
