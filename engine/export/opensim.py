"""OpenSim from a run: scale Pose2Sim's full-body model to the subject, then inverse kinematics.

Needs the optional ``opensim`` package (``pip install swarmcap[opensim]``, OpenSim 4.6).

1. The run is exported as a TRC (metres, Y up; ``swarmcap.export.trc``).
2. A marker set for the generic model (``data/opensim_pose2sim/Model_Pose2Sim_simple.osim``)
   puts one marker at each of swarmcap's joint centres (``swarmcap.export.markers``): the
   hip, knee, ankle, shoulder, elbow and wrist markers at the origins of the child frames
   of the model's own joints; ``pelvis`` midway between the hip centres; ``neck`` and
   ``head_top`` at Pose2Sim's ``Neck`` and ``Head`` markers. The limb joint centres are
   fixed on their bodies; ``neck``, ``head_top`` and the shoulders, whose anatomical
   definitions differ between the two models, may move when ScaleTool places the
   markers on the static frame.
3. ScaleTool scales each body by the ratio of marker distances (e.g. the femurs by
   hip-knee, the tibias by knee-ankle) on the static frame (the first frame of the run
   by default), then places the markers.
4. InverseKinematicsTool solves every frame on the scaled model and reports the marker
   errors: OpenSim's guideline for a good IK is an RMS under 2 cm and a largest marker
   error under 4 cm on every frame.

Outputs in the folder: ``markers.trc``, ``static.trc`` (the static frame), ``markers_swarmcap.xml`` (the marker set on the
generic model), ``scale_setup.xml``, ``model_scaled.osim``, ``ik_setup.xml``, ``ik.mot``
(joint angles, degrees), ``ik_marker_errors.sto`` (OpenSim's), ``marker_errors.csv``
(per frame and marker, cm), ``opensim.json`` (a summary) and ``opensim.log`` (OpenSim's own log).
"""
from __future__ import annotations

import contextlib
import json
import logging
import os
import sys
import shutil
import tempfile
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from xml.etree import ElementTree

import numpy as np

from ..world.atomic import write_text_atomic
from .markers import MARKER_NAMES, from_y_up
from .run import Run

log = logging.getLogger(__name__)

#: OpenSim's own guideline for inverse kinematics (metres).
RMS_LIMIT_M = 0.02
MAX_LIMIT_M = 0.04

#: marker -> (body, how it is placed): "child" = origin of the named joint's child frame,
#: "mid" = midpoint of two joints' child frames, "pose2sim" = a Pose2Sim marker's location.
MARKER_PLACES: dict[str, tuple[str, str, tuple[str, ...], bool]] = {
    # name: (body, kind, arguments, fixed during marker placement)
    "pelvis": ("pelvis", "mid", ("hip_l", "hip_r"), True),
    "hip_l": ("pelvis", "child", ("hip_l",), True),
    "hip_r": ("pelvis", "child", ("hip_r",), True),
    "knee_l": ("tibia_l", "child", ("walker_knee_l",), True),
    "knee_r": ("tibia_r", "child", ("walker_knee_r",), True),
    "ankle_l": ("talus_l", "child", ("ankle_l",), True),
    "ankle_r": ("talus_r", "child", ("ankle_r",), True),
    "neck": ("torso", "pose2sim", ("Neck",), False),
    "head_top": ("head", "pose2sim", ("Head",), False),
    "shoulder_l": ("torso", "child", ("acromial_l",), False),
    "shoulder_r": ("torso", "child", ("acromial_r",), False),
    "elbow_l": ("ulna_l", "child", ("elbow_l",), True),
    "elbow_r": ("ulna_r", "child", ("elbow_r",), True),
    "wrist_l": ("hand_l", "child", ("radius_hand_l",), True),
    "wrist_r": ("hand_r", "child", ("radius_hand_r",), True),
}

