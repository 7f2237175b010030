"""Embedded assets: the metric default object and the offline background photos."""

from __future__ import annotations

import json
from importlib import resources

import numpy as np
import pytest

from rgbde import assets
from rgbde.errors import InputError

DUCK_DIR = resources.files("rgbde.assets") / "objects" / "duck"


def test_default_object_is_a_centred_018_m_duck():
    duck = assets.default_object()
    assert duck.name == "duck"
    assert duck.mesh.diameter == pytest.approx(0.18, abs=1e-6)
    assert duck.diameter_m == pytest.approx(0.18, abs=1e-6)
    v = duck.mesh.vertices.astype(np.float64)
    np.testing.assert_allclose((v.min(axis=0) + v.max(axis=0)) / 2.0, 0.0, atol=1e-7)
    np.testing.assert_allclose(duck.extents_m, duck.mesh.extents, atol=1e-6)
    assert duck.mesh.num_triangles == 4212
    assert duck.mesh.texture is not None and duck.mesh.texture.shape == (512, 512, 3)
    assert duck.mesh.uv is not None


def test_default_object_is_cached():
    assert assets.default_object() is assets.default_object()


def test_object_json_agrees_with_the_mesh_it_describes():
    info = json.loads((DUCK_DIR / "object.json").read_text())
    with resources.as_file(DUCK_DIR / info["mesh"]) as path:
        fresh = assets.normalisation(path, 0.18)
    assert info["scale"] == pytest.approx(fresh["scale"], rel=1e-9)
    np.testing.assert_allclose(info["offset"], fresh["offset"], atol=1e-9)
    assert info["diameter_m"] == pytest.approx(fresh["diameter_m"], abs=1e-8)
    np.testing.assert_allclose(info["extents_m"], fresh["extents_m"], atol=1e-8)
    assert info["num_triangles"] == fresh["num_triangles"] == 4212
    assert info["licence"] == "zlib"
    assert (resources.files("rgbde.assets") / info["licence_file"]).is_file()


def test_unknown_object_raises():
    with pytest.raises(InputError, match="teapot"):
        assets.load_object("teapot")
    assert "duck" in assets.object_names()


@pytest.mark.parametrize("name", assets.background_photos())
def test_every_background_photo_loads_as_rgb_uint8(name):
    photo = assets.background_photo(name)
    assert photo.ndim == 3 and photo.shape[2] == 3 and photo.dtype == np.uint8
    assert min(photo.shape[:2]) >= 100
    assert photo.std() > 0


def test_background_photo_by_index_and_errors():
    names = assets.background_photos()
    assert len(names) >= 10
    np.testing.assert_array_equal(assets.background_photo(1), assets.background_photo(names[1]))
    a = assets.background_photo(0)
    a[:] = 0  # a fresh copy: editing it leaves the next call untouched
    assert assets.background_photo(0).any()
    with pytest.raises(InputError, match="name_or_index"):
        assets.background_photo(len(names))
    with pytest.raises(InputError, match="name_or_index"):
        assets.background_photo("no_such_photo")
