"""pyrender, with the fixes physrig needs, cheaper shading and in-place vertex updates.

Imported only through :func:`render._gl.load`, after the OpenGL platform is chosen.

1. Stable shader cache. pyrender keys its shader programs by
   ``OpenGL.contextdata.getContext()``; under OSMesa PyOpenGL returns a new object on
   every call, so every frame misses the cache, compiles the shaders again and leaks
   megabytes. A renderer here owns exactly one context, so the key is the
   shader files and defines alone.
2. Anti-aliasing as a choice. pyrender always renders offscreen (EGL) into a 4× MSAA
   framebuffer, which on llvmpipe costs most of a frame's time again; the sample count
   here is a parameter, 0 meaning none.
3. Cheaper shading, as a choice: ``render/shaders/mesh.frag`` (Lambert + normalized
   Blinn-Phong) in place of pyrender's metallic-roughness shader of the same name, far
   cheaper on llvmpipe; parts with a broad highlight (rough, not metallic) are lit per
   vertex (``PER_VERTEX_LIGHTING``, ``render/shaders/mesh.vert``), cheaper again (the skin
   is most of the pixels).
4. :func:`update_vertices` rewrites a primitive's vertex buffer with ``glBufferSubData``:
   pyrender uploads buffers once, so assigning ``primitive.positions`` later has no
   effect on what is drawn.
5. Lights in a fixed order (:class:`Scene`): pyrender keeps a scene's lights in a set and
   binds them in its iteration order, which follows the nodes' memory addresses; the
   shader then sums the lights in another order in each renderer, and a few pixels a
   frame came out one level apart (which the landmark model turned into sub-pixel
   differences, and two builds of a landmark embedding into different ones).
6. Uniforms set only when they change (:class:`_Program`): pyrender sets every uniform of
   every primitive on every frame (each a location lookup and a call through PyOpenGL's
   wrappers, milliseconds of Python a frame); a program keeps its uniforms'
   values, so one that is unchanged since it was last set need not be set again.
"""

from __future__ import annotations

import ctypes
import os
from pathlib import Path

import numpy as np
import pyrender
from OpenGL import GL
from pyrender.shader_program import ShaderProgram, ShaderProgramCache

__all__ = ["pyrender", "OffscreenRenderer", "Scene", "update_vertices", "vertex_layout"]


#: physrig's own shaders, used in place of pyrender's of the same name (render/shaders).
SHADERS = Path(__file__).with_name("shaders")


class _StableProgramCache(ShaderProgramCache):
    """A program cache for a renderer that owns one OpenGL context; with ``fast_shading``,
    a shader file that physrig ships (``mesh.frag``: cheaper shading) replaces pyrender's."""

    def __init__(self, shader_dir=None, fast_shading: bool = False):
        super().__init__(shader_dir)
        self._ours = SHADERS if fast_shading else None
        #: Set by the renderer for the primitive whose program is asked for next.
        self.per_vertex_lighting = False

    def _file(self, name):
        if name is None:
            return None
        if self._ours is not None and (self._ours / name).is_file():
            return str(self._ours / name)
        return os.path.join(self.shader_dir, name)

    def get_program(self, vertex_shader, fragment_shader, geometry_shader=None, defines=None):
        if self._ours is not None and self.per_vertex_lighting:
            defines = dict(defines or {}, PER_VERTEX_LIGHTING=1)
        key = (vertex_shader, fragment_shader, geometry_shader, tuple(sorted((defines or {}).items())))
        program = self._program_cache.get(key)
        if program is None:
            files = [self._file(f) for f in (vertex_shader, fragment_shader, geometry_shader)]
            program = _Program(vertex_shader=files[0], fragment_shader=files[1], geometry_shader=files[2],
                                defines=defines or {})
            self._program_cache[key] = program  # deleted by clear()
        return program


class _Program(ShaderProgram):
    """A shader program that skips setting a uniform to the value it already holds.

    A GL program keeps its uniforms' values for its lifetime (until it is linked again,
    which pyrender never does), whatever other programs are bound in between; the last
    value set through this object is therefore the value the program holds.
    """

    #: False: set every uniform every time, as pyrender does (the tests compare the two).
    skip_unchanged = True

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._held: dict[str, tuple] = {}

    def _add_to_context(self):
        self._held = {}  # a new program object: no uniform set yet
        return super()._add_to_context()

    def set_uniform(self, name, value, unsigned=False):
        if isinstance(value, np.ndarray):
            key = (value.dtype.str, value.shape, value.tobytes(), unsigned)
        else:
            key = (type(value), value, unsigned)
        if self.skip_unchanged and self._held.get(name) == key:
            return
        super().set_uniform(name, value, unsigned)
        self._held[name] = key


class Scene(pyrender.Scene):
    """pyrender's scene, its lights bound in the order they were added (see the module's notes)."""

    def add_node(self, node, parent_node=None):
        super().add_node(node, parent_node=parent_node)
        order = self.__dict__.setdefault("_added", {})
        order.setdefault(node, len(order))

    @property
    def light_nodes(self):
        order = self.__dict__.get("_added", {})
        return sorted(super().light_nodes, key=lambda n: order.get(n, len(order)))