#: ScaleTool measurements: name -> (marker pairs, bodies scaled by their mean distance ratio).
MEASUREMENTS: dict[str, tuple[tuple[tuple[str, str], ...], tuple[str, ...]]] = {
    "pelvis_width": ((("hip_l", "hip_r"),), ("pelvis", "sacrum")),
    "thigh_l": ((("hip_l", "knee_l"),), ("femur_l",)),
    "thigh_r": ((("hip_r", "knee_r"),), ("femur_r",)),
    "shank_l": ((("knee_l", "ankle_l"),), ("tibia_l", "talus_l", "calcn_l", "toes_l")),
    "shank_r": ((("knee_r", "ankle_r"),), ("tibia_r", "talus_r", "calcn_r", "toes_r")),
    "trunk": ((("pelvis", "neck"), ("shoulder_l", "shoulder_r")), ("torso",)),
    "head": ((("neck", "head_top"),), ("head",)),
    "upper_arm_l": ((("shoulder_l", "elbow_l"),), ("humerus_l",)),
    "upper_arm_r": ((("shoulder_r", "elbow_r"),), ("humerus_r",)),
    "forearm_l": ((("elbow_l", "wrist_l"),), ("ulna_l", "radius_l", "hand_l")),
    "forearm_r": ((("elbow_r", "wrist_r"),), ("ulna_r", "radius_r", "hand_r")),
}


class OpenSimUnavailable(RuntimeError):
    """The ``opensim`` package is not installed."""


def import_opensim():
    try:
        import opensim
    except ImportError as exc:
        raise OpenSimUnavailable(f"the opensim package is not installed ({exc}); "
                                 f"install it with: pip install 'swarmcap[opensim]'") from None
    # OpenSim logs to ./opensim.log unless told otherwise; run_opensim keeps its log in the output folder
    opensim.Logger.removeFileSink()
    opensim.Logger.setLevelString(os.environ.get("SWARMCAP_OPENSIM_LOG", "error"))
    return opensim


def model_dir() -> Path:
    return Path(str(resources.files("swarmcap").joinpath("data/opensim_pose2sim")))


def _pose2sim_marker(name: str) -> tuple[str, np.ndarray]:
    root = ElementTree.parse(model_dir() / "Markers_Body25b.xml").getroot()
    for m in root.iter("Marker"):
        if m.get("name") == name:
            body = m.findtext("socket_parent_frame").rsplit("/", 1)[-1]
            return body, np.array([float(v) for v in m.findtext("location").split()])
    raise KeyError(f"Markers_Body25b.xml has no marker {name!r}")


def marker_set_xml(model_path: Path) -> str:
    """A MarkerSet document with swarmcap's joint-centre markers on the model at ``model_path``."""
    osim = import_opensim()
    model = osim.Model(str(model_path))
    state = model.initSystem()
    ground = model.getGround()
    bodies = model.getBodySet()
    joints = model.getJointSet()

    def child_origin(joint: str) -> np.ndarray:
        p = joints.get(joint).getChildFrame().getPositionInGround(state)
        return np.array([p.get(i) for i in range(3)])

    placed = []
    for name in MARKER_NAMES:
        body_name, kind, args, fixed = MARKER_PLACES[name]
        body = bodies.get(body_name)
        if kind == "pose2sim":
            src_body, local = _pose2sim_marker(args[0])
            if src_body != body_name:
                raise ValueError(f"Pose2Sim's {args[0]} marker is on {src_body}, expected {body_name}")
            location = osim.Vec3(*local)
        else:
            where = np.mean([child_origin(j) for j in args], axis=0)
            location = ground.findStationLocationInAnotherFrame(state, osim.Vec3(*where), body)
        placed.append((name, body, osim.Vec3(location), fixed))
    for name, body, location, fixed in placed:   # after all stations are computed in the unchanged model
        marker = osim.Marker(name, body, location)
        marker.set_fixed(fixed)
        model.addMarker(marker)
    model.finalizeConnections()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "markers.xml"
        model.getMarkerSet().printToXML(str(path))
        return path.read_text()


