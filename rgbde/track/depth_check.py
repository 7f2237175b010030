"""How well the measured depth supports a pose: the share of the object's rendered pixels it agrees with.

The dual cascade (``cascade-dual``, ``rgbde.track.learned.CascadeTracker``
with a ``DepthCheck``) refines two or three starting poses with the RGB-D
net, the event net's guess, the previous pose and, where the events saw only
part of the interval, a constant-velocity guess, and keeps the one the depth
agrees with most. Under a hand or a passer-by the event net's delta can be wrong
(events of the hand's edges, of the person behind); the RGB-D net started
there does not always recover, while started from the previous pose it would
have (docs/tracking.md, "Starts checked against the depth").

The agreement of pose ``T`` is counted in a square crop around the object:
the object is rendered at ``T`` into the crop and the measured depth
resampled to the same pixels. At each pixel of the rendered object the
measured surface either *agrees* (within ``tolerance_m`` of the rendered
depth), lies *behind* it (the camera sees through where the object would be:
evidence against ``T``), lies *in front* (something between the camera and
the object: a hand, which says nothing about ``T``) or is missing. The
agreement is ``agree / (agree + behind)``, the share of the object's visible
pixels that confirm it, so a hand hiding part of the object does not lower
it; with fewer visible pixels than ``MIN_VISIBLE_SHARE`` of the rendered
ones, the denominator is that share instead (a pose whose object hides
behind the measured surface, e.g. one that is too deep, is not confirmed by
the few pixels left).
"""

from __future__ import annotations

import numpy as np

from rgbde.errors import InputError
from rgbde.geometry import CameraModel, box_crop, crop_resize

#: Side of the crop the agreement is counted in [px]: the shipped RGB-D net's own input size.
CHECK_SIZE_PX = 96
#: A rendered pixel agrees when the measured depth is this close [m]: the Kinect's noise at 1 m is a few mm.
AGREEMENT_TOLERANCE_M = 0.01
#: Below this share of visible (agreeing or see-through) pixels the agreement is counted against the share.
MIN_VISIBLE_SHARE = 0.2


class DepthCheck:
    """``agreement(depth, T_cam_obj)``: the share in [0, 1] of the object's visible rendered pixels the depth confirms.

    Args:
        mesh: the object's ``rgbde.render.Mesh`` (object frame, metres).
        diameter_m: the object's width [m]; the crop is a box of this width around the pose.
        camera: the camera the depth is registered to.
        renderer: an ``rgbde.render.Renderer`` (default: a new one).
        tolerance_m: the agreement tolerance [m].
        size_px: the crop's side [px].
    """

    def __init__(self, mesh, diameter_m: float, camera: CameraModel, *, renderer=None,
                 tolerance_m: float = AGREEMENT_TOLERANCE_M, size_px: int = CHECK_SIZE_PX):
        if not tolerance_m > 0:
            raise InputError("tolerance_m", f"must be positive, got {tolerance_m}")
        if int(size_px) < 8:
            raise InputError("size_px", f"must be at least 8, got {size_px}")
        if renderer is None:
            from rgbde.render import Renderer

            renderer = Renderer()
        self.mesh = mesh
        self.diameter_m = float(diameter_m)
        self.camera = camera
        self.renderer = renderer
        self.tolerance_m = float(tolerance_m)
        self.size_px = int(size_px)

    def agreement(self, depth: np.ndarray | None, T_cam_obj: np.ndarray) -> float:
        """``agree / max(agree + behind, MIN_VISIBLE_SHARE * rendered)`` for the object rendered at ``T_cam_obj`` (4, 4).

        ``depth`` (H, W) [m], 0 = missing. 0 when there is no depth, the pose
        is behind the camera or the object renders to no pixel of the crop.
        """
        T = np.asarray(T_cam_obj, dtype=np.float64)
        if depth is None or not np.all(np.isfinite(T)) or T[2, 3] <= 0:
            return 0.0
        window = box_crop(self.camera, T, self.diameter_m)
        rendered = self.renderer.render(self.mesh, T, window.camera(self.camera, self.size_px).pinhole(),
                                        ambient_ratio=1.0)
        on_object = rendered.mask & (rendered.depth > 0)
        n = int(np.count_nonzero(on_object))
        if n == 0:
            return 0.0
        measured = crop_resize(np.asarray(depth, dtype=np.float32), window, self.size_px, interpolation="nearest")
        d, z = measured[on_object], rendered.depth[on_object]
        agree = int(np.count_nonzero(np.abs(d - z) < self.tolerance_m))
        behind = int(np.count_nonzero(d >= z + self.tolerance_m))
        return float(agree / max(agree + behind, MIN_VISIBLE_SHARE * n))


__all__ = ["AGREEMENT_TOLERANCE_M", "CHECK_SIZE_PX", "MIN_VISIBLE_SHARE", "DepthCheck"]
