"""OpenCL plumbing: device choice, contexts and a per-context program cache.

``select_device(spec)`` picks a device: ``None`` uses ``PYOPENCL_CTX`` when set, else
PoCL's CPU device (else any CPU device, else the first device found) whose compiler
builds a one-line kernel: PoCL 3.0 from pip (LLVM 14) cannot compile for CPUs newer than
its LLVM ("unknown target CPU 'generic'" on AMD Zen 5), and a system PoCL (Debian's
``pocl-opencl-icd``) beside it is then taken instead, said in the log; ``"cpu"`` /
``"gpu"`` / ``"accelerator"`` pick by type; ``"P:D"`` picks platform P device D by
index; any other string is a case-insensitive substring of ``"platform / device"``.
A ``pyopencl.Device`` is used as given. Nothing matching raises ``DeviceNotFound``
listing the devices that were found.

``get_program(context, names, options)`` builds ``kernels/<name>.cl`` once per
context (``#include "common.h"`` is resolved from the package data) and returns a
``BuiltProgram`` whose ``kernels`` dict holds the ``cl.Kernel`` objects, to be reused.
The compiler's output (the build log of every device) goes to this module's logger
(``swarmcap.fitness.opencl``) at debug level, never to the terminal.
"""
from __future__ import annotations

import hashlib
import logging
import os
import re
import threading
import warnings
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path


def _ensure_pocl_cache_dir(environ=os.environ) -> str:
    """Point ``POCL_CACHE_DIR`` at a swarmcap cache folder unless the user set one."""
    if environ.get("POCL_CACHE_DIR"):
        return environ["POCL_CACHE_DIR"]
    base = environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    path = str(Path(base) / "swarmcap" / "pocl")
    environ["POCL_CACHE_DIR"] = path
    return path


# must happen before PoCL reads its environment (first platform query)
_ensure_pocl_cache_dir()

import pyopencl as cl  # noqa: E402

log = logging.getLogger(__name__)


class DeviceNotFound(LookupError):
    """No OpenCL device matched the request (the message lists what was found)."""


def _all_devices() -> list[tuple[int, int, "cl.Platform", "cl.Device"]]:
    try:
        platforms = cl.get_platforms()
    except cl.Error as exc:  # e.g. PLATFORM_NOT_FOUND_KHR when no ICD is installed
        raise DeviceNotFound(
            f"no OpenCL platform found ({exc}); install an OpenCL driver, e.g. "
            "`pip install pocl-binary-distribution` for PoCL on the CPU") from None
    out = []
    for pi, plat in enumerate(platforms):
        try:
            devices = plat.get_devices()
        except cl.Error:
            continue
        for di, dev in enumerate(devices):
            out.append((pi, di, plat, dev))
    if not out:
        raise DeviceNotFound(
            "no OpenCL device found (no platform or every platform is empty); install an "
            "OpenCL driver, e.g. `pip install pocl-binary-distribution` for PoCL on the CPU")
    return out


def _type_name(dev) -> str:
    for bit, name in ((cl.device_type.GPU, "gpu"), (cl.device_type.CPU, "cpu"),
                      (cl.device_type.ACCELERATOR, "accelerator")):
        if dev.type & bit:
            return name
    return "other"


def describe_devices() -> list[str]:
    """One line per device found: ``"P:D platform / device (type)"``."""
    return [f"{pi}:{di} {p.name.strip()} / {d.name.strip()} ({_type_name(d)})" for pi, di, p, d in _all_devices()]


def _is_pocl(plat) -> bool:
    return "portable computing language" in plat.name.lower() or "pocl" in plat.name.lower()


_PROBE = "__kernel void swarmcap_probe(__global float *a) { a[get_global_id(0)] *= 2.0f; }"
_probed: dict[int, str] = {}


