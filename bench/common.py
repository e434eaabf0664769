"""Shared benchmark helpers: timing with warm-up, run metadata, tables, JSON, test scenes.

``timeit(fn, repeats, warmup)`` returns a ``Timing`` (median, quartiles, min/max in
seconds); ``metadata(device=None)`` describes the run (commit, versions, CPU,
threads); ``code_digest()`` and ``folder_digest(path)`` identify the code and data a
result came from; ``print_table(rows, columns)`` and ``write_json(path, rows, meta)`` report.
"""
from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np


@dataclass(frozen=True)
class Timing:
    """Seconds per call over ``repeats`` timed calls (after ``warmup`` untimed ones)."""

    median: float
    q1: float
    q3: float
    min: float
    max: float
    repeats: int
    cpu_median: float = float("nan")   # process CPU seconds per call (all threads), median

    @property
    def iqr(self) -> float:
        return self.q3 - self.q1

    def as_dict(self) -> dict:
        d = asdict(self)
        d["iqr"] = self.iqr
        return d


def timeit(fn: Callable[[], object], repeats: int = 20, warmup: int = 3) -> Timing:
    """Time ``fn()``: ``warmup`` untimed calls, then ``repeats`` timed ones."""
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    for _ in range(warmup):
        fn()
    times = np.empty(repeats)
    cpu = np.empty(repeats)
    for i in range(repeats):
        c0 = time.process_time()
        t0 = time.perf_counter()
        fn()
        times[i] = time.perf_counter() - t0
        cpu[i] = time.process_time() - c0
    q1, med, q3 = np.percentile(times, [25, 50, 75])
    return Timing(median=float(med), q1=float(q1), q3=float(q3), min=float(times.min()), max=float(times.max()),
                  repeats=repeats, cpu_median=float(np.median(cpu)))


#: Paths whose uncommitted edits make a run "+dirty" (edits elsewhere, README or results, do not).
_CODE_PATHS = ("engine", "kernels", "net", "bench", ":!bench/results", "pyproject.toml")


def _git_commit() -> str | None:
    """HEAD, with "+dirty" if the code differs from it; None outside a git checkout (e.g. an
    installed copy: then the rows' code digest still identifies the code)."""
    root = Path(__file__).resolve().parent.parent
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", *_CODE_PATHS],
                               cwd=root, capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    return out.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


#: Libraries whose versions can change a result (random streams, image operations, kernels).
RESULT_LIBRARIES = ("numpy", "scipy", "opencv-python-headless", "opencv-python", "pyopencl", "pocl-binary-distribution")


def _digest_tree(h, root: Path, label: str, skip: tuple[str, ...] = ()) -> None:
    for path in sorted(root.rglob("*")):
        rel = path.relative_to(root)
        if not path.is_file() or "__pycache__" in rel.parts or path.suffix == ".pyc" or rel.parts[0] in skip:
            continue
        h.update(f"{label}/{rel.as_posix()}\0".encode())
        h.update(path.read_bytes())
        h.update(b"\0")


def code_digest(*extra: str | os.PathLike) -> str:
    """Digest (16 hex) of the code and data that make a tracking result: every file of the
    installed ``swarmcap`` package (engine/, its data included) but ``app/``, the kernels,
    the files ``extra`` (e.g. the benchmark's own source) and the versions of
    :data:`RESULT_LIBRARIES`. Unlike the commit it also covers uncommitted edits, and it
    stays the same across commits that change nothing it covers (README, tests)."""
    import hashlib

    import swarmcap
    import swarmcap.kernels

    h = hashlib.sha256()
    _digest_tree(h, Path(swarmcap.__file__).resolve().parent, "engine", skip=("app",))
    _digest_tree(h, Path(swarmcap.kernels.__file__).resolve().parent, "kernels")
    for path in extra:
        path = Path(path).resolve()
        h.update(f"extra/{path.name}\0".encode())
        h.update(path.read_bytes())
    for lib in RESULT_LIBRARIES:
        h.update(f"{lib}={_version(lib)}\0".encode())
    return h.hexdigest()[:16]


