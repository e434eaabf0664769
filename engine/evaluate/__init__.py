"""Evaluation: what is said of poses, apart from finding them.

Takes: poses or joints ``(T, 15, 3)`` mm, fitness per frame, the start's report. Gives: the
errors against ground truth or a reference (``metrics``: per joint, per frame, the limb
joints, joints on person pixels) and the warnings of a run whose fit stays poor, whose start
is uncertain or whose views hold someone else (``quality``, ``[warnings]`` of
``data/tracker.toml``). Needs only the world.
"""