def compiler_failure(device: "cl.Device") -> str:
    """Why ``device``'s OpenCL compiler cannot build a one-line kernel ("" when it can);
    asked once per device and process."""
    key = device.int_ptr
    if key not in _probed:
        try:
            cl.Program(cl.Context([device]), _PROBE).build()
            _probed[key] = ""
        except cl.Error as exc:
            lines = [ln.strip() for ln in str(exc).splitlines() if "error" in ln.lower() and ln.strip()]
            _probed[key] = lines[-1] if lines else str(exc).strip() or type(exc).__name__
    return _probed[key]


def _default_device(found) -> "cl.Device":
    """PoCL's CPU device, else any CPU device, else the first device, whose compiler works."""
    order = []
    for want in (lambda p, d: _is_pocl(p) and d.type & cl.device_type.CPU,
                 lambda p, d: d.type & cl.device_type.CPU,
                 lambda p, d: True):
        order += [(p, d) for _, _, p, d in found if want(p, d) and all(d != o for _, o in order)]
    refused = []
    for plat, dev in order:
        why = compiler_failure(dev)
        if not why:
            if refused:
                log.info("OpenCL: using %s / %s (%s); %s", plat.name.strip(), dev.name.strip(),
                         plat.version.strip(), "; ".join(refused))
            return dev
        refused.append(f"{plat.version.strip()} / {dev.name.strip()} cannot compile here: {why}")
    raise DeviceNotFound("no OpenCL device here can compile a kernel:\n  " + "\n  ".join(refused) +
                         "\nPoCL 3.0 from pip (LLVM 14) does not know CPUs newer than its LLVM (AMD Zen 5, "
                         "for one); install a newer PoCL beside it, e.g. Debian's `apt install "
                         "pocl-opencl-icd`, which swarmcap then uses")


def select_device(spec=None) -> "cl.Device":
    """The OpenCL device for ``spec`` (see the module docstring)."""
    if isinstance(spec, cl.Device):
        return spec
    found = _all_devices()
    if spec is None:
        env = os.environ.get("PYOPENCL_CTX", "").strip()
        if env:
            spec = env
        else:
            return _default_device(found)
    if not isinstance(spec, str):
        raise TypeError(f"device must be None, a string or a pyopencl.Device, got {type(spec).__name__}")
    key = spec.strip().lower()
    types = {"cpu": cl.device_type.CPU, "gpu": cl.device_type.GPU, "accelerator": cl.device_type.ACCELERATOR}
    match = None
    if key in types:
        match = [d for _, _, _, d in found if d.type & types[key]]
    elif m := re.fullmatch(r"(\d+)(?::(\d+))?", key):
        pi, di = int(m.group(1)), int(m.group(2) or 0)
        match = [d for p_i, d_i, _, d in found if p_i == pi and d_i == di]
    else:
        match = [d for _, _, p, d in found if key in f"{p.name.strip()} / {d.name.strip()}".lower()]
    if not match:
        listing = "\n  ".join(describe_devices())
        raise DeviceNotFound(f"no OpenCL device matches {spec!r}; found:\n  {listing}")
    return match[0]


_contexts: dict[int, tuple["cl.Context", "cl.CommandQueue"]] = {}
_lock = threading.Lock()


def get_context(device: "cl.Device") -> tuple["cl.Context", "cl.CommandQueue"]:
    """A shared (context, in-order queue) for ``device``, created once."""
    key = device.int_ptr
    with _lock:
        if key not in _contexts:
            ctx = cl.Context([device])
            _contexts[key] = (ctx, cl.CommandQueue(ctx))
        return _contexts[key]


def kernel_source(name: str) -> str:
    """Source of ``kernels/<name>.cl`` with ``#include "x.h"`` lines inlined (once each)."""
    pkg = resources.files("swarmcap.kernels")
    seen: set[str] = set()

    def expand(text: str) -> str:
        def repl(m):
            inc = m.group(1)
            if inc in seen:
                return ""
            seen.add(inc)
            return expand(pkg.joinpath(inc).read_text())
        return re.sub(r'^\s*#\s*include\s+"([^"]+)"\s*$', repl, text, flags=re.M)

    return expand(pkg.joinpath(f"{name}.cl").read_text())


