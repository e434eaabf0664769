"""Live tracking: cameras in, poses out, as they happen.

Capture threads keep each camera's newest frame (``capture``), frames are grouped by time
(``grouping``), the start is learned from the first seconds (``start``), and each
estimate goes to OSC/VMC and WebSocket receivers (``osc``, ``vmc``, ``websocket``) and
into a run folder (``record``); ``session.LiveSession`` ties them together.
"""
