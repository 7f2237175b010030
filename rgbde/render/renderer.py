"""Rasterise meshes into RGB, metric depth and an object mask with OpenGL.

Convention: poses are ``T_cam_obj`` in OpenCV camera axes (x right, y down,
z forward) and metres; images are returned with row 0 at the top, and pixel
``(u, v)`` is centred at continuous position ``(u, v)``, so a 3D point lands in
the render exactly where ``CameraModel.project`` puts it. The only OpenGL axes
in rgbde live in this module, and they come from
``rgbde.geometry.conventions.flip_cv_gl``.

Projection: the pinhole part of the camera (fx, fy, cx, cy, width, height) is
used and lens distortion is ignored; to get a distorted image, render the
pinhole camera and remap it (e.g. with ``cv2.remap``). Depth is the metric
camera z [m] of the visible surface, written from the shader, not the
non-linear z-buffer; 0 where nothing is drawn or the surface lies outside
``[near_m, far_m]``.

Shading (Lambertian, no specular)::

    colour = albedo * (ambient_ratio + (1 - ambient_ratio) * max(0, n . l))

where ``l`` is ``light_dir`` (camera frame, pointing from the surface toward
the light) and the albedo comes from the texture (sampled at the UVs), else the
vertex colours, else ``DEFAULT_ALBEDO`` grey. Lighting is two-sided: a triangle
seen from its back (clockwise on screen) is lit with its normal reversed, so
open meshes such as planes shade the same from either side.

Back faces of closed meshes (``Mesh.is_closed``: a solid with outward winding)
are culled, as pyrender and most engines do: they are never visible from
outside, and with llvmpipe the per-triangle work dominates a frame, so
culling halves its cost. Where back faces would win the depth test against
the front faces they meet at the silhouette (a one-pixel seam at grazing
angles) the culled image shows the front surface or the background instead.
A closed mesh that reaches in front of the near plane is drawn without
culling, so a camera inside or cutting into it still sees the inner walls;
so is one under a mirroring transform (negative determinant), which turns
its outside clockwise on screen.
"""

from __future__ import annotations

import weakref
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rgbde.errors import InputError, check_shape
from rgbde.geometry.camera import CameraModel
from rgbde.geometry.conventions import flip_cv_gl
from rgbde.geometry.crop import CropWindow
from rgbde.render.context import get_context
from rgbde.render.mesh import Mesh

#: What the renderer draws, for datasets to record (bump it when images change):
#: 1: every triangle drawn; 2: back faces of closed meshes culled.
RENDERING_VERSION = 2

#: Albedo (grey level in [0, 1]) of meshes with neither texture nor vertex colours.
DEFAULT_ALBEDO = 0.8

#: Default light: a headlight. It points from the surface toward the camera,
#: i.e. along -z in OpenCV camera axes.
HEADLIGHT = (0.0, 0.0, -1.0)

_MESH_VERTEX_SHADER = """
#version 330
uniform mat4 u_clip_obj;      // OpenGL clip space from object frame
uniform mat4 u_cam_obj;       // T_cam_obj, OpenCV camera axes
uniform mat3 u_normal_cam_obj;
in vec3 in_position;
in vec3 in_normal;
in vec2 in_uv;
in vec3 in_color;
out vec3 v_normal_cam;
out vec2 v_uv;
out vec3 v_color;
out float v_z_cam;
void main() {
    // Eye z is affine in the vertex position, so perspective-correct
    // interpolation of it is exact: this is the metric depth.
    v_z_cam = (u_cam_obj * vec4(in_position, 1.0)).z;
    v_normal_cam = u_normal_cam_obj * in_normal;
    v_uv = in_uv;
    v_color = in_color;
    gl_Position = u_clip_obj * vec4(in_position, 1.0);
}
"""

