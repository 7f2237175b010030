"""What sample generators share: the renderer, the object, the photos, the cameras.

One ``GenerationContext`` lives per process (per DataLoader worker); the
OpenGL renderer is created on first use so that a context can be built in a
parent process and pickled to workers without an EGL context in it.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from rgbde.assets import ObjectModel, background_photo, background_photos, canonical_ref, default_object, load_object
from rgbde.geometry import CameraModel
from rgbde.rig import default_event_camera, default_rgb_camera


class GenerationContext:
    """Lazily-built resources for sample generation.

    Attributes:
        object_model: the tracked object (``default_object()`` unless given).
        event_camera: camera the event samples are simulated through.
        rgb_camera: camera the RGB-D samples are rendered through.
        photo_names: names of the background photos, in a fixed order.

    ``renderer`` (an ``rgbde.render.Renderer``) and ``photos`` (list of
    (H, W, 3) uint8 arrays) are created on first access.
    """

    def __init__(self, object_model: ObjectModel | None = None, *, event_camera: CameraModel | None = None,
                 rgb_camera: CameraModel | None = None, photo_names: list[str] | None = None):
        self.object_model = object_model if object_model is not None else default_object()
        self.event_camera = event_camera if event_camera is not None else default_event_camera()
        self.rgb_camera = rgb_camera if rgb_camera is not None else default_rgb_camera()
        self.photo_names = list(photo_names) if photo_names is not None else background_photos()

    @cached_property
    def renderer(self):
        """The process's ``Renderer`` (EGL context created on first access)."""
        from rgbde.render import Renderer

        return Renderer()

    @cached_property
    def photos(self) -> list[np.ndarray]:
        """Background photos, (H, W, 3) uint8 each, in ``photo_names`` order (read-only)."""
        out = []
        for name in self.photo_names:
            image = background_photo(name)
            image.setflags(write=False)
            out.append(image)
        return out

    @property
    def mesh(self):
        """The object's mesh (object frame, metres)."""
        return self.object_model.mesh

    def __getstate__(self):
        # Drop the GL renderer (not picklable); workers build their own.
        state = dict(self.__dict__)
        state.pop("renderer", None)
        return state


_CONTEXTS: dict[str, GenerationContext] = {}


def context_for(object_ref: str | None = None) -> GenerationContext:
    """The per-process context of one object (``rgbde.assets.load_object`` ref) and the default rig.

    Created once per object and process: a DataLoader worker given only the
    ref (a sample maker pickles the ref, not the context) builds the same object.
    """
    key = canonical_ref(object_ref)
    obj = load_object(key)
    if key not in _CONTEXTS or _CONTEXTS[key].object_model is not obj:  # new, or its object.json rewritten
        _CONTEXTS[key] = GenerationContext(obj)
    return _CONTEXTS[key]


def default_context() -> GenerationContext:
    """A per-process context for the default object and rig (created once)."""
    return context_for(None)
