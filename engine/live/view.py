"""The live view: the tracked model drawn over the views, with the figures, as JPEG
pictures made in a thread of their own at a few per second (the newest frame each time).
"""
from __future__ import annotations

import threading
import time

import cv2
import numpy as np

from ..world.pose import JOINT_INDEX

#: the skeleton drawn: pairs of joint names
SKELETON = (("pelvis", "hip_l"), ("pelvis", "hip_r"), ("hip_l", "knee_l"), ("knee_l", "ankle_l"),
            ("hip_r", "knee_r"), ("knee_r", "ankle_r"), ("pelvis", "neck"), ("neck", "head_top"),
            ("neck", "shoulder_l"), ("shoulder_l", "elbow_l"), ("elbow_l", "wrist_l"),
            ("neck", "shoulder_r"), ("shoulder_r", "elbow_r"), ("elbow_r", "wrist_r"))
EDGES = tuple((JOINT_INDEX[a], JOINT_INDEX[b]) for a, b in SKELETON)
JPEG_QUALITY = 75
#: views narrower than this are enlarged for the picture
MIN_WIDTH = 320


def picture(images, cameras, joints: np.ndarray | None, missing=(), lines=()) -> np.ndarray:
    """A 2x2 (or 1xN) mosaic of working-size ``images`` with ``joints (15, 3)`` mm projected
    by ``cameras`` (scaled to the images), missing views greyed, ``lines`` of text on top."""
    h, w = images[0].shape[:2]
    up = max(1, int(np.ceil(MIN_WIDTH / w)))
    tiles = []
    for k, img in enumerate(images):
        tile = cv2.resize(img, (w * up, h * up), interpolation=cv2.INTER_NEAREST) if up > 1 else img.copy()
        if tile.ndim == 2:
            tile = cv2.cvtColor(tile, cv2.COLOR_GRAY2BGR)
        if k in missing:
            tile = (tile // 3).astype(np.uint8)
            cv2.putText(tile, "missing", (8, tile.shape[0] // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (80, 80, 255), 2)
        elif joints is not None and np.all(np.isfinite(joints)):
            px = cameras[k].project(np.asarray(joints, float)) * up
            if np.all(np.isfinite(px)):
                p = np.round(px).astype(int)
                for a, b in EDGES:
                    cv2.line(tile, tuple(p[a]), tuple(p[b]), (40, 180, 255), 2, cv2.LINE_AA)
                for q in p:
                    cv2.circle(tile, tuple(q), 3, (255, 255, 255), -1, cv2.LINE_AA)
        cv2.putText(tile, cameras[k].name, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(tile)
    cols = 2 if len(tiles) == 4 else len(tiles)
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.hstack(tiles[i:i + cols]) for i in range(0, len(tiles), cols)]
    out = np.vstack(rows)
    for i, text in enumerate(lines):
        cv2.putText(out, text, (8, out.shape[0] - 10 - 20 * (len(lines) - 1 - i)), cv2.FONT_HERSHEY_SIMPLEX, 0.55,
                    (255, 255, 255), 1, cv2.LINE_AA)
    return out


class LiveView:
    """Draws ``picture`` of the newest ``put`` at most ``fps`` times a second in a thread and
    hands the JPEG bytes to ``send``."""

    def __init__(self, cameras, send, fps: float = 4.0):
        self.cameras, self.send, self.period = cameras, send, 1.0 / fps
        self.drawn = 0
        self._latest = None
        self._cond = threading.Condition()
        self._halt = False
        self._thread = threading.Thread(target=self._run, name="live-view", daemon=True)
        self._thread.start()

    def put(self, images, joints, missing=(), lines=()) -> None:
        with self._cond:
            self._latest = (images, None if joints is None else np.array(joints), tuple(missing), tuple(lines))
            self._cond.notify()

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._latest is None and not self._halt:
                    self._cond.wait(0.5)
                if self._halt:
                    return
                item, self._latest = self._latest, None
            t0 = time.monotonic()
            ok, jpeg = cv2.imencode(".jpg", picture(item[0], self.cameras, item[1], item[2], item[3]),
                                    [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
            if ok:
                self.send(jpeg.tobytes())
                self.drawn += 1
            left = self.period - (time.monotonic() - t0)
            if left > 0:
                time.sleep(left)

    def close(self) -> None:
        with self._cond:
            self._halt = True
            self._cond.notify()
        self._thread.join(2)