_MESH_FRAGMENT_SHADER = """
#version 330
uniform int u_albedo_source;  // 0 constant, 1 vertex colours, 2 texture
uniform vec3 u_albedo;
uniform sampler2D u_texture;
uniform vec3 u_light_cam;     // unit vector, OpenCV camera axes
uniform float u_ambient_ratio;
uniform float u_mask_alpha;   // 1 for the tracked object, 0 for occluders and scenery
in vec3 v_normal_cam;
in vec2 v_uv;
in vec3 v_color;
in float v_z_cam;
layout(location = 0) out vec4 out_color;
layout(location = 1) out float out_depth;
void main() {
    vec3 albedo = u_albedo;
    if (u_albedo_source == 1) albedo = v_color;
    if (u_albedo_source == 2) albedo = texture(u_texture, v_uv).rgb;
    float len = length(v_normal_cam);
    vec3 n = len > 0.0 ? v_normal_cam / len : vec3(0.0, 0.0, -1.0);
    if (!gl_FrontFacing) n = -n;  // two-sided lighting
    float lambert = max(dot(n, u_light_cam), 0.0);
    out_color = vec4(albedo * (u_ambient_ratio + (1.0 - u_ambient_ratio) * lambert), u_mask_alpha);
    out_depth = v_z_cam;
}
"""

# The background is a full-screen quad at the NDC depth of the plane z = distance:
# exactly that plane clipped to the view frustum, with no edge to miss.
_BACKGROUND_VERTEX_SHADER = """
#version 330
uniform float u_ndc_z;
in vec2 in_ndc;
out vec2 v_uv;
void main() {
    v_uv = 0.5 * (in_ndc + 1.0);
    gl_Position = vec4(in_ndc, u_ndc_z, 1.0);
}
"""

_BACKGROUND_FRAGMENT_SHADER = """
#version 330
uniform sampler2D u_texture;
uniform float u_distance;
in vec2 v_uv;
layout(location = 0) out vec4 out_color;
layout(location = 1) out float out_depth;
void main() {
    out_color = vec4(texture(u_texture, v_uv).rgb, 0.0);  // alpha 0: not in the mask
    out_depth = u_distance;
}
"""


@dataclass(frozen=True, eq=False)
class Background:
    """A photo on a plane orthogonal to the optical axis at ``z = distance_m``.

    The plane fills the whole view and the image is stretched to cover the
    frame exactly (its outer edges on the frame's outer edges). It is unlit: it
    appears with the photo's own colours whatever the light. It contributes to
    rgb and depth but never to the mask, and hides object parts behind it.

    Attributes:
        image: (h, w, 3) uint8, row 0 at the top (copied, read-only).
        distance_m: plane depth [m], inside the renderer's near/far range.
    """

    image: np.ndarray
    distance_m: float

    def __post_init__(self):
        image = np.array(self.image, dtype=np.uint8, copy=True)
        check_shape("background.image", image, (None, None, 3))
        image.setflags(write=False)
        object.__setattr__(self, "image", image)
        object.__setattr__(self, "distance_m", float(self.distance_m))


@dataclass(frozen=True, eq=False)
class RenderResult:
    """One rendered frame.

    Attributes:
        rgb: (H, W, 3) uint8 colour.
        depth: (H, W) float32 camera z [m] of the visible surface (object or
            background), 0 where empty.
        mask: (H, W) bool, True where the object (not the background) is visible.
    """

    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray


def gl_projection(camera: CameraModel, near_m: float, far_m: float) -> np.ndarray:
    """(4, 4) OpenGL projection (clip from OpenGL eye axes) of a pinhole camera.

    Convention: OpenGL's window pixel ``i`` spans ``[i, i + 1]`` with its centre
    at ``i + 0.5`` and window y runs up, while rgbde's pixel ``u`` is centred at
    ``u`` and rows run down. So the window position of image point ``(u, v)`` is
    ``x_w = u + 0.5`` and ``y_w = H - (v + 0.5)``; the read-back is flipped
    vertically to put row 0 on top. Solving ``x_ndc = 2 x_w / W - 1`` with
    ``u = fx X / Z + cx`` (OpenCV axes, ``X = x_e``, ``Y = -y_e``, ``Z = -z_e``)
    gives the matrix below. Distortion is ignored.
    """
    w, h = camera.width, camera.height
    n, f = float(near_m), float(far_m)
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 * camera.fx / w
    P[0, 2] = 1.0 - 2.0 * (camera.cx + 0.5) / w
    P[1, 1] = 2.0 * camera.fy / h
    P[1, 2] = 2.0 * (camera.cy + 0.5) / h - 1.0
    P[2, 2] = -(f + n) / (f - n)
    P[2, 3] = -2.0 * f * n / (f - n)
    P[3, 2] = -1.0
    return P


