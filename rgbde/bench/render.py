"""How long one rendered frame takes, read-back included.

Times ``Renderer.render`` of the default duck (4,212 triangles) at the sizes the
pipeline uses: a DAVIS346 frame (346x260), a network crop (184x184, rendered
straight through the crop camera) and a 1280x720 colour frame, with and
without a background photo plane, each also with back-face culling off
(``Renderer(cull_closed=False)``: every triangle drawn, as rgbde did before it
culled closed meshes) in the same run. pyrender is timed on the same frames as a
peer when it is importable; it is not a dependency of rgbde.
"""

from __future__ import annotations

import importlib.util
import os
import time

import numpy as np

from rgbde.geometry import CameraModel, box_crop, flip_cv_gl, make_pose, matrix_from_rotvec
from rgbde.geometry.conventions import ms_from_s, rad_from_deg

#: DAVIS346-like event camera and 1280x720 colour camera (pinhole) [px].
EVENT_CAMERA = CameraModel(width=346, height=260, fx=300.0, fy=300.0, cx=172.5, cy=129.5)
RGB_CAMERA = CameraModel(width=1280, height=720, fx=610.0, fy=610.0, cx=639.5, cy=359.5)
#: Side [px] of the network input crop.
CROP_SIZE = 184
#: Object depth [m] and background plane depth [m] in the benchmark scene.
OBJECT_Z_M = 0.6
BACKGROUND_Z_M = 1.5


def bench_render(repeats: int = 50, warmup: int = 5) -> dict:
    """Median wall time per rendered frame [ms], read-back included.

    Args:
        repeats: timed frames per case. warmup: untimed frames first (shader
            compilation, uploads, framebuffer creation).

    Returns:
        ``{"gl_renderer": str, "gl_version": str, "triangles": int,
        "repeats": int, "rows": [{"case", "width", "height", "background",
        "median_ms", "p90_ms", "all_triangles_median_ms"}, ...], "peers": {"pyrender": {"available": bool,
        "reason" or "rows": ...}}}``.
    """
    from rgbde.assets import background_photo, default_object
    from rgbde.render import Background, Renderer

    duck = default_object()
    renderer = Renderer()
    unculled = Renderer(cull_closed=False)
    T = bench_pose()
    crop_camera = box_crop(RGB_CAMERA, T, duck.diameter_m).camera(RGB_CAMERA, CROP_SIZE)
    background = Background(background_photo("coffee"), BACKGROUND_Z_M)
    cases = [
        ("event frame", EVENT_CAMERA, None),
        ("network crop", crop_camera, None),
        ("rgb frame", RGB_CAMERA, None),
        ("event frame + background", EVENT_CAMERA, background),
        ("rgb frame + background", RGB_CAMERA, background),
    ]
    rows = []
    for name, camera, bg in cases:
        # Interleaved, so that load on a shared machine hits both alike.
        times, all_triangles = _time_interleaved(
            [lambda: renderer.render(duck.mesh, T, camera, background=bg),
             lambda: unculled.render(duck.mesh, T, camera, background=bg)], repeats, warmup)
        rows.append(_row(name, camera, bg is not None, times)
                    | {"all_triangles_median_ms": float(ms_from_s(np.median(all_triangles)))})
    unculled.release()
    return {
        "gl_renderer": renderer.gl_renderer,
        "gl_version": str(renderer.ctx.info["GL_VERSION"]),
        "triangles": duck.mesh.num_triangles,
        "repeats": int(repeats),
        "rows": rows,
        "peers": {"pyrender": _bench_pyrender(duck, T, [c for c in cases if c[2] is None], repeats, warmup)},
    }


def bench_pose() -> np.ndarray:
    """(4, 4) T_cam_obj of the benchmark: the duck upright (its +y up), turned 30 deg."""
    upright = matrix_from_rotvec([np.pi, 0.0, 0.0])  # object y up -> camera y down
    turn = matrix_from_rotvec([0.0, rad_from_deg(30.0), 0.0])
    return make_pose(turn @ upright, [0.0, 0.0, OBJECT_Z_M])


def _time(render, repeats: int, warmup: int) -> np.ndarray:
    """(repeats,) seconds per call of ``render``."""
    for _ in range(warmup):
        render()
    times = np.empty(repeats)
    for i in range(repeats):
        start = time.perf_counter()
        render()
        times[i] = time.perf_counter() - start
    return times


def _time_interleaved(renders, repeats: int, warmup: int) -> list[np.ndarray]:
    """(repeats,) seconds per call of each of ``renders``, called in turn."""
    for _ in range(warmup):
        for render in renders:
            render()
    times = np.empty((len(renders), repeats))
    for i in range(repeats):
        for k, render in enumerate(renders):
            start = time.perf_counter()
            render()
            times[k, i] = time.perf_counter() - start
    return list(times)


def _row(case: str, camera: CameraModel, background: bool, times_s: np.ndarray) -> dict:
    return {
        "case": case,
        "width": camera.width,
        "height": camera.height,
        "background": background,
        "median_ms": float(ms_from_s(np.median(times_s))),
        "p90_ms": float(ms_from_s(np.percentile(times_s, 90))),
    }


def _bench_pyrender(duck, T_cam_obj, cases, repeats: int, warmup: int) -> dict:
    """Time pyrender's offscreen renderer on the same frames, if it is installed."""
    if importlib.util.find_spec("pyrender") is None:
        return {"available": False, "reason": "pyrender is not installed"}
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    try:
        import pyrender
        import trimesh
        from PIL import Image

        visual = trimesh.visual.TextureVisuals(uv=duck.mesh.uv, image=Image.fromarray(duck.mesh.texture))
        tm = trimesh.Trimesh(duck.mesh.vertices, duck.mesh.faces, visual=visual, process=False)
        scene = pyrender.Scene(ambient_light=np.full(3, 0.5))
        # pyrender wants OpenGL camera axes: the object pose in the GL camera,
        # with the camera at the world origin.
        scene.add(pyrender.Mesh.from_trimesh(tm), pose=flip_cv_gl(T_cam_obj))
        rows = []
        for name, camera, _ in cases:
            cam = pyrender.IntrinsicsCamera(camera.fx, camera.fy, camera.cx, camera.cy, znear=0.01, zfar=20.0)
            node = scene.add(cam, pose=np.eye(4))
            offscreen = pyrender.OffscreenRenderer(camera.width, camera.height)
            times = _time(lambda: offscreen.render(scene), repeats, warmup)
            offscreen.delete()
            scene.remove_node(node)
            rows.append(_row(name, camera, False, times))
    except Exception as exc:  # a peer that fails is reported, not fatal to rgbde's numbers
        return {"available": False, "reason": f"pyrender failed: {type(exc).__name__}: {exc}"}
    return {"available": True, "rows": rows}
