"""A Kinect-like depth sensor model for rendered depth maps.

Applied to a perfect rendered depth map (metres, 0 = empty):

* a distance-dependent bias ``b(z) = bias_a z + bias_b z^2`` (the paper measured
  a mean error of about 8.5 mm that grows with distance: its calibration fits a
  degree-2 polynomial to undo it); defaults give 4.8 mm at 0.6 m, 9.7 mm at 1 m;
* Gaussian noise whose standard deviation grows with distance,
  ``sigma(z) = sigma_0 + sigma_2 (z - 0.4)^2`` (the shape of Nguyen et al.'s
  axial noise model for Kinect sensors);
* holes at depth discontinuities (mixed pixels that time-of-flight sensors
  drop) and a few random dropouts;
* quantisation to whole millimetres, as the sensor reports.

``calibrated_correction`` calibrates this sensor as the paper calibrates its
Kinect (section 3.2, ``rgbde calibrate depth``): a board at known poses, the
error ``measured - predicted`` at its corners fitted by a degree-2 polynomial of
the measured depth. A simulated *calibrated* rig applies that correction to
every depth map, as ``rgbde convert`` applies a real rig's correction.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from rgbde.geometry.conventions import rad_from_deg
from rgbde.synth.depth_artifacts import depth_edges


@dataclass(frozen=True)
class KinectDepthModel:
    """Parameters of the depth model. Units: metres; probabilities in [0, 1]."""

    bias_a: float = 0.0055
    bias_b: float = 0.0042
    sigma_0: float = 0.0012
    sigma_2: float = 0.0019
    edge_jump_m: float = 0.03
    edge_drop_prob: float = 0.8
    dropout_prob: float = 0.005
    quantum_m: float = 0.001

    def bias(self, z: np.ndarray) -> np.ndarray:
        """Mean measured-minus-true depth [m] at true depth ``z`` [m]."""
        return self.bias_a * z + self.bias_b * z * z

    def sigma(self, z: np.ndarray) -> np.ndarray:
        """Noise standard deviation [m] at depth ``z`` [m]."""
        return self.sigma_0 + self.sigma_2 * (z - 0.4) ** 2

    def apply(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Measured depth (H, W) float32 [m] from true depth (H, W) [m]; 0 stays 0 (missing)."""
        z = np.asarray(depth, dtype=np.float64)
        valid = z > 0
        out = z + self.bias(z) + rng.standard_normal(z.shape) * self.sigma(z)
        jump = depth_edges(z, self.edge_jump_m)
        drop = (jump & (rng.random(z.shape) < self.edge_drop_prob)) | (rng.random(z.shape) < self.dropout_prob)
        out = np.rint(out / self.quantum_m) * self.quantum_m
        out[~valid | drop] = 0.0
        return out.astype(np.float32)


#: Depths [m] the simulated calibration's board views cover: the objects' range
#: (0.45-0.8 m) and the backgrounds' (1.2 m) with a margin.
CALIBRATION_RANGE_M = (0.3, 1.6)


@functools.lru_cache(maxsize=8)
def calibrated_correction(model: KinectDepthModel = KinectDepthModel(), *, views: int = 40, seed: int = 0):
    """The ``rgbde.calib.DepthCorrection`` a depth calibration of this sensor finds.

    Simulates the paper's procedure with known truth: ``views`` planar board
    views (a 9 x 6 corner grid of 0.054 m squares; distances uniform over
    ``CALIBRATION_RANGE_M``, tilts up to 30 deg) seen by a 320 x 288 depth
    camera; each view's true depth map (the plane, analytically) goes through
    ``model.apply``; the corners' measured depths (bilinear, as
    ``calibrate_depth`` samples them; corners outside the image or on a hole
    are left out, as there) against their true depths are fitted by
    ``rgbde.calib.fit_depth_correction`` (degree 2, outliers rejected).
    Deterministic in ``seed``; cached (the model is a frozen dataclass).
    """
    from rgbde.calib.depth_correction import CornerDepths, fit_depth_correction, sample_depth
    from rgbde.geometry import CameraModel, matrix_from_rotvec

    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xD3C]))
    camera = CameraModel(width=320, height=288, fx=250.0, fy=250.0, cx=159.5, cy=143.5)
    rays = camera.unproject(camera.pixel_grid(), np.ones((camera.height, camera.width)))  # (H, W, 3), z = 1
    gx, gy = np.meshgrid((np.arange(9) - 4.0) * 0.054, (np.arange(6) - 2.5) * 0.054)
    corners_board = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1)  # (54, 3) [m]
    parts = []
    for view in range(int(views)):
        distance = rng.uniform(*CALIBRATION_RANGE_M)
        axis = rng.normal(size=3) * np.array([1.0, 1.0, 0.3])
        R = matrix_from_rotvec(axis / np.linalg.norm(axis) * rad_from_deg(rng.uniform(0.0, 30.0)))
        t = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), distance])
        normal = R[:, 2]
        # Plane n . X = n . t along each ray X = z * ray: z = (n . t) / (n . ray).
        true_depth = (normal @ t) / (rays @ normal)
        measured = model.apply(true_depth, rng)
        corners = corners_board @ R.T + t  # (54, 3) in the camera
        z_meas = sample_depth(measured, camera.project(corners))
        ok = np.isfinite(z_meas)
        parts.append(CornerDepths(corners[ok, 2], z_meas[ok], np.full(int(ok.sum()), view)))
    return fit_depth_correction(CornerDepths.concat(parts), degree=2)