class GpuMesh:
    """A mesh's vertex/index buffers (and texture) on the GPU; from ``Renderer.upload``."""

    def __init__(self, ctx, program, mesh: Mesh):
        n = mesh.vertices.shape[0]
        interleaved = np.empty((n, 11), dtype=np.float32)
        interleaved[:, 0:3] = mesh.vertices
        interleaved[:, 3:6] = mesh.normals
        interleaved[:, 6:8] = mesh.uv if mesh.uv is not None else 0.0
        interleaved[:, 8:11] = mesh.colors if mesh.colors is not None else 0.0
        self.vbo = ctx.buffer(interleaved.tobytes())
        self.ibo = ctx.buffer(np.ascontiguousarray(mesh.faces, dtype=np.uint32).tobytes())
        self.vao = ctx.vertex_array(
            program,
            [(self.vbo, "3f 3f 2f 3f", "in_position", "in_normal", "in_uv", "in_color")],
            index_buffer=self.ibo,
            index_element_size=4,
        )
        self.texture = _upload_texture(ctx, mesh.texture, repeat=True) if mesh.texture is not None else None
        self.albedo_source = 2 if self.texture is not None else (1 if mesh.colors is not None else 0)
        self.num_triangles = mesh.num_triangles
        self.closed = mesh.is_closed
        self.bounding_centre, self.bounding_radius = mesh.bounding_sphere
        self._released = False

    def release(self) -> None:
        """Free the GPU objects (idempotent)."""
        if self._released:
            return
        self._released = True
        for obj in (self.vao, self.vbo, self.ibo, self.texture):
            if obj is not None:
                obj.release()


