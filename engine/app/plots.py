"""Plots of a run through matplotlib (Agg, no display): PNG bytes, ready to write or embed.

``error_per_joint``: each joint's distance to the ground truth over time (mm);
``ankle_distance``: the distance between the two ankles (mm), estimate and truth (the
gait's step pattern); ``fitness``: the best particle's fitness per frame (0 is a perfect
fit); ``ms_per_frame``: observation and optimisation time per frame (ms, stacked).
``people_plots``: the same for a run of several people, one line per person in the
person's colour (``swarmcap.runs.run_folder.PERSON_COLOURS``).
"""
from __future__ import annotations

import io
import warnings
from typing import Mapping

import numpy as np

from ..world.pose import JOINT_NAMES


def _figure(width_in: float = 9.6, height_in: float = 4.2):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot(1, 1, 1)


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _style(ax, title: str, xlabel: str, ylabel: str) -> None:
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)


#: One colour per joint pair: left solid, right dashed, trunk and head dotted.
def _joint_style(name: str) -> dict:
    base = name.rsplit("_", 1)[0] if name.endswith(("_l", "_r")) else name
    colours = {"pelvis": "#444444", "hip": "#1f77b4", "knee": "#2ca02c", "ankle": "#17becf", "neck": "#7f7f7f",
               "head_top": "#bcbd22", "shoulder": "#9467bd", "elbow": "#ff7f0e", "wrist": "#d62728"}
    style = "-" if name.endswith("_l") else "--" if name.endswith("_r") else ":"
    return {"color": colours.get(base, "black"), "linestyle": style}


def error_per_joint(frames: np.ndarray, errors: np.ndarray, names=JOINT_NAMES) -> bytes:
    """``errors (T, J)`` mm against frame indices ``(T,)``; NaN where unknown."""
    fig, ax = _figure(9.6, 4.8)
    for j, name in enumerate(names):
        if np.isfinite(errors[:, j]).any():
            ax.plot(frames, errors[:, j], label=f"{name} ({np.nanmean(errors[:, j]):.0f})", linewidth=1.2,
                    **_joint_style(name))
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)      # frames without truth: NaN
        mean = np.nanmean(errors, axis=1)
    ax.plot(frames, mean, color="black", linewidth=2.2, label=f"mean ({np.nanmean(mean):.1f})")
    _style(ax, "Error per joint against the ground truth (legend: mean over frames, mm)", "frame", "error [mm]")
    ax.set_ylim(bottom=0)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, ncols=1)
    return _png(fig)


def ankle_distance(frames: np.ndarray, estimate: np.ndarray, truth: np.ndarray | None = None) -> bytes:
    fig, ax = _figure()
    ax.plot(frames, estimate, label="estimate", color="#1f77b4", linewidth=1.8)
    if truth is not None:
        ax.plot(frames, truth, label="ground truth", color="black", linestyle="--", linewidth=1.4)
    _style(ax, "Distance between the ankles", "frame", "[mm]")
    ax.legend()
    return _png(fig)


def fitness(frames: np.ndarray, values: np.ndarray) -> bytes:
    fig, ax = _figure()
    ax.plot(frames, values, color="#2ca02c", linewidth=1.6)
    _style(ax, "Fitness of the best particle (0 is a perfect fit)", "frame", "1 - f1^w1 f2^w2")
    ax.set_ylim(0, max(0.05, float(np.nanmax(values)) * 1.1) if np.isfinite(values).any() else 1)
    return _png(fig)


def ms_per_frame(frames: np.ndarray, observation: np.ndarray, optimisation: np.ndarray) -> bytes:
    fig, ax = _figure()
    ax.stackplot(frames, observation, optimisation, labels=(
        f"observation (median {np.median(observation):.1f} ms)", f"optimisation (median {np.median(optimisation):.1f} ms)"),
        colors=("#ff7f0e", "#1f77b4"), alpha=0.8)
    _style(ax, "Time per frame", "frame", "[ms]")
    ax.legend(loc="upper right")
    return _png(fig)


def ik_errors(frames: np.ndarray, rms_cm: np.ndarray, max_cm: np.ndarray, limits: tuple[float, float]) -> bytes:
    """OpenSim's marker errors per frame (cm) with its guideline as dashed lines."""
    fig, ax = _figure()
    ax.plot(frames, rms_cm, label="RMS", color="#1f77b4")
    ax.plot(frames, max_cm, label="largest marker", color="#d62728")
    for value, colour in zip(limits, ("#1f77b4", "#d62728")):
        ax.axhline(value, color=colour, linestyle="--", linewidth=1)
    _style(ax, "OpenSim inverse kinematics: marker error (dashed: OpenSim's guideline)", "frame", "[cm]")
    ax.set_ylim(bottom=0)
    ax.legend()
    return _png(fig)


