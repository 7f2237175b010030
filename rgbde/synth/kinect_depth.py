"""A Kinect-like depth sensor model for rendered depth maps.

Applied to a perfect rendered depth map (metres, 0 = empty):

* a distance-dependent bias ``b(z) = bias_a z + bias_b z^2`` (the paper measured
  a mean error of about 8.5 mm that grows with distance: its calibration fits a
  degree-2 polynomial to undo it); defaults give 4.7 mm at 0.6 m, 9.7 mm at 1 m;
* Gaussian noise whose standard deviation grows with distance,
  ``sigma(z) = sigma_0 + sigma_2 (z - 0.4)^2`` (the shape of Nguyen et al.'s
  axial noise model for Kinect sensors);
* holes at depth discontinuities (mixed pixels that time-of-flight sensors
  drop) and a few random dropouts;
* quantisation to whole millimetres, as the sensor reports.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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
        jump = np.zeros(z.shape, bool)
        dz_x = np.abs(np.diff(z, axis=1)) > self.edge_jump_m
        dz_y = np.abs(np.diff(z, axis=0)) > self.edge_jump_m
        jump[:, 1:] |= dz_x
        jump[:, :-1] |= dz_x
        jump[1:, :] |= dz_y
        jump[:-1, :] |= dz_y
        drop = (jump & (rng.random(z.shape) < self.edge_drop_prob)) | (rng.random(z.shape) < self.dropout_prob)
        out = np.rint(out / self.quantum_m) * self.quantum_m
        out[~valid | drop] = 0.0
        return out.astype(np.float32)