@dataclass
class IkResult:
    """Marker errors of the inverse kinematics: ``times (T,)`` s, ``errors (T, M)`` m,
    ``rms (T,)`` and ``max (T,)`` m per frame, as OpenSim reports them."""

    times: np.ndarray
    errors: np.ndarray
    rms: np.ndarray
    max: np.ndarray
    out: Path

    def passed(self) -> bool:
        return bool(np.all(self.rms <= RMS_LIMIT_M) and np.all(self.max <= MAX_LIMIT_M))

    def summary(self) -> dict:
        per_marker = np.sqrt(np.mean(self.errors ** 2, axis=0))
        return {"frames": int(len(self.times)),
                "rms_cm": {"mean": float(100 * self.rms.mean()), "max": float(100 * self.rms.max())},
                "max_cm": {"mean": float(100 * self.max.mean()), "max": float(100 * self.max.max())},
                "worst_marker": MARKER_NAMES[int(np.argmax(per_marker))],
                "per_marker_rms_cm": {n: float(100 * v) for n, v in zip(MARKER_NAMES, per_marker)},
                "guideline": f"RMS <= {100 * RMS_LIMIT_M:g} cm and max <= {100 * MAX_LIMIT_M:g} cm on every frame",
                "passed": self.passed()}


def read_sto(path: Path) -> tuple[list[str], np.ndarray]:
    """Column names and values of an OpenSim ``.sto``/``.mot`` table."""
    lines = path.read_text().splitlines()
    end = next(i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader")
    names = lines[end + 1].split("\t")
    values = np.array([[float(v) for v in ln.split("\t")] for ln in lines[end + 2:] if ln.strip()])
    return [n.strip() for n in names], values.reshape(-1, len(names))


def _arr_str(osim, items) -> object:
    a = osim.ArrayStr()
    for it in items:
        a.append(it)
    return a


def _time_range(osim, t0: float, t1: float):
    a = osim.ArrayDouble()
    a.append(t0)
    a.append(t1)
    return a


def _ik_tasks(osim, task_set) -> None:
    for name in MARKER_NAMES:
        task = osim.IKMarkerTask()
        task.setName(name)
        task.setApply(True)
        task.setWeight(1.0)
        task_set.cloneAndAppend(task)


def run_opensim(run: Run, out: str | os.PathLike, mass_kg: float = 70.0, static_frame: int | None = None,
                progress=None) -> IkResult:
    """Scale the model to ``run`` (gaps filled, smoothing applied) and solve IK; see the module doc.

    Everything is written into a temporary folder beside ``out`` and moved into place at
    the end, so an interrupted or failed run leaves no half-written output.
    ``progress(step: str)`` is called before each stage.
    """
    osim = import_opensim()
    out = Path(out).resolve()
    if not (np.isfinite(mass_kg) and mass_kg > 0):
        raise ValueError(f"--mass must be a positive number of kg, got {mass_kg}")
    say = progress or (lambda step: None)
    frames = run.frames
    static = int(frames[0]) if static_frame is None else int(static_frame)
    if static not in set(int(f) for f in frames):
        raise ValueError(f"--static-frame {static}: not among the run's frames {frames[0]}..{frames[-1]}")
    out.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        say("TRC")
        trc, static_trc, static_range = _write_trials(run, work, static)
        say("marker set")
        generic = model_dir() / "Model_Pose2Sim_simple.osim"
        markers_xml = work / "markers_swarmcap.xml"
        markers_xml.write_text(marker_set_xml(generic))
        say("ScaleTool")
        scaled = _scale(osim, work, generic, markers_xml, static_trc, static_range, mass_kg)
        say("InverseKinematicsTool")
        _inverse_kinematics(osim, work, scaled, trc, float(run.times[0]), float(run.times[-1]))
        say("marker errors")
        result = _marker_errors(work, run)
        write_text_atomic(work / "marker_errors.csv", _errors_csv(result, run))
        write_text_atomic(work / "opensim.json", json.dumps(
            {"run": str(run.path), "mass_kg": mass_kg, "static_frame": static, "fps": run.fps,
             "smoothing": run.smoothing.describe(run.fps), "gaps": run.gaps_text() or "none",
             "model": "Pose2Sim Model_Pose2Sim_simple.osim (BSD-3)", **result.summary()}, indent=2) + "\n")
        (work / "ik_model_marker_locations.sto").unlink(missing_ok=True)
        move_into_place(work, out)
        result.out = out
        return result
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise


def _write_trials(run: Run, work: Path, static: int) -> tuple[Path, Path, tuple[float, float]]:
    """``markers.trc`` (the run) and ``static.trc`` (the static frame alone, twice: OpenSim
    averages the rows of a time range) in ``work``; (trc, static trc, static time range s)."""
    from .trc import trc_text

    trc = work / "markers.trc"
    trc.write_text(trc_text(run, trc.name))
    k = int(np.flatnonzero(run.frames == static)[0])
    still = replace(run, frames=np.array([static, static + 1]), joints=run.joints[[k, k]], poses=None, filled=None)
    static_trc = work / "static.trc"
    static_trc.write_text(trc_text(still, static_trc.name))
    return trc, static_trc, (float(still.times[0]), float(still.times[1]))


def _scale(osim, work: Path, generic: Path, markers_xml: Path, static_trc: Path, static_range: tuple[float, float],
           mass_kg: float) -> Path:
    """OpenSim's ScaleTool on the static trial: the scaled model with its markers placed."""
    scaled = work / "model_scaled.osim"
    tool = osim.ScaleTool()
    tool.setName("swarmcap")
    tool.setSubjectMass(float(mass_kg))
    gmm = tool.getGenericModelMaker()
    gmm.setModelFileName(str(generic))
    # paths in a setup file are relative to its folder: the work folder holds them all
    gmm.setMarkerSetFileName(markers_xml.name)
    scaler = tool.getModelScaler()
    scaler.setApply(True)
    scaler.setScalingOrder(_arr_str(osim, ["measurements"]))
    scaler.setMarkerFileName(static_trc.name)
    scaler.setTimeRange(_time_range(osim, *static_range))
    scaler.setPreserveMassDist(True)
    scaler.setOutputModelFileName("model_scaled_only.osim")
    _measurements(osim, scaler.getMeasurementSet())
    placer = tool.getMarkerPlacer()
    placer.setApply(True)
    placer.setStaticPoseFileName(static_trc.name)
    placer.setTimeRange(_time_range(osim, *static_range))
    placer.setOutputModelFileName(scaled.name)
    placer.setMaxMarkerMovement(-1.0)
    _ik_tasks(osim, placer.getIKTaskSet())
    tool.printToXML(str(work / "scale_setup.xml"))
    with _captured(work / "opensim.log", osim):
        ok = osim.ScaleTool(str(work / "scale_setup.xml")).run()
    if not ok or not scaled.exists():
        raise RuntimeError(f"OpenSim's ScaleTool failed on {static_trc}; its log: {_tail(work / 'opensim.log')}")
    (work / "model_scaled_only.osim").unlink(missing_ok=True)
    return scaled


def _measurements(osim, mset) -> None:
    """``MEASUREMENTS`` (marker pairs -> bodies scaled on X, Y, Z) into a ScaleTool's set."""
    for mname, (pairs, bodies) in MEASUREMENTS.items():
        meas = osim.Measurement()
        meas.setName(mname)
        meas.setApply(True)
        for a, b in pairs:
            meas.getMarkerPairSet().cloneAndAppend(osim.MarkerPair(a, b))
        for body in bodies:
            bs = osim.BodyScale()
            bs.setName(body)
            bs.setAxisNames(_arr_str(osim, ["X", "Y", "Z"]))
            meas.getBodyScaleSet().cloneAndAppend(bs)
        mset.cloneAndAppend(meas)


def _inverse_kinematics(osim, work: Path, scaled: Path, trc: Path, t0: float, t1: float) -> None:
    """OpenSim's InverseKinematicsTool from t0 to t1 (s): ``ik.mot`` and the marker errors in ``work``."""
    ik = osim.InverseKinematicsTool()
    ik.setName("ik")
    # unlike ScaleTool's, these paths are taken as they are: give them whole
    ik.set_model_file(str(scaled))
    ik.setMarkerDataFileName(str(trc))
    ik.setStartTime(t0)
    ik.setEndTime(t1)
    ik.setOutputMotionFileName(str(work / "ik.mot"))
    ik.setResultsDir(str(work))
    ik.set_report_errors(True)
    ik.set_report_marker_locations(True)
    ik.set_accuracy(1e-6)
    _ik_tasks(osim, ik.getIKTaskSet())
    ik.printToXML(str(work / "ik_setup.xml"))
    with _captured(work / "opensim.log", osim):
        ok = osim.InverseKinematicsTool(str(work / "ik_setup.xml")).run()
    if not ok:
        raise RuntimeError(f"OpenSim's InverseKinematicsTool failed on {trc}; its log: {_tail(work / 'opensim.log')}")


def move_into_place(work: Path, out: Path) -> None:
    """Replace ``out`` by the finished work folder, with the permissions of a plain new folder."""
    if out.exists():
        shutil.rmtree(out) if out.is_dir() else out.unlink()
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(work, 0o777 & ~mask)      # mkdtemp made it private
    os.replace(work, out)


@contextlib.contextmanager
def _captured(log_path: Path, osim):
    """OpenSim's log and what its C++ code prints go to ``log_path``, not the terminal."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    level = osim.Logger.getLevelString()
    with open(log_path, "ab") as fh:
        os.dup2(fh.fileno(), 1)
        os.dup2(fh.fileno(), 2)
        osim.Logger.setLevelString("info")
        try:
            yield
        finally:
            osim.Logger.setLevelString(level)
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])


def _tail(path: Path, lines: int = 6) -> str:
    try:
        return " | ".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return "(none)"


def _marker_errors(work: Path, run: Run) -> IkResult:
    names, errs = read_sto(work / "ik_ik_marker_errors.sto")
    if (work / "ik_ik_marker_errors.sto").exists():
        (work / "ik_ik_marker_errors.sto").rename(work / "ik_marker_errors.sto")
    times = errs[:, names.index("time")]
    loc_names, locs = read_sto(work / "ik_ik_model_marker_locations.sto")
    (work / "ik_ik_model_marker_locations.sto").unlink()
    model = np.stack([locs[:, [loc_names.index(f"{m}_t{a}") for a in "xyz"]] for m in MARKER_NAMES], axis=1)
    index = np.rint((times - run.times[0]) * run.fps).astype(int)
    data = from_y_up(model) * 1000.0   # mm, world axes
    per_marker = np.linalg.norm(data - run.joints[index], axis=2) / 1000.0
    return IkResult(times=times, errors=per_marker, rms=errs[:, names.index("marker_error_RMS")],
                    max=errs[:, names.index("marker_error_max")], out=work)


def _errors_csv(result: IkResult, run: Run) -> str:
    rows = ["frame,time_s,rms_cm,max_cm," + ",".join(f"{m}_cm" for m in MARKER_NAMES)]
    index = np.rint((result.times - run.times[0]) * run.fps).astype(int)
    for k, t in enumerate(result.times):
        rows.append(f"{int(run.frames[index[k]])},{t:.6f},{100 * result.rms[k]:.3f},{100 * result.max[k]:.3f}," +
                    ",".join(f"{100 * e:.3f}" for e in result.errors[k]))
    return "\n".join(rows) + "\n"
