"""The fitness: how well poses explain an observation.

Takes: an ``Observation`` (with optional 2D keypoints) and poses ``(N, 27)``. Gives:
f(x) = 1 - f1^w1 f2^w2 f3^w3 per pose ``(N,)`` (and the per-view terms), computed by the
OpenCL kernels of ``swarmcap.kernels`` (``host``: the API; ``opencl``: devices, builds and
caches) and, independently, per pixel in numpy (``oracle``), which the tests hold the
kernels to.
"""
from .host import Fitness, FitnessConfig, FitnessTerms

__all__ = ["Fitness", "FitnessConfig", "FitnessTerms"]
