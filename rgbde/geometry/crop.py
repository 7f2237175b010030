"""The square image crop of a 3D box around an object (used by both networks).

Garon et al. and the RGB-D-E paper crop a square of side = object width,
centred on the object origin, projected into the image at the object's depth.
The crop is described by its outer edges in continuous pixel coordinates (pixel
``i`` spans ``[i - 0.5, i + 0.5]``), then resampled to a fixed network size.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rgbde.errors import InputError
from rgbde.geometry.camera import CameraModel


@dataclass(frozen=True)
class CropWindow:
    """A square window: left and top outer edges [px], side length [px]."""

    left: float
    top: float
    side: float

    @property
    def centre(self) -> tuple[float, float]:
        """(u, v) of the window centre [px]."""
        return (self.left + self.side / 2.0, self.top + self.side / 2.0)

    def shifted(self, du: float, dv: float) -> "CropWindow":
        """The same window moved by (du, dv) pixels (crop-centre augmentation)."""
        return CropWindow(self.left + du, self.top + dv, self.side)

    def camera(self, camera: CameraModel, out_size: int) -> CameraModel:
        """Camera model of this window resampled to ``out_size`` x ``out_size``."""
        return camera.crop_resize(self.left, self.top, self.side, out_size)


def box_crop(camera: CameraModel, T_cam_obj: np.ndarray, width_m: float) -> CropWindow:
    """Square crop of a box of ``width_m`` metres centred on the object origin.

    The centre is the projection of the object origin (with distortion); the side
    is ``width_m * fx / z``, the box's width at the origin's depth ``z``.

    Args:
        camera: the camera seeing the object.
        T_cam_obj: (4, 4) object pose in the camera frame [m].
        width_m: box width [m] (the object's diameter, or the paper's 0.207 m).
    """
    T = np.asarray(T_cam_obj, dtype=np.float64)
    z = T[2, 3]
    if not z > 0:
        raise InputError("T_cam_obj", f"object origin must be in front of the camera, got z = {z:.4f} m")
    u, v = camera.project(T[:3, 3])
    side = width_m * camera.fx / z
    return CropWindow(float(u - side / 2.0), float(v - side / 2.0), float(side))


def crop_resize(image: np.ndarray, window: CropWindow, out_size: int, *, interpolation: str = "linear") -> np.ndarray:
    """Resample ``window`` of ``image`` (H, W[, C]) to (out_size, out_size[, C]).

    Output pixel ``u'`` samples input position ``left + (u' + 0.5) * side /
    out_size`` (positions in the pixel-centre convention: ``left`` is an edge), so it agrees exactly with rendering
    through ``window.camera(camera, out_size)``. Outside the image is 0.
    ``interpolation`` is ``"linear"`` or ``"nearest"`` (use nearest for depth).
    """
    import cv2

    flags = {"linear": cv2.INTER_LINEAR, "nearest": cv2.INTER_NEAREST}
    if interpolation not in flags:
        raise InputError("interpolation", f"expected 'linear' or 'nearest', got {interpolation!r}")
    a = window.side / out_size
    # Output pixel index u' -> input position u = left + (u' + 0.5) a; with pixel i
    # centred on coordinate i that is already an index, so no extra half pixel.
    M = np.array([[a, 0.0, window.left + 0.5 * a], [0.0, a, window.top + 0.5 * a]])
    img = np.asarray(image)
    squeeze = False
    if img.dtype == np.bool_:
        img = img.astype(np.uint8)
        squeeze = "bool"
    out = cv2.warpAffine(
        img,
        M,
        (out_size, out_size),
        flags=flags[interpolation] | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )
    if squeeze == "bool":
        out = out.astype(bool)
    return out
