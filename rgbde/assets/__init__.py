"""Files shipped with rgbde: the default tracked object and background photos.

Objects (``rgbde.assets.object_model``): embedded ones live in
``objects/<name>/``, the mesh files as they were copied from their source plus
``object.json`` describing provenance, licence and how the raw mesh becomes a
metric object (vertices ``(v + offset) * scale``, so the bounding box is
centred on the object origin and the largest vertex-to-vertex distance is
``diameter_m``); a user's own object is any folder with such a description
(``rgbde object init``). See ``README.md`` next to this file.

Background photos are scikit-image's bundled sample images (no download).
"""

from __future__ import annotations

import numpy as np

from rgbde.assets.object_model import (
    DEFAULT_OBJECT,
    ObjectModel,
    canonical_ref,
    default_object,
    load_object,
    normalisation,
    object_names,
    write_object_description,
)
from rgbde.errors import InputError

__all__ = ["DEFAULT_OBJECT", "ObjectModel", "background_photo", "background_photos", "canonical_ref",
           "default_object", "load_object", "normalisation", "object_names", "write_object_description"]

# Photos from skimage.data that ship inside the scikit-image wheel (no pooch
# download); greyscale ones are repeated to 3 channels. ``moon`` and ``page``
# are left out: their docstrings state no licence. Sources: README.md.
_PHOTOS: dict[str, tuple[str, int | None]] = {
    # name: (skimage.data function, index into its tuple result or None)
    "astronaut": ("astronaut", None),
    "chelsea": ("chelsea", None),
    "coffee": ("coffee", None),
    "rocket": ("rocket", None),
    "motorcycle_left": ("stereo_motorcycle", 0),
    "motorcycle_right": ("stereo_motorcycle", 1),
    "hubble_deep_field": ("hubble_deep_field", None),
    "immunohistochemistry": ("immunohistochemistry", None),
    "retina": ("retina", None),
    "brick": ("brick", None),
    "grass": ("grass", None),
    "gravel": ("gravel", None),
    "camera": ("camera", None),
    "coins": ("coins", None),
    "clock": ("clock", None),
    "cell": ("cell", None),
    "text": ("text", None),
}


def background_photos() -> list[str]:
    """Names of the bundled background photos, in a fixed order."""
    return list(_PHOTOS)


def background_photo(name_or_index: str | int) -> np.ndarray:
    """One background photo as an (H, W, 3) uint8 RGB array (a fresh copy).

    Args:
        name_or_index: a name from ``background_photos()`` or its index.
    """
    names = background_photos()
    if isinstance(name_or_index, (int, np.integer)):
        if not 0 <= name_or_index < len(names):
            raise InputError("name_or_index", f"photo index {name_or_index} out of range [0, {len(names)})")
        name = names[int(name_or_index)]
    else:
        name = str(name_or_index)
        if name not in _PHOTOS:
            raise InputError("name_or_index", f"unknown photo {name!r}; available: {names}")
    return _rgb_uint8(_load_photo(name))


def _load_photo(name: str) -> np.ndarray:
    import skimage.data

    function, index = _PHOTOS[name]
    image = getattr(skimage.data, function)()
    return image if index is None else image[index]


def _rgb_uint8(image: np.ndarray) -> np.ndarray:
    """(H, W) or (H, W, 3|4) uint8 -> (H, W, 3) uint8 copy."""
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise InputError("photo", f"expected uint8 pixels, got {image.dtype}")
    if image.ndim == 2:
        return np.repeat(image[:, :, None], 3, axis=2)
    return np.array(image[:, :, :3], copy=True)
