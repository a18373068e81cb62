"""A headless OpenGL renderer (moderngl, EGL on Mesa llvmpipe): RGB, depth and instance ids in one pass.

One renderer holds one OpenGL context. Create it inside the process that uses it: a process forked after
an EGL context exists hangs, so worker pools must use the ``spawn`` start method.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from cov2pose.render.camera import opencv_to_gl_projection, validate_intrinsics

_VERTEX_SHADER = """
#version 330
uniform mat4 proj;
uniform mat3 rot;
uniform vec3 trans;
in vec3 in_pos;
in vec3 in_normal;
in vec2 in_uv;
in vec3 in_color;
out vec3 v_pos;
out vec3 v_normal;
out vec2 v_uv;
out vec3 v_color;
void main() {
    v_pos = rot * in_pos + trans;
    v_normal = rot * in_normal;
    v_uv = in_uv;
    v_color = in_color;
    gl_Position = proj * vec4(v_pos, 1.0);
}
"""

_FRAGMENT_SHADER = """
#version 330
uniform sampler2D tex;
uniform vec3 light_dir;
uniform vec3 light_color;
uniform float ambient;
uniform float diffuse;
uniform float instance_id;
uniform vec3 tint;
in vec3 v_pos;
in vec3 v_normal;
in vec2 v_uv;
in vec3 v_color;
layout(location = 0) out vec4 out_color;
layout(location = 1) out float out_depth;
void main() {
    vec3 n = normalize(v_normal);
    // Meshes may be open or inconsistently wound: light the side that faces the camera.
    if (dot(n, v_pos) > 0.0) n = -n;
    float lambert = max(dot(n, light_dir), 0.0);
    vec3 albedo = texture(tex, v_uv).rgb * v_color * tint;
    // The instance id (< 256) goes to the 8-bit alpha channel: id / 255 is stored exactly.
    vec3 shaded = clamp(albedo * light_color * (ambient + diffuse * lambert), 0.0, 1.0);
    out_color = vec4(shaded, instance_id / 255.0);
    out_depth = v_pos.z;
}
"""

# Silhouettes: no depth test, MAX blending, instance k of a group of four sets channel k.
_SILHOUETTE_FRAGMENT_SHADER = """
#version 330
uniform vec4 channel;
out vec4 out_mask;
void main() {
    out_mask = channel;
}
"""


@dataclass
class RenderMesh:
    """Geometry and appearance of one mesh, in millimetres.

    vertices (V, 3), faces (F, 3) int, normals (V, 3); optional uv (V, 2) with v up (OpenGL / OBJ
    convention) together with texture (H, W, 3) uint8 stored top row first; optional colors (V, 3) in
    [0, 1]. Texture and vertex colours multiply; missing ones count as white.
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    uv: np.ndarray | None = None
    texture: np.ndarray | None = None
    colors: np.ndarray | None = None

    def interleaved(self) -> np.ndarray:
        """(V, 11) float32 rows: position, normal, uv, colour."""
        n = len(self.vertices)
        uv = self.uv if self.uv is not None and self.texture is not None else np.zeros((n, 2))
        colors = self.colors if self.colors is not None else np.ones((n, 3))
        data = np.concatenate([self.vertices, self.normals, uv, colors], axis=1)
        return np.ascontiguousarray(data, dtype=np.float32)


@dataclass
class Light:
    """Ambient + Lambertian light. direction: (3,) towards the light, camera frame (OpenCV axes)."""

    direction: Sequence[float] = (0.0, -0.5, -1.0)
    ambient: float = 0.4
    diffuse: float = 0.7
    color: Sequence[float] | np.ndarray = (1.0, 1.0, 1.0)


@dataclass
class Instance:
    """A mesh placed in the camera frame: x_cam = R x_model + t (mm); tint multiplies its colours.

    R may carry a uniform scale (distractors are scaled that way); normals are re-normalised.
    """

    key: str
    R: np.ndarray
    t: np.ndarray
    tint: Sequence[float] | np.ndarray = (1.0, 1.0, 1.0)


@dataclass
class RenderResult:
    """rgb (H, W, 3) uint8 (black where nothing is drawn); depth (H, W) float32 mm, 0 where nothing is
    drawn; instance (H, W) uint8: 0 for background, i + 1 where ``instances[i]`` is the nearest surface."""

    rgb: np.ndarray
    depth: np.ndarray
    instance: np.ndarray
    extra: dict = field(default_factory=dict)


