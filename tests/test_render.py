"""Renderer against analytic truth: depth, silhouettes, projection, shading, crops."""

from __future__ import annotations

import numpy as np
import pytest

from rgbde.errors import InputError, RendererUnavailable
from rgbde.geometry import CameraModel, CropWindow, crop_resize, make_pose, matrix_from_rotvec
from rgbde.render import Background, Renderer, load_mesh, make_mesh
from rgbde.render import context as context_module

CAMERA = CameraModel(width=200, height=150, fx=210.0, fy=205.0, cx=97.3, cy=76.6)


@pytest.fixture(scope="module")
def renderer():
    try:
        r = Renderer()
    except RendererUnavailable as exc:
        pytest.skip(str(exc))
    yield r
    r.release()


def square(side_m: float, *, facing_camera: bool = True, colors=None, texture=None) -> "Mesh":
    """A square of ``side_m`` in the object's z = 0 plane, centred on the origin.

    Its winding gives the normal -z (toward a camera looking along +z at an
    unrotated object) when ``facing_camera``. UV (0, 0) is at (-x, +y): with an
    unrotated pose that is the bottom-left of the image, as OBJ's v-up expects.
    """
    h = side_m / 2.0
    vertices = np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])
    faces = np.array([[0, 2, 1], [0, 3, 2]]) if facing_camera else np.array([[0, 1, 2], [0, 2, 3]])
    uv = np.array([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]])
    if colors is not None:
        colors = np.tile(np.asarray(colors, dtype=np.float64), (4, 1))
    return make_mesh(vertices, faces, uv=uv, colors=colors, texture=texture)


def corners(side_m: float) -> np.ndarray:
    h = side_m / 2.0
    return np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])


def tilted_pose() -> np.ndarray:
    return make_pose(matrix_from_rotvec([0.5, -0.35, 0.2]), [0.03, -0.02, 0.9])


def ray_plane_depth(camera: CameraModel, T_cam_obj: np.ndarray) -> np.ndarray:
    """(H, W) z of the object's z = 0 plane along each pixel's ray."""
    grid = camera.pixel_grid()
    rays = np.stack(
        [(grid[..., 0] - camera.cx) / camera.fx, (grid[..., 1] - camera.cy) / camera.fy, np.ones(grid.shape[:2])],
        axis=-1,
    )
    normal = T_cam_obj[:3, 2]
    point = T_cam_obj[:3, 3]
    return (normal @ point) / (rays @ normal)