class _Renderer(pyrender.Renderer):
    def __init__(self, viewport_width, viewport_height, point_size=1.0, samples=4, fast_shading=False):
        super().__init__(viewport_width, viewport_height, point_size)
        self._program_cache = _StableProgramCache(fast_shading=fast_shading)
        self._samples = int(samples)

    #: Set by the owner: read back only the colour (skips the depth readback and its linearization).
    color_only = False

    #: Roughness from which a part is lit per vertex under the fast shading (see mesh.frag).
    PER_VERTEX_ROUGHNESS = 0.4

    def _get_primitive_program(self, primitive, flags, program_flags):
        material = primitive.material
        self._program_cache.per_vertex_lighting = (
            isinstance(material, pyrender.MetallicRoughnessMaterial) and material.metallicFactor == 0.0
            and material.roughnessFactor >= self.PER_VERTEX_ROUGHNESS
        )
        return super()._get_primitive_program(primitive, flags, program_flags)

    def _read_main_framebuffer(self, scene, flags):
        if not self.color_only or flags & pyrender.RenderFlags.DEPTH_ONLY:
            return super()._read_main_framebuffer(scene, flags)
        w, h = self._main_fb_dims
        if self._samples:  # resolve the multisampled picture into the plain buffer
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb_ms)
            GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, self._main_fb)
            GL.glBlitFramebuffer(0, 0, w, h, 0, 0, w, h, GL.GL_COLOR_BUFFER_BIT, GL.GL_LINEAR)
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb)
        else:  # drawn without samples (_configure_main_framebuffer): read as it is, no copy first
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb_ms)
        color = np.frombuffer(GL.glReadPixels(0, 0, w, h, GL.GL_RGB, GL.GL_UNSIGNED_BYTE), dtype=np.uint8)
        return np.flip(color.reshape(h, w, 3), axis=0), None

    def _configure_main_framebuffer(self):
        fresh = self._main_fb is None or self._main_fb_dims != (self.viewport_width, self.viewport_height)
        super()._configure_main_framebuffer()
        if fresh and self._samples != 4:
            # Re-specify the multisample attachments pyrender just made with 4 samples.
            w, h = self.viewport_width, self.viewport_height
            GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, self._main_cb_ms)
            GL.glRenderbufferStorageMultisample(GL.GL_RENDERBUFFER, self._samples, GL.GL_RGBA, w, h)
            GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, self._main_db_ms)
            GL.glRenderbufferStorageMultisample(GL.GL_RENDERBUFFER, self._samples, GL.GL_DEPTH_COMPONENT24, w, h)


class OffscreenRenderer(pyrender.OffscreenRenderer):
    """pyrender's offscreen renderer with a stable shader cache, a chosen MSAA sample count
    and, with ``fast_shading``, physrig's cheaper surface shader.

    ``samples`` applies where pyrender renders into a framebuffer (EGL); OSMesa draws
    into its own buffer, without multisampling.
    """

    def __init__(self, viewport_width, viewport_height, samples=0, fast_shading=False):
        self._samples = int(samples)
        self._fast_shading = bool(fast_shading)
        super().__init__(viewport_width, viewport_height)

    def _create(self):
        super()._create()
        self._renderer = _Renderer(self.viewport_width, self.viewport_height, samples=self._samples,
                                   fast_shading=self._fast_shading)
        if hasattr(self._platform, "_egl_display"):
            _share_egl_display(self._platform)

    def make_current(self):
        self._platform.make_current()


_egl_users: dict[int, int] = {}


def _share_egl_display(platform) -> None:
    """Let several renderers live at once under EGL: pyrender's ``delete_context`` calls
    ``eglTerminate`` on the display, which every context of the process shares, so closing
    one renderer would break the others (EGL_BAD_DISPLAY). Count the display's users and
    terminate it with the last."""
    from OpenGL.EGL import eglDestroyContext, eglTerminate

    key = int(ctypes.cast(platform._egl_display, ctypes.c_void_p).value or 0)
    _egl_users[key] = _egl_users.get(key, 0) + 1

    def delete_context():
        if platform._egl_display is None:
            return
        if platform._egl_context is not None:
            eglDestroyContext(platform._egl_display, platform._egl_context)
            platform._egl_context = None
        _egl_users[key] -= 1
        if _egl_users[key] == 0:
            del _egl_users[key]
            eglTerminate(platform._egl_display)
        platform._egl_display = None

    platform.delete_context = delete_context


def vertex_layout(primitive: "pyrender.Primitive") -> list[tuple[str, int]]:
    """The interleaved attributes of a primitive's vertex buffer, in pyrender's order.

    Mirrors ``pyrender.Primitive._add_to_context``: positions, normals, tangents,
    texcoord_0, texcoord_1, color_0, each present only when set.
    """
    layout = [("positions", 3)]
    for name, size in (("normals", 3), ("tangents", 4), ("texcoord_0", 2), ("texcoord_1", 2), ("color_0", 4)):
        if getattr(primitive, name) is not None:
            layout.append((name, size))
    return layout


def update_vertices(primitive: "pyrender.Primitive", positions: np.ndarray, normals: np.ndarray | None) -> None:
    """Overwrite an uploaded primitive's positions (and normals) in its vertex buffer.

    The primitive must already be in the current context (rendered once).

    Parameters
    ----------
    positions : ndarray, (n, 3)
        New positions in the primitive's model space.
    normals : ndarray, (n, 3) or None
        New unit normals, if the primitive has normals.
    """
    columns = []
    for name, _ in vertex_layout(primitive):
        if name == "positions":
            columns.append(positions)
        elif name == "normals" and normals is not None:
            columns.append(normals)
        else:
            columns.append(getattr(primitive, name))
    data = np.ascontiguousarray(np.hstack(columns), dtype=np.float32)
    GL.glBindBuffer(GL.GL_ARRAY_BUFFER, primitive._buffers[0])
    GL.glBufferSubData(GL.GL_ARRAY_BUFFER, 0, data.nbytes, data)
    GL.glBindBuffer(GL.GL_ARRAY_BUFFER, 0)