def create_context():
    """A standalone moderngl context on EGL (headless; Mesa llvmpipe on machines without a GPU)."""
    # torchvision's native libraries segfault when first loaded into a process that already holds a Mesa
    # EGL context (seen with torch 2.14.1 / torchvision 0.29.1), and the same process may train next
    # (`cov2pose demo`, a test session): load them before the context exists.
    import moderngl
    import torchvision  # noqa: F401

    try:
        # moderngl's stub types each **settings value as a dict; they are strings
        settings = {"backend": "egl", "libgl": "libGL.so.1", "libegl": "libEGL.so.1"}
        return moderngl.create_context(standalone=True, **settings)  # type: ignore[arg-type]
    except Exception as exc:  # the message of a missing EGL library is cryptic on its own
        raise RuntimeError(
            "could not create a headless OpenGL context (moderngl, EGL backend); "
            f"Mesa's libEGL.so.1 and libGL.so.1 are needed: {exc}"
        ) from exc


class Renderer:
    """Renders instances of registered meshes with an OpenCV intrinsic matrix K.

    >>> r = Renderer(160, 120); r.add_mesh("duck", mesh)            # doctest: +SKIP
    >>> out = r.render([Instance("duck", R, t)], K, Light())         # doctest: +SKIP
    """

    def __init__(self, width: int, height: int, near: float = 10.0, far: float = 20000.0):
        validate_intrinsics(np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1]]), width, height)
        import moderngl

        self.width, self.height, self.near, self.far = int(width), int(height), float(near), float(far)
        self.ctx = create_context()
        self.program = self.ctx.program(vertex_shader=_VERTEX_SHADER, fragment_shader=_FRAGMENT_SHADER)
        size = (self.width, self.height)
        self._color = self.ctx.renderbuffer(size, components=4)
        self._depth = self.ctx.renderbuffer(size, components=1, dtype="f4")
        self.fbo = self.ctx.framebuffer(
            color_attachments=[self._color, self._depth], depth_attachment=self.ctx.depth_renderbuffer(size)
        )
        self.silhouette_program = self.ctx.program(
            vertex_shader=_VERTEX_SHADER, fragment_shader=_SILHOUETTE_FRAGMENT_SHADER
        )
        self.silhouette_fbo = self.ctx.framebuffer(
            color_attachments=[self.ctx.renderbuffer(size, components=4)]
        )
        self._white = self.ctx.texture((1, 1), 3, bytes([255, 255, 255]))
        self._meshes: dict[str, tuple] = {}
        self._moderngl = moderngl

    def add_mesh(self, key: str, mesh: RenderMesh) -> None:
        """Upload a mesh under ``key`` (replacing any mesh of that key)."""
        faces = np.asarray(mesh.faces, dtype=np.int32)
        if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
            raise ValueError(f"mesh {key!r} needs a non-empty (F, 3) face array, got shape {faces.shape}")
        if faces.min() < 0 or faces.max() >= len(mesh.vertices):
            raise ValueError(f"mesh {key!r} has face indices outside its {len(mesh.vertices)} vertices")
        self.release_mesh(key)
        vbo = self.ctx.buffer(mesh.interleaved().tobytes())
        ibo = self.ctx.buffer(np.ascontiguousarray(faces, dtype=np.int32).tobytes())
        vao = self.ctx.vertex_array(
            self.program,
            [(vbo, "3f 3f 2f 3f", "in_pos", "in_normal", "in_uv", "in_color")],
            index_buffer=ibo,
            index_element_size=4,
        )
        silhouette_vao = self.ctx.vertex_array(
            self.silhouette_program,
            [(vbo, "3f 12x 8x 12x", "in_pos")],
            index_buffer=ibo,
            index_element_size=4,
        )
        if mesh.texture is not None and mesh.uv is not None:
            image = np.ascontiguousarray(np.flipud(np.asarray(mesh.texture, dtype=np.uint8)[..., :3]))
            texture = self.ctx.texture((image.shape[1], image.shape[0]), 3, image.tobytes(), alignment=1)
            texture.filter = (self._moderngl.LINEAR, self._moderngl.LINEAR)
            texture.repeat_x = texture.repeat_y = True
        else:
            texture = None
        self._meshes[key] = (
            vao,
            vbo,
            ibo,
            texture,
            np.asarray(mesh.vertices, dtype=np.float64),
            silhouette_vao,
        )

    def release_mesh(self, key: str) -> None:
        entry = self._meshes.pop(key, None)
        if entry is not None:
            for obj in entry[:4] + entry[5:]:
                if obj is not None:
                    obj.release()

    def release(self) -> None:
        for key in list(self._meshes):
            self.release_mesh(key)
        self.ctx.release()

    def _prepare(self, K, light: Light) -> None:
        K = validate_intrinsics(K, self.width, self.height)
        proj = opencv_to_gl_projection(K, self.width, self.height, self.near, self.far)
        self.program["proj"].write(proj.T.astype("f4").tobytes())  # OpenGL reads column-major
        direction = np.asarray(light.direction, dtype=np.float64)
        norm = np.linalg.norm(direction)
        if not np.isfinite(norm) or norm == 0:
            raise ValueError(f"light direction must be a finite non-zero vector, got {light.direction}")
        self.program["light_dir"].value = tuple(direction / norm)
        self.program["light_color"].value = tuple(float(c) for c in light.color)
        self.program["ambient"].value = float(light.ambient)
        self.program["diffuse"].value = float(light.diffuse)
        self.ctx.enable(self._moderngl.DEPTH_TEST)
        self.ctx.disable(self._moderngl.CULL_FACE)

    def _draw(self, index: int, instance: Instance) -> None:
        try:
            vao, _, _, texture, _, _ = self._meshes[instance.key]
        except KeyError:
            raise KeyError(f"no mesh registered under {instance.key!r}") from None
        self.program["rot"].write(np.asarray(instance.R, dtype="f4").T.copy().tobytes())
        self.program["trans"].value = tuple(float(x) for x in np.asarray(instance.t).reshape(3))
        self.program["instance_id"].value = float(index + 1)
        self.program["tint"].value = tuple(float(c) for c in instance.tint)
        (texture or self._white).use(location=0)
        self.program["tex"].value = 0
        vao.render()

    def render(self, instances: Sequence[Instance], K, light: Light | None = None) -> RenderResult:
        """Render all instances together; see RenderResult for the outputs."""
        if len(instances) > 255:
            raise ValueError(f"at most 255 instances per image, got {len(instances)}")
        self._prepare(K, light or Light())
        self.fbo.use()
        self.ctx.scissor = None
        self.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        for i, inst in enumerate(instances):
            self._draw(i, inst)
        h, w = self.height, self.width
        rgba = np.frombuffer(self.fbo.read(components=4, attachment=0), np.uint8).reshape(h, w, 4)
        depth = np.frombuffer(self.fbo.read(components=1, attachment=1, dtype="f4"), np.float32).reshape(h, w)
        return RenderResult(rgb=rgba[..., :3].copy(), depth=depth.copy(), instance=rgba[..., 3].copy())

    def render_silhouettes(self, instances: Sequence[Instance], K) -> list[np.ndarray]:
        """Full (unoccluded) silhouette of each instance as a (H, W) bool mask.

        Four instances share one pass: with depth test off and MAX blending, instance k of a group sets
        channel k of an RGBA target wherever it covers a pixel, whatever is in front of it.
        """
        K = validate_intrinsics(K, self.width, self.height)
        mgl = self._moderngl
        proj = opencv_to_gl_projection(K, self.width, self.height, self.near, self.far)
        program = self.silhouette_program
        program["proj"].write(proj.T.astype("f4").tobytes())
        self.silhouette_fbo.use()
        self.ctx.scissor = None
        self.ctx.disable(mgl.DEPTH_TEST | mgl.CULL_FACE)
        self.ctx.enable(mgl.BLEND)
        self.ctx.blend_func = mgl.ONE, mgl.ONE
        self.ctx.blend_equation = mgl.MAX
        masks = []
        try:
            for start in range(0, len(instances), 4):
                group = instances[start : start + 4]
                self.silhouette_fbo.clear(0.0, 0.0, 0.0, 0.0)
                for k, inst in enumerate(group):
                    try:
                        silhouette_vao = self._meshes[inst.key][5]
                    except KeyError:
                        raise KeyError(f"no mesh registered under {inst.key!r}") from None
                    program["rot"].write(np.asarray(inst.R, dtype="f4").T.copy().tobytes())
                    program["trans"].value = tuple(float(x) for x in np.asarray(inst.t).reshape(3))
                    program["channel"].value = tuple(1.0 if c == k else 0.0 for c in range(4))
                    silhouette_vao.render()
                data = self.silhouette_fbo.read(components=4)
                channels = np.frombuffer(data, np.uint8).reshape(self.height, self.width, 4)
                masks += [channels[..., k] > 0 for k in range(len(group))]
        finally:
            self.ctx.disable(mgl.BLEND)
            self.ctx.blend_equation = mgl.FUNC_ADD
        return masks
