"""Headless OpenGL rendering of textured meshes: RGB, metric depth and mask.

Poses and cameras are rgbde's (OpenCV axes, pixel centres at integers); the
OpenGL side stays inside ``rgbde.render.renderer``.
"""

from rgbde.render.context import APT_LINE, get_context
from rgbde.render.mesh import Mesh, load_mesh, make_mesh, smooth_normals
from rgbde.render.renderer import (
    DEFAULT_ALBEDO,
    HEADLIGHT,
    RENDERING_VERSION,
    Background,
    GpuMesh,
    Renderer,
    RenderResult,
    gl_projection,
)

__all__ = [
    "APT_LINE",
    "DEFAULT_ALBEDO",
    "HEADLIGHT",
    "RENDERING_VERSION",
    "Background",
    "GpuMesh",
    "Mesh",
    "RenderResult",
    "Renderer",
    "get_context",
    "gl_projection",
    "load_mesh",
    "make_mesh",
    "smooth_normals",
]