def polygon_area(points: np.ndarray) -> float:
    x, y = points[:, 0], points[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def transform(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ T[:3, :3].T + T[:3, 3]


# ----------------------------------------------------------------- geometry


def test_depth_of_fronto_parallel_square_is_its_z(renderer):
    T = make_pose(np.eye(3), [0.01, -0.02, 0.8])
    out = renderer.render(square(0.3), T, CAMERA)
    assert out.rgb.shape == (150, 200, 3) and out.rgb.dtype == np.uint8
    assert out.depth.shape == (150, 200) and out.depth.dtype == np.float32
    assert out.mask.dtype == np.bool_ and out.mask.any()
    assert np.abs(out.depth[out.mask] - 0.8).max() < 1e-3
    assert np.all(out.depth[~out.mask] == 0)


def test_depth_of_tilted_square_matches_ray_plane_intersection(renderer):
    T = tilted_pose()
    out = renderer.render(square(0.4), T, CAMERA)
    truth = ray_plane_depth(CAMERA, T)
    assert out.mask.sum() > 1000
    assert np.abs(out.depth[out.mask] - truth[out.mask]).max() < 1e-3


def test_silhouette_area_matches_projected_polygon(renderer):
    T = tilted_pose()
    out = renderer.render(square(0.4), T, CAMERA)
    area = polygon_area(CAMERA.project(transform(T, corners(0.4))))
    assert out.mask.sum() == pytest.approx(area, rel=0.02)


SHIFTS = [(0.0, 0.0)] + [tuple(s) for s in np.random.default_rng(7).uniform(-0.05, 0.05, (7, 2))]


@pytest.mark.parametrize("shift", SHIFTS)
def test_points_land_where_camera_project_puts_them(renderer, shift):
    T = make_pose(np.eye(3), [shift[0], shift[1], 1.1])
    out = renderer.render(square(0.2), T, CAMERA)
    v, u = np.nonzero(out.mask)
    # At constant depth the projection is affine, so the centre projects to the
    # silhouette's centroid.
    centre = CAMERA.project(T[:3, 3])
    assert np.hypot(u.mean() - centre[0], v.mean() - centre[1]) < 0.5
    # Pixel (u, v) is drawn iff its centre lies inside: the first and last
    # columns/rows pin down the half-pixel convention.
    (u0, v0), (u1, v1) = CAMERA.project(transform(T, corners(0.2)[[0, 2]]))
    assert (u.min(), u.max()) == (np.ceil(u0), np.ceil(u1) - 1)
    assert (v.min(), v.max()) == (np.ceil(v0), np.ceil(v1) - 1)


def test_object_beyond_far_plane_is_not_drawn(renderer):
    T = make_pose(np.eye(3), [0.0, 0.0, renderer.far_m + 1.0])
    out = renderer.render(square(10.0), T, CAMERA)
    assert not out.mask.any() and np.all(out.depth == 0)


# ------------------------------------------------------------------ shading


def test_full_ambient_shows_vertex_colour_albedo(renderer):
    T = tilted_pose()
    out = renderer.render(square(0.4, colors=(0.2, 0.6, 1.0)), T, CAMERA, ambient_ratio=1.0, light_dir=(1, 0, 0))
    assert np.abs(out.rgb[out.mask].astype(int) - [51, 153, 255]).max() <= 1


def test_texture_is_sampled_upright(renderer):
    # Quadrants: top-left red, top-right green, bottom-left blue, bottom-right white.
    texture = np.zeros((64, 64, 3), dtype=np.uint8)
    texture[:32, :32] = (255, 0, 0)
    texture[:32, 32:] = (0, 255, 0)
    texture[32:, :32] = (0, 0, 255)
    texture[32:, 32:] = (255, 255, 255)
    T = make_pose(np.eye(3), [0.0, 0.0, 1.0])
    out = renderer.render(square(0.3, texture=texture), T, CAMERA, ambient_ratio=1.0)
    (u0, v0), (u1, v1) = CAMERA.project(transform(T, corners(0.3)[[0, 2]]))
    at = lambda fu, fv: out.rgb[int(v0 + fv * (v1 - v0)), int(u0 + fu * (u1 - u0))].tolist()  # noqa: E731
    assert at(0.25, 0.25) == [255, 0, 0]
    assert at(0.75, 0.25) == [0, 255, 0]
    assert at(0.25, 0.75) == [0, 0, 255]
    assert at(0.75, 0.75) == [255, 255, 255]


def test_uniform_texture_under_full_ambient_is_exact(renderer):
    texture = np.full((8, 8, 3), (40, 120, 200), dtype=np.uint8)
    out = renderer.render(square(0.4, texture=texture), tilted_pose(), CAMERA, ambient_ratio=1.0)
    assert np.abs(out.rgb[out.mask].astype(int) - [40, 120, 200]).max() <= 1


def test_untextured_uncoloured_mesh_is_default_grey(renderer):
    from rgbde.render import DEFAULT_ALBEDO

    out = renderer.render(square(0.4), tilted_pose(), CAMERA, ambient_ratio=1.0)
    assert np.abs(out.rgb[out.mask].astype(int) - round(255 * DEFAULT_ALBEDO)).max() <= 1


@pytest.mark.parametrize("angle_deg, factor", [(0.0, 1.0), (60.0, 0.5), (120.0, 0.0)])
def test_lambert_follows_cosine_of_light_angle(renderer, angle_deg, factor):
    T = make_pose(np.eye(3), [0.0, 0.0, 1.0])  # normal -z, toward the camera
    a = np.deg2rad(angle_deg)
    light = (np.sin(a), 0.0, -np.cos(a))
    out = renderer.render(square(0.4, colors=(0.8, 0.8, 0.8)), T, CAMERA, ambient_ratio=0.0, light_dir=light)
    assert np.abs(out.rgb[out.mask].astype(float) - 204 * factor).max() <= 2


def test_ambient_ratio_mixes_exactly(renderer):
    T = make_pose(np.eye(3), [0.0, 0.0, 1.0])
    light = (np.sin(np.deg2rad(60.0)), 0.0, -np.cos(np.deg2rad(60.0)))
    out = renderer.render(square(0.4, colors=(0.8, 0.8, 0.8)), T, CAMERA, ambient_ratio=0.25, light_dir=light)
    assert np.abs(out.rgb[out.mask].astype(float) - 204 * (0.25 + 0.75 * 0.5)).max() <= 2


def test_lighting_is_two_sided(renderer):
    T = tilted_pose()
    kw = dict(ambient_ratio=0.0, light_dir=(0.2, -0.1, -1.0))
    front = renderer.render(square(0.4, colors=(0.8, 0.8, 0.8)), T, CAMERA, **kw)
    back = renderer.render(square(0.4, facing_camera=False, colors=(0.8, 0.8, 0.8)), T, CAMERA, **kw)
    assert front.rgb[front.mask].mean() > 100
    np.testing.assert_array_equal(front.mask, back.mask)
    assert np.abs(front.rgb.astype(int) - back.rgb.astype(int)).max() <= 1


def test_bad_arguments_raise(renderer):
    T = tilted_pose()
    with pytest.raises(InputError, match="ambient_ratio"):
        renderer.render(square(0.4), T, CAMERA, ambient_ratio=1.5)
    with pytest.raises(InputError, match="light_dir"):
        renderer.render(square(0.4), T, CAMERA, light_dir=(0, 0, 0))
    with pytest.raises(InputError, match="background.distance_m"):
        renderer.render(square(0.4), T, CAMERA, background=Background(np.zeros((4, 4, 3), np.uint8), 100.0))


def test_inputs_are_not_mutated(renderer):
    T = tilted_pose()
    T_before = T.copy()
    renderer.render(square(0.4), T, CAMERA, light_dir=np.array([0.0, 0.0, -2.0]))
    np.testing.assert_array_equal(T, T_before)


# --------------------------------------------------------------- background


def test_background_fills_depth_and_stays_out_of_mask(renderer):
    photo = np.zeros((90, 120, 3), dtype=np.uint8)
    photo[:45] = (250, 10, 10)  # top half red
    photo[45:] = (10, 10, 250)  # bottom half blue
    T = make_pose(np.eye(3), [0.0, 0.0, 0.8])
    bg = Background(photo, 2.0)
    out = renderer.render(square(0.2, colors=(0.0, 1.0, 0.0)), T, CAMERA, background=bg, ambient_ratio=1.0)
    alone = renderer.render(square(0.2, colors=(0.0, 1.0, 0.0)), T, CAMERA, ambient_ratio=1.0)
    np.testing.assert_array_equal(out.mask, alone.mask)
    assert np.all(out.depth[~out.mask] == np.float32(2.0))
    assert np.abs(out.depth[out.mask] - 0.8).max() < 1e-3
    assert out.rgb[0, 0].tolist() == [250, 10, 10] and out.rgb[-1, -1].tolist() == [10, 10, 250]
    assert out.rgb[out.mask].tolist()[0] == [0, 255, 0]


def test_background_hides_objects_behind_it(renderer):
    T = make_pose(np.eye(3), [0.0, 0.0, 3.0])
    bg = Background(np.full((4, 4, 3), 77, dtype=np.uint8), 2.0)
    out = renderer.render(square(0.5), T, CAMERA, background=bg)
    assert not out.mask.any()
    assert np.all(out.depth == np.float32(2.0)) and np.all(out.rgb == 77)


# -------------------------------------------------------------------- crops


def test_render_crop_equals_crop_of_full_render(renderer):
    texture = (np.random.default_rng(0).random((32, 32, 3)) * 255).astype(np.uint8)
    mesh = square(0.4, texture=texture)
    T = tilted_pose()
    out_size = 64
    window = CropWindow(left=71 - 0.5, top=40 - 0.5, side=float(out_size))  # pixel-aligned
    full = renderer.render(mesh, T, CAMERA, ambient_ratio=0.3)
    crop = renderer.render_crop(mesh, T, CAMERA, window, out_size, ambient_ratio=0.3)
    rgb = crop_resize(full.rgb, window, out_size, interpolation="nearest")
    depth = crop_resize(full.depth, window, out_size, interpolation="nearest")
    mask = crop_resize(full.mask, window, out_size, interpolation="nearest")
    assert crop.rgb.shape == (out_size, out_size, 3)
    assert crop.mask.sum() > 0.3 * out_size**2
    assert np.mean(crop.mask == mask) > 0.99
    assert np.mean(np.all(np.abs(crop.rgb.astype(int) - rgb) <= 1, axis=-1)) > 0.99
    both = (crop.depth > 0) & (depth > 0)
    assert np.abs(crop.depth[both] - depth[both]).max() < 1e-3


# ---------------------------------------------------------------- resources


def test_meshes_are_uploaded_once(renderer):
    mesh = square(0.1)
    assert renderer.upload(mesh) is renderer.upload(mesh)
    gpu = renderer.upload(mesh)
    a = renderer.render(gpu, tilted_pose(), CAMERA)
    b = renderer.render(mesh, tilted_pose(), CAMERA)
    np.testing.assert_array_equal(a.rgb, b.rgb)


def test_context_is_shared(renderer):
    assert context_module.get_context() is renderer.ctx is context_module.get_context()


def test_missing_egl_names_the_apt_line(monkeypatch):
    import moderngl

    def fail(**kwargs):
        raise Exception("libEGL.so.1: cannot open shared object file")

    monkeypatch.setattr(moderngl, "create_context", fail)
    with pytest.raises(RendererUnavailable) as info:
        context_module._create()
    assert "apt-get install -y libegl1 libegl-mesa0 libgl1-mesa-dri" in str(info.value)
    assert "libEGL.so.1" in str(info.value)


# ------------------------------------------------------------------- meshes


def test_default_duck_renders_plausibly(renderer):
    from rgbde.assets import default_object

    duck = default_object()
    camera = CameraModel(width=346, height=260, fx=300.0, fy=300.0, cx=172.5, cy=129.5)
    T = make_pose(matrix_from_rotvec([np.pi, 0.0, 0.0]), [0.0, 0.0, 0.5])  # y up -> image up
    out = renderer.render(duck.mesh, T, camera)
    diameter_px = duck.diameter_m * camera.fx / 0.5
    assert 0.15 * diameter_px**2 < out.mask.sum() < 0.8 * diameter_px**2
    z = out.depth[out.mask]
    assert z.min() > 0.5 - duck.diameter_m / 2 and z.max() < 0.5 + duck.diameter_m / 2
    r, g, b = out.rgb[out.mask].astype(float).mean(axis=0)
    assert r > 100 and g > 100 and b < 0.5 * g  # a yellow duck, not a blank frame


def test_load_mesh_missing_file_names_it(tmp_path):
    path = tmp_path / "no_such_mesh.obj"
    with pytest.raises(InputError, match="no_such_mesh.obj"):
        load_mesh(path)


def test_load_mesh_without_faces_raises(tmp_path):
    path = tmp_path / "points.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(InputError, match="points.obj"):
        load_mesh(path)


def test_load_mesh_applies_offset_then_scale_and_keeps_vertex_colours(tmp_path):
    import trimesh

    vertices = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]])
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    colors = np.array([[255, 0, 0, 255], [0, 255, 0, 255], [0, 0, 255, 255], [255, 255, 255, 255]], dtype=np.uint8)
    path = tmp_path / "tetra.ply"
    trimesh.Trimesh(vertices, faces, vertex_colors=colors, process=False).export(path)
    mesh = load_mesh(path, scale=0.5, offset=(-1.0, 0.0, 0.0))
    np.testing.assert_allclose(mesh.vertices, (vertices + [-1.0, 0.0, 0.0]) * 0.5, atol=1e-7)
    np.testing.assert_allclose(mesh.colors, colors[:, :3] / 255.0, atol=1e-7)
    assert mesh.faces.dtype == np.uint32 and mesh.uv is None and mesh.texture is None
    assert mesh.diameter == pytest.approx(np.sqrt(2.0))
    np.testing.assert_allclose(mesh.extents, [1.0, 1.0, 1.0])
    # Counter-clockwise winding seen from outside gives outward normals.
    outward = mesh.vertices - mesh.vertices.mean(axis=0)
    assert np.all(np.sum(mesh.normals * outward, axis=1) > 0)


