"""The world: what is measured, in millimetres, Z up, floor at z = 0.

Takes: nothing. Gives: the pose vector's layout (``pose``), the subject's body and its
kinematics (``body``, ``kinematics``, ``ik``), calibrated cameras and their files
(``cameras``, ``calibration``), recordings on disk (``take``), joint CSVs of one or
several people (``joints_csv``), smoothing and gap filling of pose series
(``smoothing``), the run's random streams (``random_streams``) and atomic file writes
(``atomic``). Every later stage builds on these.
"""
