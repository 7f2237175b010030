"""Every axis flip and unit conversion in rgbde lives here, and only here.

Convention (see ``docs/conventions.md``): camera axes are OpenCV's — x right,
y down, z forward; SI units everywhere (metres, seconds, radians inside maths);
event timestamps are integer microseconds. Files that use other units or the
OpenGL camera axes (y up, z backwards) are converted with these functions at the
I/O boundary.
"""

from __future__ import annotations

import numpy as np

#: diag(1, -1, -1, 1): maps OpenCV camera axes to OpenGL camera axes and back
#: (it is its own inverse).
CV_GL_FLIP = np.diag([1.0, -1.0, -1.0, 1.0])

MM_PER_M = 1000.0
US_PER_S = 1_000_000
US_PER_MS = 1000
#: The factor of ``t_us * S_PER_US``: seconds from microseconds by multiplication, as
#: the simulators have always computed it. It may differ from ``s_from_us(t_us)`` (a
#: division) in the last bit; the simulators keep it so that their output stays
#: bit-identical. New code uses ``s_from_us``.
S_PER_US = 1e-6


def flip_cv_gl(T):
    """Change the camera axes of a pose between OpenCV and OpenGL.

    ``T_glcam_x = S @ T_cvcam_x`` and ``T_cvcam_x = S @ T_glcam_x`` with
    ``S = diag(1, -1, -1, 1)``: the flip is an involution, so one function does
    both directions. Works on numpy arrays and torch tensors of shape (..., 4, 4).
    """
    S = _like(CV_GL_FLIP, T)
    return S @ T


def conjugate_cv_gl(T):
    """Express a rigid transform between two cameras in the other axis convention.

    A transform ``T_a_b`` between two camera frames, written in OpenCV axes for
    both cameras, becomes ``S @ T_a_b @ S`` in OpenGL axes (and back). Shape
    (..., 4, 4).
    """
    S = _like(CV_GL_FLIP, T)
    return S @ T @ S


def gl_projection_flip():
    """The y/z flip that turns OpenCV camera coordinates into OpenGL eye space.

    Returned as a (4, 4) float64 matrix; the renderer multiplies its view matrix
    by it so that the rest of rgbde never sees OpenGL axes.
    """
    return CV_GL_FLIP.copy()


def m_from_mm(x):
    """Millimetres -> metres (float64 for numpy inputs)."""
    return np.asarray(x, dtype=np.float64) / MM_PER_M


def mm_from_m(x):
    """Metres -> millimetres (float64)."""
    return np.asarray(x, dtype=np.float64) * MM_PER_M


def us_from_s(t_s):
    """Seconds -> integer microseconds (int64, rounded to nearest)."""
    return np.rint(np.asarray(t_s, dtype=np.float64) * US_PER_S).astype(np.int64)


def us_from_ns(t_ns):
    """Integer nanoseconds -> integer microseconds (int64, floor division)."""
    return np.asarray(t_ns, dtype=np.int64) // 1000


def ns_from_us(t_us):
    """Integer microseconds -> integer nanoseconds (int64; exact): the Kinect's IMU times, K4A_START_OFFSET_NS."""
    return np.asarray(t_us, dtype=np.int64) * 1000


def s_from_us(t_us):
    """Integer microseconds -> seconds (float64)."""
    return np.asarray(t_us, dtype=np.float64) / US_PER_S


def ms_from_us(t_us):
    """Microseconds -> milliseconds (float64; for people: labels, reports)."""
    return np.asarray(t_us, dtype=np.float64) / 1e3


def ms_from_s(t_s):
    """Seconds -> milliseconds (float64; durations and latencies in reports)."""
    return np.asarray(t_s, dtype=np.float64) * 1e3


def s_from_ms(t_ms):
    """Milliseconds -> seconds (float64)."""
    return np.asarray(t_ms, dtype=np.float64) / 1e3


def ratio_from_ppm(x):
    """Parts per million -> a dimensionless ratio (float64): a clock drift of 40 ppm -> 4e-5."""
    return np.asarray(x, dtype=np.float64) / 1e6


def rad_from_deg(x):
    """Degrees -> radians."""
    return np.deg2rad(np.asarray(x, dtype=np.float64))


def deg_from_rad(x):
    """Radians -> degrees."""
    return np.rad2deg(np.asarray(x, dtype=np.float64))


def _like(matrix: np.ndarray, ref):
    """``matrix`` as the array type, dtype and device of ``ref`` (numpy or torch)."""
    if isinstance(ref, np.ndarray):
        return matrix.astype(ref.dtype if ref.dtype.kind == "f" else np.float64)
    import torch

    if isinstance(ref, torch.Tensor):
        return torch.as_tensor(matrix, dtype=ref.dtype, device=ref.device)
    return matrix
