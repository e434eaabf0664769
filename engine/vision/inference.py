"""The runtime that runs the person models' ``.tflite`` networks: LiteRT or OpenCV's DNN module.

LiteRT (``ai-edge-litert``, Google's TFLite runtime with its XNNPACK CPU delegate) runs
BlazePose full in about a third of OpenCV DNN's time on one core, and the selfie segmenter
in half, with the same outputs to about four digits. Its wheels exist for Linux x86_64,
macOS arm64 and Windows x86_64; elsewhere (Linux aarch64, Intel Macs) OpenCV's DNN module
runs the same files.

``resolve_runtime("auto")`` is ``"litert"`` where ``ai_edge_litert`` imports and ``"opencv"``
elsewhere; ``"litert"`` asked for where it does not import is an error that says so.
``load_network(path, outputs, side, runtime, threads)`` loads one network once: the caller
writes the ``(side, side, 3)`` float32 RGB image in [0, 1] into its ``input`` buffer, and
``run()`` returns the named outputs as float32 arrays (batch of 1, each runtime's layout:
reshape them).
One network is used by one thread at a time; both runtimes release the GIL while they run.
"""
from __future__ import annotations

import importlib
import logging
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

log = logging.getLogger(__name__)

RUNTIMES = ("auto", "litert", "opencv")
_LITERT_MODULE = "ai_edge_litert.interpreter"

_said: set[str] = set()           # the runtimes already announced in the log (once a process each)


def _litert():
    """The ``ai_edge_litert.interpreter`` module, or the ``ImportError`` that stops it."""
    try:
        return importlib.import_module(_LITERT_MODULE)
    except ImportError as exc:
        return exc


def _litert_version() -> str:
    try:
        return version("ai-edge-litert")
    except PackageNotFoundError:
        return "?"


def resolve_runtime(requested: str) -> str:
    """``"litert"`` or ``"opencv"`` for a requested runtime (one of ``RUNTIMES``); says in
    the log, once a process, which one runs the person models and why."""
    if requested not in RUNTIMES:
        raise ValueError(f"evidence.runtime must be one of {RUNTIMES}, got {requested!r}")
    if requested == "opencv":
        chosen, why = "opencv", "as asked (evidence.runtime = \"opencv\")"
    else:
        mod = _litert()
        if isinstance(mod, ImportError):
            if requested == "litert":
                raise RuntimeError(f"evidence.runtime = \"litert\" but LiteRT does not import ({mod}); "
                                   "install ai-edge-litert (wheels for Linux x86_64, macOS arm64, Windows x86_64) "
                                   "or set evidence.runtime = \"auto\" or \"opencv\"") from None
            chosen, why = "opencv", f"LiteRT (ai-edge-litert) does not import here: {mod}"
        else:
            chosen = "litert"
            why = f"ai-edge-litert {_litert_version()}, XNNPACK" + (" (as asked)" if requested == "litert" else "")
    if chosen not in _said:
        _said.add(chosen)
        name = "LiteRT" if chosen == "litert" else f"OpenCV {cv2.__version__} DNN"
        log.info("person models run on %s: %s", name, why)
    return chosen


class OpenCVNetwork:
    """One ``.tflite`` network in OpenCV's DNN module (input NCHW, made from the NHWC image)."""

    runtime = "opencv"

    def __init__(self, path: Path, outputs: Sequence[str], side: int):
        self.net = cv2.dnn.readNetFromTFLite(str(path))
        self.outputs = list(outputs)
        self.input = np.zeros((side, side, 3), np.float32)
        self._blob = np.zeros((1, 3, side, side), np.float32)

    def run(self) -> list[np.ndarray]:
        self._blob[0] = self.input.transpose(2, 0, 1)
        self.net.setInput(self._blob)
        return list(self.net.forward(self.outputs))


class LiteRTNetwork:
    """One ``.tflite`` network in a LiteRT interpreter (XNNPACK) on ``threads`` threads,
    its tensors allocated once."""

    runtime = "litert"

    def __init__(self, path: Path, outputs: Sequence[str], side: int, threads: int):
        mod = _litert()
        if isinstance(mod, ImportError):
            raise RuntimeError(f"LiteRT does not import: {mod}")
        self.interpreter = mod.Interpreter(model_path=str(path), num_threads=int(threads))
        self.interpreter.allocate_tensors()
        inputs = self.interpreter.get_input_details()
        shape = tuple(int(s) for s in inputs[0]["shape"])
        if len(inputs) != 1 or shape != (1, side, side, 3) or inputs[0]["dtype"] != np.float32:
            raise ValueError(f"{path}: expected one float32 input (1, {side}, {side}, 3), got "
                             f"{[(d['name'], tuple(d['shape']), d['dtype']) for d in inputs]}")
        self._input = inputs[0]["index"]
        by_name = {d["name"]: d["index"] for d in self.interpreter.get_output_details()}
        missing = [n for n in outputs if n not in by_name]
        if missing:
            raise ValueError(f"{path}: no output named {missing} (outputs: {sorted(by_name)})")
        self._outputs = [by_name[n] for n in outputs]
        self._blob = np.zeros(shape, np.float32)
        self.input = self._blob[0]

    def run(self) -> list[np.ndarray]:
        self.interpreter.set_tensor(self._input, self._blob)
        self.interpreter.invoke()
        return [self.interpreter.get_tensor(i) for i in self._outputs]      # copies


def load_network(path: Path, outputs: Sequence[str], side: int, runtime: str, threads: int = 1):
    """The network at ``path`` (input ``(side, side, 3)``) loaded in ``runtime`` ("litert" or
    "opencv", as ``resolve_runtime`` gives); ``threads``: LiteRT's threads for this network
    (OpenCV's are process-wide, ``cv2.setNumThreads``)."""
    if runtime == "litert":
        return LiteRTNetwork(path, outputs, side, threads)
    if runtime == "opencv":
        return OpenCVNetwork(path, outputs, side)
    raise ValueError(f"runtime must be 'litert' or 'opencv' (resolve 'auto' first), got {runtime!r}")
