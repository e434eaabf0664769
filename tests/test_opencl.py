"""Device choice, program cache and environment handling of swarmcap.fitness.opencl."""
from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest

from swarmcap.fitness import opencl as ocl


def test_default_device_is_pocl_cpu(monkeypatch):
    monkeypatch.delenv("PYOPENCL_CTX", raising=False)
    dev = ocl.select_device()
    assert dev.type & cl.device_type.CPU
    assert "portable computing language" in dev.platform.name.lower()


def test_device_by_type_name_and_index(monkeypatch):
    monkeypatch.delenv("PYOPENCL_CTX", raising=False)
    default = ocl.select_device()
    assert ocl.select_device("cpu") == default
    assert ocl.select_device("CPU") == default
    assert ocl.select_device(default.name.strip()[:6]) == default
    assert ocl.select_device("portable computing") == default
    assert ocl.select_device("0:0") == ocl.select_device("0")
    assert ocl.select_device(default) is default


def test_unknown_device_lists_what_was_found():
    with pytest.raises(ocl.DeviceNotFound) as exc:
        ocl.select_device("no-such-device-xyz")
    msg = str(exc.value)
    assert "no-such-device-xyz" in msg and "Portable Computing Language" in msg
    with pytest.raises(ocl.DeviceNotFound, match="found"):
        ocl.select_device("9:9")
    if not any(d.type & cl.device_type.GPU for p in cl.get_platforms() for d in p.get_devices()):
        with pytest.raises(ocl.DeviceNotFound, match="'gpu'"):
            ocl.select_device("gpu")
    with pytest.raises(TypeError):
        ocl.select_device(3.5)


def test_pyopencl_ctx_environment(monkeypatch):
    monkeypatch.setenv("PYOPENCL_CTX", "pthread")
    assert "pthread" in ocl.select_device().name
    monkeypatch.setenv("PYOPENCL_CTX", "definitely-not-a-device")
    with pytest.raises(ocl.DeviceNotFound, match="definitely-not-a-device"):
        ocl.select_device()


def test_no_platform_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("PYOPENCL_CTX", raising=False)
    monkeypatch.setattr(ocl.cl, "get_platforms", lambda: [])
    with pytest.raises(ocl.DeviceNotFound, match="pocl-binary-distribution"):
        ocl.select_device()

    def missing():
        raise cl.LogicError("clGetPlatformIDs failed: PLATFORM_NOT_FOUND_KHR")

    monkeypatch.setattr(ocl.cl, "get_platforms", missing)
    with pytest.raises(ocl.DeviceNotFound, match="no OpenCL platform"):
        ocl.select_device("cpu")


def test_fitness_reports_a_bad_device():
    from swarmcap.lab.model_scenes import corner_cameras
    from swarmcap.fitness.host import Fitness

    with pytest.raises(ocl.DeviceNotFound, match="found"):
        Fitness(corner_cameras(64, 36), device="no-such-device-xyz")


def test_pocl_cache_dir_is_only_set_when_absent(tmp_path):
    env = {"POCL_CACHE_DIR": "/somewhere/else"}
    assert ocl._ensure_pocl_cache_dir(env) == "/somewhere/else" and env["POCL_CACHE_DIR"] == "/somewhere/else"
    env = {"XDG_CACHE_HOME": str(tmp_path)}
    path = ocl._ensure_pocl_cache_dir(env)
    assert env["POCL_CACHE_DIR"] == path and path.startswith(str(tmp_path))


def test_kernel_sources_inline_the_header_once():
    src = ocl.kernel_source("raster")
    assert "#include" not in src
    assert src.count("#define SWARMCAP_COMMON_H") == 1
    for name in ("kinematics", "project"):
        assert "SC_POSE_STRIDE" in ocl.kernel_source(name)


def test_programs_are_built_once_per_context():
    dev = ocl.select_device("cpu")
    ctx, queue = ocl.get_context(dev)
    assert ocl.get_context(dev)[0] is ctx
    first = ocl.get_program(ctx, ("kinematics",), ("-DSC_TEST_CACHE=1",))
    builds = ocl.BUILD_COUNT["builds"]
    again = ocl.get_program(ctx, ("kinematics",), ("-DSC_TEST_CACHE=1",))
    assert again is first and ocl.BUILD_COUNT["builds"] == builds
    assert set(first.kernels) == {"kinematics"}
    # the kernel runs: rest pose (all angles 0: cos 1, sin 0) at the origin
    from swarmcap.world.body import default_body
    from swarmcap.fitness.host import POSE_STRIDE, body_record

    pose = np.zeros((8, POSE_STRIDE), np.float32)
    pose[:, 3:51:2] = 1.0
    mf = cl.mem_flags
    pbuf = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=pose)
    bbuf = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=body_record(default_body()))
    out = np.zeros((8, 22, 4), np.float32)
    obuf = cl.Buffer(ctx, mf.WRITE_ONLY, out.nbytes)
    k = first.kernels["kinematics"]
    k.set_args(pbuf, bbuf, obuf, np.int32(8))
    cl.enqueue_nd_range_kernel(queue, k, (8,), (8,))
    cl.enqueue_copy(queue, out, obuf)
    L = default_body().lengths
    np.testing.assert_allclose(out[:, 1, :3], [[0, 0, L["pelvis"]]] * 8, atol=1e-4)   # waist
    np.testing.assert_allclose(out[:, 15, 2], -L["thigh"], atol=1e-4)                  # knee_l height


