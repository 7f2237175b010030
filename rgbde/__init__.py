"""rgbde: the RGB-D-E system (RGB-D camera + event camera) made real.

Calibration, event simulation, training data, networks, tracking and evaluation
for fast 6-DoF object tracking. Conventions (axes, pixels, units, pose names) are
on one page: ``docs/conventions.md``.
"""

__version__ = "0.1.0"
