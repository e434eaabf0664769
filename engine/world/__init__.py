"""Stage 0, the world: what is measured, in millimetres, Z up, floor at z = 0.

Takes: nothing. Gives: the pose vector's layout (``pose``), the subject's body and its
kinematics (``body``, ``kinematics``, ``ik``), calibrated cameras and their files
(``cameras``, ``calibration``), recordings on disk (``take``), joint CSVs of one or
several people (``joints_csv``), the layout of a run folder of several people and its
person colours (``people_run``) and atomic file writes (``atomic``). Every later stage builds on these.
"""