def test_mesh_diameter_of_flat_and_solid_shapes():
    assert square(0.3).diameter == pytest.approx(0.3 * np.sqrt(2.0))
    cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    grid = np.concatenate([cube, np.random.default_rng(1).random((200, 3))])
    mesh = make_mesh(grid, np.array([[0, 1, 2]]))
    assert mesh.diameter == pytest.approx(np.sqrt(3.0))


def test_mesh_arrays_are_read_only_copies():
    vertices = corners(0.2)
    mesh = make_mesh(vertices, np.array([[0, 2, 1], [0, 3, 2]]))
    vertices[0, 0] = 99.0
    assert mesh.vertices[0, 0] != 99.0
    with pytest.raises(ValueError):
        mesh.vertices[0, 0] = 1.0


# ---------------------------------------------------------- back-face culling


def cube(side_m: float, *, outward: bool = True) -> "Mesh":
    """A cube of ``side_m`` centred on the origin, 24 vertices (split per face, as OBJ seams do)."""
    h = side_m / 2.0
    vertices, faces = [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            u, v = [a for a in range(3) if a != axis]
            quad = []
            for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = np.zeros(3)
                p[axis], p[u], p[v] = sign * h, a * h, b * h
                quad.append(p)
            quad = np.array(quad)
            k = len(vertices)
            tri = [[k, k + 1, k + 2], [k, k + 2, k + 3]]
            normal = np.cross(quad[1] - quad[0], quad[2] - quad[0])
            if (normal[axis] * sign > 0) != outward:
                tri = [t[::-1] for t in tri]
            vertices.extend(quad)
            faces.extend(tri)
    return make_mesh(np.array(vertices), np.array(faces))


def test_closedness_of_solids_and_open_surfaces():
    from rgbde.assets import default_object

    assert cube(0.1).is_closed
    assert default_object().mesh.is_closed  # closed once its texture-seam vertices merge
    assert not cube(0.1, outward=False).is_closed  # a solid, but wound inward
    assert not square(0.1).is_closed
    open_box = cube(0.1)
    assert not make_mesh(open_box.vertices, open_box.faces[:-2]).is_closed  # one side missing
    centre, radius = cube(0.1).bounding_sphere
    np.testing.assert_allclose(centre, 0.0, atol=1e-7)
    assert radius == pytest.approx(0.05 * np.sqrt(3), rel=1e-6)


def test_culling_closed_meshes_keeps_the_image(renderer):
    """Culled and unculled renders of the duck agree but for seam pixels at the silhouette."""
    from rgbde.assets import default_object

    duck = default_object().mesh
    plain = Renderer(cull_closed=False)
    rng = np.random.default_rng(3)
    differing = []
    for _ in range(40):
        T = make_pose(matrix_from_rotvec(rng.normal(size=3)), [0.0, 0.0, rng.uniform(0.45, 0.8)])
        a, b = renderer.render(duck, T, CAMERA), plain.render(duck, T, CAMERA)
        diff = (np.abs(a.rgb.astype(int) - b.rgb.astype(int)).max(axis=2) > 1) | (a.mask != b.mask)
        differing.append(int(diff.sum()))
        assert a.mask.sum() > 500
    plain.release()
    assert max(differing) <= 4  # pixels of ~2,000 on the object
    assert sum(differing) <= 20


def test_camera_inside_a_closed_mesh_sees_its_walls(renderer):
    """A closed mesh cut by the near plane is drawn whole: culling would leave the view empty."""
    T = make_pose(np.eye(3), [0.0, 0.0, 0.0])  # camera at the cube's centre
    out = renderer.render(cube(1.0), T, CAMERA)
    assert out.mask.all()
    np.testing.assert_allclose(out.depth[CAMERA.height // 2, CAMERA.width // 2], 0.5, atol=1e-3)
    # From outside, the same cube is culled and still shows its front face at the right depth.
    T = make_pose(np.eye(3), [0.0, 0.0, 2.0])
    out = renderer.render(cube(1.0), T, CAMERA)
    assert renderer._culls(renderer.upload(cube(1.0)), T) is True
    np.testing.assert_allclose(out.depth[out.mask].min(), 1.5, atol=1e-3)


def test_back_faces_of_closed_meshes_are_skipped(renderer):
    """A square that faces away, marked closed, disappears; unmarked (an open surface) it is drawn."""
    T = make_pose(np.eye(3), [0.0, 0.0, 1.0])
    away = square(0.4, facing_camera=False)
    assert renderer.render(away, T, CAMERA).mask.sum() > 1000
    marked = square(0.4, facing_camera=False)
    marked.__dict__["is_closed"] = True  # as if it bounded a solid: its outside faces away
    assert renderer.render(marked, T, CAMERA).mask.sum() == 0
    facing = square(0.4)
    facing.__dict__["is_closed"] = True
    assert renderer.render(facing, T, CAMERA).mask.sum() > 1000


def test_mirrored_pose_of_a_closed_mesh_is_drawn_whole(renderer):
    """A reflection flips the winding on screen; culling then would hide the visible side."""
    mirror = make_pose(np.diag([-1.0, 1.0, 1.0]) @ matrix_from_rotvec([0.3, 0.5, 0.1]), [0.0, 0.0, 2.0])
    box = cube(0.6)
    assert not renderer._culls(renderer.upload(box), mirror)
    out = renderer.render(box, mirror, CAMERA)
    plain = Renderer(cull_closed=False)
    reference = plain.render(box, mirror, CAMERA)
    plain.release()
    assert out.mask.sum() > 1000
    # Culled, the near faces would vanish and the far walls show through: depth tells them apart.
    np.testing.assert_allclose(out.depth, reference.depth, atol=1e-4)


def test_culling_can_be_switched_off(renderer):
    """``cull_closed=False`` draws a closed mesh's back faces too."""
    T = make_pose(np.eye(3), [0.0, 0.0, 1.0])
    marked = square(0.4, facing_camera=False)
    marked.__dict__["is_closed"] = True
    plain = Renderer(cull_closed=False)
    assert not plain._culls(plain.upload(marked), T)
    assert plain.render(marked, T, CAMERA).mask.sum() > 1000
    plain.release()