def run_plots(run, truth: np.ndarray | None) -> Mapping[str, bytes]:
    """The plots of a run (``swarmcap.export.run.Run``), by file stem; ``truth (T, 15, 3)`` mm or None."""
    from ..evaluate.metrics import joint_errors

    out: dict[str, bytes] = {}
    f = run.frames
    if truth is not None:
        out["error_per_joint"] = error_per_joint(f, joint_errors(run.joints, truth))
    ia, ib = JOINT_NAMES.index("ankle_l"), JOINT_NAMES.index("ankle_r")
    est = np.linalg.norm(run.joints[:, ia] - run.joints[:, ib], axis=1)
    tru = None if truth is None else np.linalg.norm(truth[:, ia] - truth[:, ib], axis=1)
    out["ankle_distance"] = ankle_distance(f, est, tru)
    if run.fitness is not None:
        out["fitness"] = fitness(f, run.fitness)
    if run.observation_ms is not None:
        out["ms_per_frame"] = ms_per_frame(f, run.observation_ms, run.optimisation_ms)
    return out


def _per_person(title: str, ylabel: str, lines, truth_lines=(), bottom_zero: bool = True) -> bytes:
    """One line per person: ``lines`` as ``(label, colour, frames, values)``; ``truth_lines``
    the same, drawn dashed."""
    fig, ax = _figure()
    for label, colour, frames, values in lines:
        ax.plot(frames, values, label=label, color=colour, linewidth=1.8)
    for label, colour, frames, values in truth_lines:
        ax.plot(frames, values, label=label, color=colour, linestyle="--", linewidth=1.2)
    _style(ax, title, "frame", ylabel)
    if bottom_zero:
        ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    return _png(fig)


def people_plots(people, truths: Mapping | None = None) -> Mapping[str, bytes]:
    """The plots of several people (``swarmcap.export.run.Person``), by file stem.
    ``truths``: id -> ``(truth person, (T, 15, 3) mm on the person's frames)`` or None."""
    from ..evaluate.metrics import frame_errors

    truths = truths or {}
    out: dict[str, bytes] = {}
    with_truth = [(p, truths[p.id]) for p in people if truths.get(p.id) is not None]
    if with_truth:
        out["error_per_person"] = _per_person(
            "Mean joint error against the ground truth", "error [mm]",
            [(f"person {p.id} (truth {k}, mean {np.nanmean(frame_errors(p.run.joints, t)):.1f} mm)", p.colour,
              p.run.frames, frame_errors(p.run.joints, t)) for p, (k, t) in with_truth])
    ia, ib = JOINT_NAMES.index("ankle_l"), JOINT_NAMES.index("ankle_r")

    def ankles(j):
        return np.linalg.norm(j[:, ia] - j[:, ib], axis=1)

    out["ankle_distance"] = _per_person(
        "Distance between the ankles (dashed: ground truth)", "[mm]",
        [(f"person {p.id}", p.colour, p.run.frames, ankles(p.run.joints)) for p in people],
        [(f"truth of person {p.id}", p.colour, p.run.frames, ankles(t)) for p, (_, t) in with_truth])
    fit = [p for p in people if p.run.fitness is not None]
    if fit:
        out["fitness"] = _per_person("Fitness of the best particle (0 is a perfect fit)", "1 - f1^w1 f2^w2",
                                     [(f"person {p.id}", p.colour, p.run.frames, p.run.fitness) for p in fit])
    timed = [p for p in people if p.run.observation_ms is not None]
    if timed:
        out["ms_per_frame"] = _per_person("Time per frame (observation + optimisation)", "[ms]",
                                          [(f"person {p.id}", p.colour, p.run.frames,
                                            p.run.observation_ms + p.run.optimisation_ms) for p in timed])
    return out


# ----------------------------------------------------------------------------- joint angles

#: The panels of the angle plots: one row of leg angles, one of arm angles (OpenSim's stems).
ANGLE_ROWS = (("hip_flexion", "hip_adduction", "hip_rotation", "knee_angle", "ankle_angle"),
              ("arm_flex", "arm_add", "arm_rot", "elbow_flex"))
SIDE_STYLE = {"l": {"color": "#1f77b4", "linestyle": "-"}, "r": {"color": "#d62728", "linestyle": "--"}}


def _angle_grid(curves: Mapping[str, np.ndarray]):
    """A figure with one panel per stem that has a curve in ``curves`` (name -> values); the panels by stem."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = [[s for s in row if any(f"{s}_{side}" in curves for side in "lr")] for row in ANGLE_ROWS]
    rows = [r for r in rows if r]
    ncols = max((len(r) for r in rows), default=1)
    fig = Figure(figsize=(3.3 * ncols, 2.9 * max(len(rows), 1) + 0.6), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    axes = {}
    for i, row in enumerate(rows):
        for k, stem in enumerate(row):
            ax = fig.add_subplot(len(rows), ncols, i * ncols + k + 1)
            ax.set_title(stem, fontsize=10)
            ax.grid(True, alpha=0.3)
            axes[stem] = ax
    return fig, axes



def _finish_angle_axes(fig, axes: dict, xlabel: str, title: str) -> None:
    """The angle plots' labels, ticks, one legend (on the first panel) and the title."""
    for ax in axes.values():
        ax.set_xlabel(xlabel, fontsize=8)
        ax.set_ylabel("[deg]", fontsize=8)
        ax.tick_params(labelsize=8)
    first = next(iter(axes.values()), None)
    if first is not None:
        first.legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=10)

