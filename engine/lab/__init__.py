"""A synthetic four-camera lab: a rendered person walking real recorded motion.

``make_take(motion, out_dir, LabScene(...))`` writes a take folder (``swarmcap.world.take`` layout,
plus ``truth_masks/``; with ``people=2`` or 3, companions from ``swarmcap.lab.people`` and
their ground truth in ``people/person<k>/``) and ``main(argv)`` is the ``swarmcap synth`` command.
"""
from .layout import FULL_SIZE, PATHS, Room, lab_cameras, path_direction, place_walk
from .room import NOISE_PRESETS, NoiseConfig
from .subject import PRESETS, SubjectShape, build_subject, make_subject
from .synth import LabRenderer, LabScene, main, make_take, prepare_lab

__all__ = ["FULL_SIZE", "PATHS", "Room", "lab_cameras", "path_direction", "place_walk", "NOISE_PRESETS",
           "NoiseConfig", "PRESETS", "SubjectShape", "build_subject", "make_subject", "LabRenderer", "main",
           "LabScene", "make_take", "prepare_lab"]