class Renderer:
    """Renders meshes through ``CameraModel``s into ``RenderResult``s.

    Holds the process's EGL context, the compiled shaders, one framebuffer per
    image size (the ``max_framebuffers`` most recently used are kept) and the
    GPU copy of every mesh and background it has drawn (kept while the Python
    object lives), so repeated renders only pay for drawing and read-back.
    Not thread-safe.

    Example:
        >>> from rgbde.assets import load_object
        >>> from rgbde.geometry import make_pose
        >>> from rgbde.rig import default_event_camera
        >>> mesh, camera = load_object().mesh, default_event_camera()
        >>> T_cam_obj = make_pose(np.eye(3), [0.0, 0.0, 0.5])
        >>> renderer = Renderer()
        >>> out = renderer.render(mesh, T_cam_obj, camera)
        >>> out.rgb.shape, out.depth.dtype, out.mask.dtype, bool(out.mask[130, 173])
        ((260, 346, 3), dtype('float32'), dtype('bool'), True)

    Args:
        near_m, far_m: clipping planes [m]; surfaces outside are not drawn.
        max_framebuffers: how many image sizes keep a framebuffer.
        cull_closed: skip the back faces of closed meshes (see the module
            docstring); False draws every triangle of every mesh.
    """

    def __init__(self, *, near_m: float = 0.01, far_m: float = 20.0, max_framebuffers: int = 8,
                 cull_closed: bool = True):
        if not 0.0 < near_m < far_m:
            raise InputError("near_m/far_m", f"need 0 < near_m < far_m, got {near_m}, {far_m}")
        self.near_m = float(near_m)
        self.far_m = float(far_m)
        self.cull_closed = bool(cull_closed)
        self.ctx = get_context()
        self._mesh_program = self.ctx.program(vertex_shader=_MESH_VERTEX_SHADER, fragment_shader=_MESH_FRAGMENT_SHADER)
        self._bg_program = self.ctx.program(
            vertex_shader=_BACKGROUND_VERTEX_SHADER, fragment_shader=_BACKGROUND_FRAGMENT_SHADER
        )
        self._mesh_program["u_texture"].value = 0
        self._bg_program["u_texture"].value = 0
        quad = np.array([[-1, -1], [1, -1], [-1, 1], [1, 1]], dtype=np.float32)
        self._quad_vbo = self.ctx.buffer(quad.tobytes())
        self._quad_vao = self.ctx.vertex_array(self._bg_program, [(self._quad_vbo, "2f", "in_ndc")])
        self._max_framebuffers = int(max_framebuffers)
        self._framebuffers: OrderedDict[tuple[int, int], tuple] = OrderedDict()
        self._meshes: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self._backgrounds: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self._finalizers: list[weakref.finalize] = []

    @property
    def gl_renderer(self) -> str:
        """The OpenGL renderer string, e.g. ``"llvmpipe (LLVM 15.0.6, 256 bits)"``."""
        return str(self.ctx.info["GL_RENDERER"])

    # ------------------------------------------------------------ resources

    def upload(self, mesh: Mesh) -> GpuMesh:
        """The GPU copy of ``mesh``, uploaded on first call and cached.

        The copy is freed when ``mesh`` is garbage-collected.
        """
        if not isinstance(mesh, Mesh):
            raise InputError("mesh", f"expected a rgbde.render.Mesh, got {type(mesh).__name__}")
        gpu = self._meshes.get(mesh)
        if gpu is None:
            gpu = GpuMesh(self.ctx, self._mesh_program, mesh)
            self._meshes[mesh] = gpu
            self._free_with(mesh, gpu.release)
        return gpu

    def _background_texture(self, background: Background):
        """The background's texture, uploaded on first use and cached."""
        texture = self._backgrounds.get(background)
        if texture is None:
            texture = _upload_texture(self.ctx, background.image, repeat=False)
            self._backgrounds[background] = texture
            self._free_with(background, texture.release)
        return texture

    def _free_with(self, owner, release) -> None:
        """Call ``release`` once: when ``owner`` is collected or at ``self.release()``."""
        self._finalizers = [f for f in self._finalizers if f.alive]
        self._finalizers.append(weakref.finalize(owner, release))

    def _framebuffer(self, width: int, height: int):
        """The framebuffer (RGBA8 colour, float32 metric depth, z-buffer) of this size, reused."""
        key = (width, height)
        entry = self._framebuffers.get(key)
        if entry is not None:
            self._framebuffers.move_to_end(key)
            return entry[0]
        color = self.ctx.renderbuffer(key, components=4)  # RGBA8; alpha marks the object
        depth_m = self.ctx.renderbuffer(key, components=1, dtype="f4")  # metric z
        zbuffer = self.ctx.depth_renderbuffer(key)
        fbo = self.ctx.framebuffer(color_attachments=[color, depth_m], depth_attachment=zbuffer)
        self._framebuffers[key] = (fbo, color, depth_m, zbuffer)
        while len(self._framebuffers) > self._max_framebuffers:
            _, old = self._framebuffers.popitem(last=False)
            for obj in old:
                obj.release()
        return fbo

    def release(self) -> None:
        """Free this renderer's GPU objects (the shared context stays)."""
        for finalizer in self._finalizers:
            finalizer()  # runs at most once, so a later collection frees nothing twice
        self._finalizers.clear()
        self._meshes.clear()
        self._backgrounds.clear()
        for entry in self._framebuffers.values():
            for obj in entry:
                obj.release()
        self._framebuffers.clear()
        for obj in (self._quad_vao, self._quad_vbo, self._mesh_program, self._bg_program):
            obj.release()

    # ------------------------------------------------------------ rendering

    def render(
        self,
        mesh: Mesh | GpuMesh,
        T_cam_obj: np.ndarray,
        camera: CameraModel,
        *,
        light_dir=HEADLIGHT,
        ambient_ratio: float = 0.5,
        background: Background | None = None,
        extras: Sequence[tuple[Mesh | GpuMesh, np.ndarray]] = (),
    ) -> RenderResult:
        """Render ``mesh`` at pose ``T_cam_obj`` through the pinhole part of ``camera``.

        Args:
            mesh: a ``Mesh`` (uploaded once and cached) or a ``GpuMesh`` from
                ``upload``.
            T_cam_obj: (4, 4) object pose in the camera frame [m], OpenCV axes.
            camera: image size and pinhole intrinsics; distortion is ignored.
            light_dir: (3,) direction in the camera frame from the surface toward
                the light (normalised here); the default is a headlight.
            ambient_ratio: in [0, 1]; 1 shows the bare albedo, 0 pure Lambert.
            background: optional photo plane behind the object.
            extras: other meshes of the scene, each ``(mesh, T_cam_mesh)`` (a hand
                holding the object, a person walking behind it). They are lit and
                depth-tested like the object and appear in rgb and depth, but never
                in the mask, so the mask is the object's *visible* part. Their
                poses may be non-rigid (a unit cylinder scaled into a forearm).

        Returns:
            ``RenderResult`` with rgb (H, W, 3) uint8, depth (H, W) float32 [m]
            and mask (H, W) bool, row 0 at the top.
        """
        gpu = mesh if isinstance(mesh, GpuMesh) else self.upload(mesh)
        T = _check_pose(T_cam_obj)
        scene = [(gpu, T, 1.0)] + [(m if isinstance(m, GpuMesh) else self.upload(m), _check_pose(Tm), 0.0)
                                   for m, Tm in extras]
        light = _unit_light(light_dir)
        if not 0.0 <= ambient_ratio <= 1.0:
            raise InputError("ambient_ratio", f"must lie in [0, 1], got {ambient_ratio}")
        P = gl_projection(camera, self.near_m, self.far_m)

        fbo = self._framebuffer(camera.width, camera.height)
        fbo.use()  # also sets the viewport to the whole framebuffer
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)  # also clears metric depth to 0
        self.ctx.enable_only(self.ctx.DEPTH_TEST)  # no culling, no blending
        if background is not None:
            self._draw_background(background, P)
        prog = self._mesh_program
        prog["u_light_cam"].value = tuple(light)
        prog["u_ambient_ratio"].value = float(ambient_ratio)
        prog["u_albedo"].value = (DEFAULT_ALBEDO,) * 3
        for item, T_item, alpha in scene:
            self._draw_mesh(item, T_item, P, alpha)
        return _read_back(fbo, camera.width, camera.height)

    def _draw_mesh(self, gpu: GpuMesh, T: np.ndarray, P: np.ndarray, mask_alpha: float) -> None:
        """Draw one uploaded mesh at ``T`` (camera from mesh) into the bound framebuffer."""
        if self._culls(gpu, T):
            # OpenGL's default front face is counter-clockwise in window axes: the outside here.
            self.ctx.enable_only(self.ctx.DEPTH_TEST | self.ctx.CULL_FACE)
        else:
            self.ctx.enable_only(self.ctx.DEPTH_TEST)
        prog = self._mesh_program
        prog["u_clip_obj"].write(_gl_matrix(P @ flip_cv_gl(T)))
        prog["u_cam_obj"].write(_gl_matrix(T))
        # Inverse transpose keeps normals right even if the pose is not rigid.
        prog["u_normal_cam_obj"].write(_gl_matrix(np.linalg.inv(T[:3, :3]).T))
        prog["u_albedo_source"].value = gpu.albedo_source
        prog["u_mask_alpha"].value = float(mask_alpha)
        if gpu.texture is not None:
            gpu.texture.use(location=0)
        gpu.vao.render()

    def _culls(self, gpu: GpuMesh, T: np.ndarray) -> bool:
        """Whether to skip back faces: a closed mesh wholly beyond the near plane, not mirrored."""
        if not (self.cull_closed and gpu.closed):
            return False
        (a, b, c), (d, e, f), (g, h, i) = T[:3, :3].tolist()  # plain floats: this runs every frame
        if a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) <= 0.0:
            return False  # a reflection turns the outside clockwise on screen
        centre_z = float(T[2, :3] @ gpu.bounding_centre + T[2, 3])
        # render allows non-rigid T: bound its stretch by the Frobenius norm (sqrt(3) for a rotation).
        stretch = (a * a + b * b + c * c + d * d + e * e + f * f + g * g + h * h + i * i) ** 0.5
        return centre_z - stretch * gpu.bounding_radius > self.near_m

    def render_crop(
        self,
        mesh: Mesh | GpuMesh,
        T_cam_obj: np.ndarray,
        camera: CameraModel,
        window: CropWindow,
        out_size: int,
        **kwargs,
    ) -> RenderResult:
        """Render only ``window`` of ``camera``'s image, at ``out_size`` x ``out_size``.

        Equals ``crop_resize`` of the full render (up to rasterisation and
        resampling), at the cost of an ``out_size`` render. ``kwargs`` go to
        ``render``.
        """
        return self.render(mesh, T_cam_obj, window.camera(camera, int(out_size)), **kwargs)

    def _draw_background(self, background: Background, P: np.ndarray) -> None:
        """Draw the photo plane at ``z = distance_m`` into the bound framebuffer."""
        d = background.distance_m
        if not self.near_m < d < self.far_m:
            raise InputError(
                "background.distance_m", f"must lie inside ({self.near_m}, {self.far_m}) m, got {d}"
            )
        z_eye = -d  # OpenGL eye axes look down -z
        ndc_z = (P[2, 2] * z_eye + P[2, 3]) / (-z_eye)
        self._background_texture(background).use(location=0)
        self._bg_program["u_ndc_z"].value = float(ndc_z)
        self._bg_program["u_distance"].value = float(d)
        self._quad_vao.render(self.ctx.TRIANGLE_STRIP)