def folder_digest(folder: str | os.PathLike) -> str:
    """Digest (16 hex) of every file under ``folder`` (names and contents), e.g. a rendered take."""
    import hashlib

    h = hashlib.sha256()
    _digest_tree(h, Path(folder), "")
    return h.hexdigest()[:16]


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _version(module: str) -> str | None:
    try:
        from importlib.metadata import version

        return version(module)
    except Exception:
        return None


def threads(device=None) -> int:
    """Threads the benchmark ran on: ``POCL_MAX_PTHREAD_COUNT``, else the device's
    compute units, else the CPUs available to this process."""
    env = os.environ.get("POCL_MAX_PTHREAD_COUNT")
    if env and env.isdigit():
        return int(env)
    if device is not None:
        return int(device.max_compute_units)
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def metadata(device=None) -> dict:
    """Commit, Python / numpy / pyopencl / PoCL / OpenCV versions, CPU, threads, device."""
    meta = {
        "commit": _git_commit(),
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "pyopencl": _version("pyopencl"),
        "pocl": _version("pocl-binary-distribution"),
        "opencv": _version("opencv-python-headless") or _version("opencv-python"),
        "cpu": _cpu_name(),
        "cpus": os.cpu_count(),
        "threads": threads(device),
        "platform": platform.platform(),
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    meta.update(_cpu_facts())
    try:            # the OpenCL implementation that runs the kernels (the pip PoCL, or a system one)
        from swarmcap.fitness.opencl import select_device

        used = device if device is not None else select_device()
        meta["opencl_platform"] = used.platform.version.strip()
    except Exception as exc:                 # noqa: BLE001 (metadata must never stop a benchmark)
        meta["opencl_platform"] = f"unknown ({type(exc).__name__})"
    if device is not None:
        meta["device"] = f"{device.platform.name.strip()} / {device.name.strip()}"
        meta["device_driver"] = device.driver_version.strip()
    return meta


def _cpu_facts(path: str = "/proc/cpuinfo") -> dict:
    """The CPU's family and model numbers and whether it has AVX-512 (AMD EPYCs of one name
    differ: Zen 3 has AVX2 only, Zen 4 and 5 AVX-512)."""
    try:
        text = Path(path).read_text()
    except OSError:
        return {}
    first = text.split("\n\n", 1)[0]
    fields = dict(line.split(":", 1) for line in first.splitlines() if ":" in line)
    fields = {k.strip(): v.strip() for k, v in fields.items()}
    return {"cpu_family": fields.get("cpu family"), "cpu_model": fields.get("model"),
            "avx512": "avx512f" in fields.get("flags", "").split()}


def print_table(rows: Sequence[dict], columns: Sequence[tuple[str, str, str]], file=None) -> None:
    """Print ``rows`` as a markdown table; ``columns`` are (key, header, format)."""
    file = file or sys.stdout
    cells = [[format(r[k], fmt) if r.get(k) is not None else "-" for k, _, fmt in columns] for r in rows]
    heads = [h for _, h, _ in columns]
    widths = [max(len(h), *(len(c[i]) for c in cells)) if cells else len(h) for i, h in enumerate(heads)]
    print("| " + " | ".join(h.ljust(w) for h, w in zip(heads, widths)) + " |", file=file)
    print("| " + " | ".join("-" * w for w in widths) + " |", file=file)
    for c in cells:
        print("| " + " | ".join(x.rjust(w) for x, w in zip(c, widths)) + " |", file=file)


def write_json(path: str | os.PathLike, rows: Iterable[dict], meta: dict, name: str) -> None:
    """Write ``{"benchmark": name, "metadata": meta, "rows": rows}`` to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"benchmark": name, "metadata": meta, "rows": list(rows)}, indent=2) + "\n")
