"""The live tracker's window: the camera image with the model's outline, frame rate and latency (OpenCV).

A leaf like the rest of ``rgbde.viz``: ``rgbde track --live --view`` makes one
and hands it to ``rgbde.live.track.track_live``, which calls ``show`` per pose.
"""

from __future__ import annotations

import time

import numpy as np

from rgbde.errors import InputError
from rgbde.viz.video import outline


class Viewer:
    """An OpenCV window: the frame, the tracked object's outline, frames per second and latency.
    Keys: ``r`` re-initialises the tracker at the initial pose, ``q`` / Esc quits."""

    def __init__(self, rgb_camera, mesh, *, title: str = "rgbde track --live"):
        import cv2

        from rgbde.render import Renderer

        self.cv2, self.title = cv2, title
        self.scale = min(1.0, 960.0 / rgb_camera.width)
        self.camera = rgb_camera.scaled(self.scale)
        self.mesh, self.renderer = mesh, Renderer()
        self.quit = False
        self._times: list[float] = []
        try:
            cv2.namedWindow(title, cv2.WINDOW_AUTOSIZE)
        except cv2.error as exc:
            raise InputError("--view", f"no window can be opened here ({str(exc).strip().splitlines()[-1]})") from None

    def show(self, rgb: np.ndarray, T: np.ndarray, latency_ms: float) -> bool:
        """Draw; True when the user asked to re-initialise."""
        cv2 = self.cv2
        img = cv2.resize(np.asarray(rgb), (self.camera.width, self.camera.height), interpolation=cv2.INTER_AREA)
        if np.all(np.isfinite(T)) and T[2, 3] > 0:
            outline(img, self.renderer.render(self.mesh, T, self.camera).mask, (0, 255, 0))
        now = time.perf_counter()
        self._times = [t for t in self._times if now - t < 1.0] + [now]
        cv2.putText(img, f"{len(self._times)} fps  latency {latency_ms:.0f} ms  [r] re-init  [q] quit",
                    (10, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 0), 2)
        cv2.imshow(self.title, np.ascontiguousarray(img[..., ::-1]))
        key = cv2.waitKey(1) & 0xFF
        if key in (ord("q"), 27):
            self.quit = True
        return key == ord("r")
