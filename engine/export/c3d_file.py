"""C3D files through the ``c3d`` package: one point per joint, mm, world axes (Z up).

Point residuals carry where a value came from, as the C3D format defines them:
1.0 for a tracked joint, 0.0 for one interpolated across a gap, -1 (invalid) for one
still missing. Frames are numbered from the take's frame index + 1.
"""
from __future__ import annotations

import io
import warnings

import numpy as np

from .markers import MARKER_NAMES
from .run import Run


def c3d_bytes(run: Run) -> bytes:
    """The C3D file of ``run``'s joints (float points, mm, world axes)."""
    import c3d

    writer = c3d.Writer(point_rate=float(run.fps), analog_rate=0.0, point_scale=-1.0, point_units="mm  ")
    writer.set_point_labels([n.ljust(16) for n in MARKER_NAMES])
    writer.set_start_frame(int(run.frames[0]) + 1)
    missing = run.missing()
    filled = run.filled if run.filled is not None else np.zeros_like(missing)
    no_analog = np.zeros((0, 0), dtype=np.float32)
    for t in range(len(run.frames)):
        points = np.zeros((len(MARKER_NAMES), 5), dtype=np.float32)
        points[:, :3] = np.nan_to_num(run.joints[t])
        points[:, 3] = np.where(missing[t], -1.0, np.where(filled[t], 0.0, 1.0))
        writer.add_frames([(points, no_analog)])
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="No analog data found")   # there is none, by design
        writer.write(buf)
    return buf.getvalue()


def people_labels(ids) -> list[str]:
    """Point labels of several people's joints: ``P<k>_<joint>`` for each id, joints in
    ``MARKER_NAMES`` order."""
    return [f"P{int(k)}_{n}" for k in ids for n in MARKER_NAMES]


def c3d_people_bytes(people) -> bytes:
    """One C3D file of several people (``swarmcap.export.run.Person``, one frame rate):
    points ``P<k>_<joint>`` (mm, world axes), frames spanning every person's; a person's
    points are invalid (residual -1) on frames where they were not tracked."""
    import c3d

    from .run import RunError

    if not people:
        raise RunError("a C3D file of people needs at least one person")
    fps = {float(p.run.fps) for p in people}
    if len(fps) != 1:
        raise RunError(f"{people[0].run.path.parent}: the people have different frame rates ({sorted(fps)})")
    first = min(int(p.run.frames[0]) for p in people)
    last = max(int(p.run.frames[-1]) for p in people)
    M = len(MARKER_NAMES)
    points = np.zeros((last - first + 1, M * len(people), 5), dtype=np.float32)
    points[:, :, 3] = -1.0
    for i, p in enumerate(people):
        run = p.run
        missing = run.missing()
        filled = run.filled if run.filled is not None else np.zeros_like(missing)
        rows = run.frames - first
        block = points[rows, i * M:(i + 1) * M]
        block[:, :, :3] = np.nan_to_num(run.joints)
        block[:, :, 3] = np.where(missing, -1.0, np.where(filled, 0.0, 1.0))
        points[rows, i * M:(i + 1) * M] = block
    writer = c3d.Writer(point_rate=fps.pop(), analog_rate=0.0, point_scale=-1.0, point_units="mm  ")
    writer.set_point_labels([n.ljust(16) for n in people_labels(p.id for p in people)])
    writer.set_start_frame(first + 1)
    no_analog = np.zeros((0, 0), dtype=np.float32)
    for frame in points:
        writer.add_frames([(frame, no_analog)])
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="No analog data found")
        writer.write(buf)
    return buf.getvalue()