def angle_curves(frames: np.ndarray, angles: Mapping[str, np.ndarray], strikes: Mapping[str, np.ndarray] | None = None,
                 reference: Mapping[str, np.ndarray] | None = None, opensim: Mapping[str, np.ndarray] | None = None,
                 reference_label: str = "reference") -> bytes:
    """Joint angles (degrees) against frames ``(T,)``, one panel per joint, left (solid) and right
    (dashed) overlaid; ``strikes`` side -> heel-strike indices (vertical lines); ``reference`` and
    ``opensim`` name -> ``(T,)`` drawn thin in black and dotted."""
    reference, opensim = reference or {}, opensim or {}
    fig, axes = _angle_grid({**angles, **opensim})
    for stem, ax in axes.items():
        for side in "lr":
            name = f"{stem}_{side}"
            if name in angles and np.isfinite(angles[name]).any():
                ax.plot(frames, angles[name], linewidth=1.6, label=f"{'left' if side == 'l' else 'right'}",
                        **SIDE_STYLE[side])
            if name in opensim and np.isfinite(opensim[name]).any():
                ax.plot(frames, opensim[name], linewidth=1.2, linestyle=":", color=SIDE_STYLE[side]["color"],
                        label=f"OpenSim {side}")
            if name in reference and np.isfinite(reference[name]).any():
                ax.plot(frames, reference[name], linewidth=1.0, color="black",
                        linestyle=SIDE_STYLE[side]["linestyle"], label=f"{reference_label} {side}")
            for s in (strikes or {}).get(side, []):
                ax.axvline(frames[int(s)], color=SIDE_STYLE[side]["color"], linewidth=0.6, alpha=0.5)
    what = "thin black: " + reference_label if reference else ""
    _finish_angle_axes(fig, axes, "frame", "Joint angles (ISB / OpenSim conventions; left solid, right dashed; "
                       "vertical lines: heel strikes" + (f"; {what}" if what else "") + ")")
    return _png(fig)


def gait_cycle_curves(angles: Mapping[str, np.ndarray], cycles: Mapping[str, list], reference: Mapping[str, np.ndarray] | None = None,
                      opensim: Mapping[str, np.ndarray] | None = None, reference_label: str = "reference") -> bytes:
    """Angles normalised to the gait cycle (0-100 % from one heel strike of a side to its next):
    the mean over cycles and +- one standard deviation, left and right overlaid; ``cycles`` side ->
    ``[(start, end), ...]`` frame indices; the reference's and OpenSim's means beside."""
    import warnings as _warnings

    from ..world.joint_angles import normalised_cycles

    reference, opensim = reference or {}, opensim or {}
    fig, axes = _angle_grid({**angles, **opensim})
    pct = np.linspace(0, 100, 101)

    def mean_sd(values, side):
        c = normalised_cycles(values, cycles.get(side, []))
        with _warnings.catch_warnings():
            _warnings.simplefilter("ignore", RuntimeWarning)
            return np.nanmean(c, axis=0), np.nanstd(c, axis=0), len(c)

    for stem, ax in axes.items():
        for side in "lr":
            name = f"{stem}_{side}"
            if not cycles.get(side):
                continue
            style = SIDE_STYLE[side]
            if name in angles and np.isfinite(angles[name]).any():
                m, sd, n = mean_sd(angles[name], side)
                ax.plot(pct, m, linewidth=1.6, label=f"{'left' if side == 'l' else 'right'} ({n} cycles)", **style)
                ax.fill_between(pct, m - sd, m + sd, color=style["color"], alpha=0.15, linewidth=0)
            if name in opensim and np.isfinite(opensim[name]).any():
                ax.plot(pct, mean_sd(opensim[name], side)[0], linewidth=1.2, linestyle=":", color=style["color"],
                        label=f"OpenSim {side}")
            if name in reference and np.isfinite(reference[name]).any():
                ax.plot(pct, mean_sd(reference[name], side)[0], linewidth=1.0, color="black",
                        linestyle=style["linestyle"], label=f"{reference_label} {side}")
        ax.set_xlim(0, 100)
    _finish_angle_axes(fig, axes, "% gait cycle", "Joint angles over the gait cycle (heel strike to heel strike of "
                       "the same side; mean +- sd)")
    return _png(fig)
