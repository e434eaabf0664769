"""What users take away: a run in other tools' formats.

Takes: a run folder written by ``swarmcap track`` (``run``: ``poses.csv``,
``checkpoint.npz``, ``summary.json``, ``body.toml``; or one such folder per person,
``person<k>/``, for a run of several people). Gives: TRC for OpenSim (``trc``),
C3D (``c3d_file``), BVH for Blender (``bvh``), JSON records and a CSV of joint angles
(``tables``), and OpenSim's scaled model and inverse kinematics (``opensim``, with the
optional ``opensim`` package). Gaps are filled and trajectories smoothed on the way
(``swarmcap.world.smoothing``); the marker names and axes are in ``markers``.
"""
