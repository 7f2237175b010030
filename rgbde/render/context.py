"""The one headless OpenGL context of this process (Mesa/NVIDIA EGL, no display).

Creating an EGL context costs tens of milliseconds and GPU objects belong to the
context that made them, so every renderer in a process shares one context. A
forked child (e.g. a data-loader worker) cannot use its parent's context, so the
cache is keyed by process id and a child makes its own.

The context is not thread-safe: use it from the thread that created it.
"""

from __future__ import annotations

import os

from rgbde.errors import RendererUnavailable

#: What to install on Debian/Ubuntu when no EGL context can be created.
APT_LINE = "apt-get install -y libegl1 libegl-mesa0 libgl1-mesa-dri"

#: The renderer's shaders need OpenGL 3.3 core.
REQUIRED_GL_VERSION = 330

_cache: dict[int, object] = {}


def get_context():
    """The process's moderngl standalone EGL context, created on first use.

    Returns:
        a ``moderngl.Context`` (OpenGL >= 3.3), the same object on every call
        within one process.

    Raises:
        RendererUnavailable: no EGL context could be created (libEGL or the Mesa
            drivers missing, no usable GPU/llvmpipe); the message gives the apt
            line and the original error.
    """
    pid = os.getpid()
    ctx = _cache.get(pid)
    if ctx is None:
        ctx = _create()
        _cache.clear()  # a parent's context is unusable after fork; drop it
        _cache[pid] = ctx
    return ctx


def _create():
    """Create a standalone EGL context or raise ``RendererUnavailable``."""
    try:
        import moderngl

        return moderngl.create_context(standalone=True, backend="egl", require=REQUIRED_GL_VERSION)
    except Exception as exc:  # moderngl raises bare Exception for EGL failures
        raise RendererUnavailable(
            "could not create a headless OpenGL (EGL) context; on Debian/Ubuntu install the "
            f"EGL and Mesa drivers with `{APT_LINE}`. Original error: {type(exc).__name__}: {exc}"
        ) from exc