@dataclass
class BuiltProgram:
    program: "cl.Program"
    kernels: dict = field(default_factory=dict)
    options: tuple = ()


_programs: dict[tuple, BuiltProgram] = {}
BUILD_COUNT = {"builds": 0}  # for tests: how many programs were actually compiled


def build_logs(program: "cl.Program") -> dict[str, str]:
    """The compiler's output for each device of ``program``: device name -> build log."""
    out = {}
    for dev in program.devices:
        try:
            text = program.get_build_info(dev, cl.program_build_info.LOG)
        except cl.Error:
            continue
        out[dev.name.strip()] = (text or "").strip()
    return out


def _build(context, source: str, options: list[str], names) -> "cl.Program":
    try:
        with warnings.catch_warnings():
            # the compiler's output is logged below instead of warned about
            warnings.simplefilter("ignore", cl.CompilerWarning)
            program = cl.Program(context, source).build(options=options)
    except cl.RuntimeError as exc:
        raise RuntimeError(f"building swarmcap kernels {names} failed:\n{exc}") from None
    for dev, text in build_logs(program).items():
        log.debug("build log of kernels %s for %s (options %s):\n%s", ",".join(names), dev, " ".join(options),
                  text or "(empty)")
    return program


def get_program(context: "cl.Context", names: tuple[str, ...], options: tuple[str, ...] = ()) -> BuiltProgram:
    """Build ``kernels/<name>.cl`` for every name into one program, once per context."""
    source = "\n".join(kernel_source(n) for n in names)
    digest = hashlib.sha256(source.encode()).hexdigest()
    key = (context.int_ptr, digest, tuple(options))
    with _lock:
        built = _programs.get(key)
        if built is None:
            program = _build(context, source, list(options), names)
            if not program.all_kernels():
                # a stale or half-written PoCL kernel-cache entry yields a program without
                # kernels; PoCL keys its cache on the preprocessed source, so change that
                program = _build(context, source + "\n__constant int sc_cache_retry = 1;\n", list(options), names)
            if not program.all_kernels():
                raise RuntimeError(f"building swarmcap kernels {names} gave no kernels; try deleting the "
                                   f"PoCL kernel cache {os.environ.get('POCL_CACHE_DIR')}")
            BUILD_COUNT["builds"] += 1
            built = BuiltProgram(program=program, options=tuple(options))
            for kern in program.all_kernels():
                built.kernels[kern.function_name] = kern
            _programs[key] = built
        return built


_AVX512_FLAGS = ("avx512f", "avx512bw", "avx512vl", "avx512dq")


def _cpu_flags(path: str = "/proc/cpuinfo") -> set[str]:
    try:
        with open(path) as fh:
            for line in fh:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def cpu_build_options(device: "cl.Device", environ=os.environ, flags: set[str] | None = None) -> tuple[str, ...]:
    """Extra kernel build options for ``device``: on PoCL's CPU device of an x86-64 host
    with AVX-512 (F, BW, VL, DQ), ``-DSC_X86_AVX512`` (and ``-DSC_X86_VPOPCNT`` with
    AVX512_VPOPCNTDQ), which compile the rasteriser for AVX-512 (PoCL's LLVM may not
    know the CPU and target AVX2 only). ``SWARMCAP_AVX512=0`` in the environment turns
    this off; anything else (GPU, other CPUs, other platforms) gets no options."""
    import platform

    if environ.get("SWARMCAP_AVX512", "").strip() == "0":
        return ()
    try:
        if not (device.type & cl.device_type.CPU) or not _is_pocl(device.platform):
            return ()
    except (cl.Error, AttributeError):
        return ()
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return ()
    flags = _cpu_flags() if flags is None else flags
    if not all(f in flags for f in _AVX512_FLAGS):
        return ()
    opts = ("-DSC_X86_AVX512",)
    if "avx512_vpopcntdq" in flags:
        opts += ("-DSC_X86_VPOPCNT",)
    return opts