def _upload_texture(ctx, image: np.ndarray, *, repeat: bool):
    """Upload an (H, W, 3) uint8 image (row 0 on top) as a mipmapped texture.

    OpenGL puts the first row of the data at t = 0 (the bottom), so the image is
    flipped on upload: texture coordinate t = 1 is then the image's top row, as
    OBJ's v coordinates expect. ``repeat`` wraps coordinates outside [0, 1]
    (mesh textures); otherwise edges are clamped, so that filtering at the
    border does not blend in the opposite edge (backgrounds).
    """
    h, w = image.shape[:2]
    data = np.ascontiguousarray(image[::-1])
    texture = ctx.texture((w, h), 3, data.tobytes(), alignment=1)
    texture.build_mipmaps()
    texture.filter = (ctx.LINEAR_MIPMAP_LINEAR, ctx.LINEAR)
    texture.repeat_x = repeat
    texture.repeat_y = repeat
    return texture


def _read_back(fbo, width: int, height: int) -> RenderResult:
    """Read colour and metric depth; flip rows so that row 0 is the image top."""
    import cv2  # its flip and channel drop are several times faster than numpy's strided copies

    rgba = np.frombuffer(fbo.read(components=4, attachment=0), dtype=np.uint8).reshape(height, width, 4)
    rgba = cv2.flip(rgba, 0)
    depth = np.frombuffer(fbo.read(components=1, attachment=1, dtype="f4"), dtype=np.float32)
    depth = cv2.flip(depth.reshape(height, width), 0)
    return RenderResult(rgb=cv2.cvtColor(rgba, cv2.COLOR_RGBA2RGB), depth=depth, mask=rgba[..., 3] > 0)


def _gl_matrix(M: np.ndarray) -> bytes:
    """A float64 matrix as the column-major float32 bytes GLSL expects."""
    return np.ascontiguousarray(M.T, dtype=np.float32).tobytes()


def _check_pose(T_cam_obj) -> np.ndarray:
    T = np.asarray(T_cam_obj, dtype=np.float64)
    check_shape("T_cam_obj", T, (4, 4))
    if not np.all(np.isfinite(T)):
        raise InputError("T_cam_obj", "pose contains NaN or inf")
    return T


def _unit_light(light_dir) -> np.ndarray:
    light = np.asarray(light_dir, dtype=np.float64)
    check_shape("light_dir", light, (3,))
    norm = np.linalg.norm(light)
    if not norm > 0:
        raise InputError("light_dir", f"must be a non-zero direction, got {light.tolist()}")
    return light / norm