def test_cpu_build_options_only_for_avx512_pocl_cpus():
    import platform

    dev = ocl.select_device("cpu")
    full = {"avx512f", "avx512bw", "avx512vl", "avx512dq", "avx512_vpopcntdq"}
    assert ocl.cpu_build_options(dev, environ={}, flags={"avx2", "fma"}) == ()
    assert ocl.cpu_build_options(dev, environ={}, flags=full - {"avx512bw"}) == ()
    assert ocl.cpu_build_options(dev, environ={"SWARMCAP_AVX512": "0"}, flags=full) == ()
    if platform.machine().lower() in ("x86_64", "amd64"):
        assert ocl.cpu_build_options(dev, environ={}, flags=full) == ("-DSC_X86_AVX512", "-DSC_X86_VPOPCNT")
        assert ocl.cpu_build_options(dev, environ={}, flags=full - {"avx512_vpopcntdq"}) == ("-DSC_X86_AVX512",)
    # the real machine: the AVX-512 options exactly where /proc/cpuinfo has the features
    opts = ocl.cpu_build_options(dev, environ={})
    flags = ocl._cpu_flags()
    x86 = platform.machine().lower() in ("x86_64", "amd64") and ocl._is_pocl(dev.platform)
    assert ("-DSC_X86_AVX512" in opts) == (x86 and {"avx512f", "avx512bw", "avx512vl", "avx512dq"} <= set(flags))
    assert ("-DSC_X86_VPOPCNT" in opts) == ("-DSC_X86_AVX512" in opts and "avx512_vpopcntdq" in flags)


@pytest.mark.parametrize("extra", [(), ("-DSC_KEYPOINTS=12",)])
def test_building_prints_nothing_and_logs_the_compiler_output(capfd, caplog, extra):
    """A fresh build (a new option, so no PoCL cache hit) writes nothing to stdout or
    stderr (no "N warnings generated."); the compiler's output is in the debug log."""
    import logging
    import time

    dev = ocl.select_device("cpu")
    ctx, _ = ocl.get_context(dev)
    nonce = f"-DSC_TEST_FRESH={time.time_ns()}"
    capfd.readouterr()
    with caplog.at_level(logging.DEBUG, logger="swarmcap.fitness.opencl"):
        built = ocl.get_program(ctx, ("kinematics", "project", "raster"), ("-cl-fast-relaxed-math", nonce) + extra)
    out, err = capfd.readouterr()
    assert out == "" and err == "", (out, err)
    assert "score" in built.kernels
    logs = [r for r in caplog.records if r.levelno == logging.DEBUG and "build log" in r.getMessage()]
    assert logs and nonce in logs[0].getMessage()
    assert set(ocl.build_logs(built.program)) == {dev.name.strip()}


@pytest.mark.parametrize("extra", [(), ("-DSC_KEYPOINTS=12",)])
def test_avx512_variant_compiles_on_any_x86_pocl_cpu(extra):
    """The AVX-512 code of raster.cl (function target attributes, for a CPU PoCL's LLVM
    targets as AVX2) compiles here too; built only, never run, so any x86-64 CPU will do."""
    import platform

    if platform.machine().lower() not in ("x86_64", "amd64"):
        pytest.skip("x86-64 only")
    dev = ocl.select_device("cpu")
    if not ocl._is_pocl(dev.platform):
        pytest.skip("PoCL only")
    ctx, _ = ocl.get_context(dev)
    built = ocl.get_program(ctx, ("kinematics", "project", "raster"),
                            ("-cl-fast-relaxed-math", "-DSC_X86_AVX512", "-DSC_X86_VPOPCNT") + extra)
    assert "score" in built.kernels


class _FakePlatform:
    def __init__(self, name, version):
        self.name, self.version = name, version


class _FakeDevice:
    def __init__(self, name, int_ptr):
        self.name, self.int_ptr, self.type = name, int_ptr, ocl.cl.device_type.CPU


def test_the_default_device_skips_a_pocl_whose_compiler_does_not_know_this_cpu(monkeypatch, caplog):
    old = (_FakePlatform("Portable Computing Language", "PoCL 3.0-rc2 LLVM 14"), _FakeDevice("pthread-old", 1))
    new = (_FakePlatform("Portable Computing Language", "PoCL 3.1 LLVM 15"), _FakeDevice("pthread-new", 2))
    found = [(0, 0, *old), (1, 0, *new)]
    why = {1: "error: unknown target CPU 'generic'", 2: ""}
    monkeypatch.setattr(ocl, "compiler_failure", lambda d: why[d.int_ptr])
    with caplog.at_level("INFO", logger="swarmcap.fitness.opencl"):
        assert ocl._default_device(found) is new[1]
    assert "unknown target CPU" in caplog.text and "pthread-new" in caplog.text
    why[2] = "error: something else"
    with pytest.raises(ocl.DeviceNotFound, match="(?s)unknown target CPU.*something else.*pocl-opencl-icd"):
        ocl._default_device(found)


def test_the_compiler_probe_passes_on_the_device_in_use():
    assert ocl.compiler_failure(ocl.select_device()) == ""
