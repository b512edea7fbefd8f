"""The one place that chooses the OpenGL platform, before anything imports OpenGL.

PyOpenGL fixes its platform (``PYOPENGL_PLATFORM``) at its first import, so the choice
is made here, once per process: what ``PHYSRIG_GL`` or ``PYOPENGL_PLATFORM`` says, else
EGL if a device can be initialized (Mesa's surfaceless/llvmpipe device counts), else
OSMesa. Every module that needs pyrender gets it from :func:`load`.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import importlib.machinery
import importlib.util
import os
import sys
import threading
from types import ModuleType

from physrig import GLPlatformError

PLATFORMS = ("egl", "osmesa")
SYSTEM_PACKAGES = "libegl1 libgl1 libxrender1 libosmesa6"
_EGL_PLATFORM_DEVICE_EXT = 0x313F


def _egl_usable() -> bool:
    """Whether EGL can initialize a display on some device (checked with ctypes, not PyOpenGL)."""
    name = ctypes.util.find_library("EGL") or "libEGL.so.1"
    try:
        egl = ctypes.CDLL(name)
    except OSError:
        return False
    egl.eglGetProcAddress.restype = ctypes.c_void_p
    egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
    query = egl.eglGetProcAddress(b"eglQueryDevicesEXT")
    get_display = egl.eglGetProcAddress(b"eglGetPlatformDisplayEXT")
    if not query or not get_display:
        return False
    query_devices = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(ctypes.c_int))(query)
    platform_display = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_uint, ctypes.c_void_p, ctypes.c_void_p)(get_display)
    count = ctypes.c_int(0)
    if not query_devices(0, None, ctypes.byref(count)) or count.value < 1:
        return False
    devices = (ctypes.c_void_p * count.value)()
    if not query_devices(count.value, devices, ctypes.byref(count)):
        return False
    display = platform_display(_EGL_PLATFORM_DEVICE_EXT, devices[0], None)
    if not display:
        return False
    egl.eglInitialize.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_int)]
    egl.eglTerminate.argtypes = [ctypes.c_void_p]
    major, minor = ctypes.c_int(), ctypes.c_int()
    ok = bool(egl.eglInitialize(display, ctypes.byref(major), ctypes.byref(minor)))
    if ok:
        egl.eglTerminate(display)
    return ok


def _osmesa_usable() -> bool:
    name = ctypes.util.find_library("OSMesa") or "libOSMesa.so.8"
    try:
        ctypes.CDLL(name)
    except OSError:
        return False
    return True


def requested_platform() -> str | None:
    """The platform the environment asks for (``PHYSRIG_GL``, then ``PYOPENGL_PLATFORM``), if any."""
    want = os.environ.get("PHYSRIG_GL") or os.environ.get("PYOPENGL_PLATFORM")
    if not want:
        return None
    want = want.strip().lower()
    if want not in PLATFORMS:
        raise GLPlatformError(f"PHYSRIG_GL/PYOPENGL_PLATFORM is {want!r}; expected one of {', '.join(PLATFORMS)}")
    return want


@functools.lru_cache(maxsize=None)
def choose_platform() -> str:
    """The OpenGL platform this process uses (sets ``PYOPENGL_PLATFORM`` the first time).

    Raises
    ------
    GLPlatformError
        If the platform asked for, or both, cannot be used.
    """
    want = requested_platform()
    if want == "egl" and not _egl_usable():
        raise GLPlatformError(f"EGL was asked for but no EGL device can be initialized; install {SYSTEM_PACKAGES} or set PHYSRIG_GL=osmesa")
    if want == "osmesa" and not _osmesa_usable():
        raise GLPlatformError("OSMesa was asked for but libOSMesa is missing; install libosmesa6 (Debian) or set PHYSRIG_GL=egl")
    if want is None:
        if _egl_usable():
            want = "egl"
        elif _osmesa_usable():
            want = "osmesa"
        else:
            raise GLPlatformError(f"no headless OpenGL: neither EGL nor OSMesa works; install the Debian packages {SYSTEM_PACKAGES}")
    if "OpenGL" in sys.modules and os.environ.get("PYOPENGL_PLATFORM", want) != want:
        raise GLPlatformError("OpenGL was imported before physrig chose its platform; import render first")
    os.environ["PYOPENGL_PLATFORM"] = want
    return want


def load() -> ModuleType:
    """Choose the platform, then import and return physrig's pyrender extension module."""
    choose_platform()
    _defer_package("trimesh")
    _defer_viewer()
    from render import _pyrender_ext

    return _pyrender_ext


def preload() -> None:
    """Import the renderer's libraries now (the platform chosen first), where the time they
    take can be hidden behind other work."""
    load()


_DEFERRED_LOCK = threading.Lock()


def _run(module: ModuleType) -> None:
    """Run a deferred module's code in it now, unless that has been done (by another thread)."""
    with _DEFERRED_LOCK:
        if type(module) is _Deferred:
            module.__class__ = ModuleType
            try:
                module.__spec__.loader.exec_module(module)
            except BaseException:
                sys.modules.pop(module.__name__, None)  # as a failed import leaves it
                raise


class _Deferred(ModuleType):
    """A module registered before its code has run (a package's ``__init__``: its submodules
    import alone); the first attribute it lacks runs the code, as a plain import would have."""

    def __getattr__(self, name):
        if name == "__path__":  # asked of every module a `from ... import` names: a plain module has none
            raise AttributeError(name)
        _run(self)
        return getattr(self, name)


def _defer_package(name: str) -> None:
    """Put off running package ``name``'s ``__init__`` until something uses it.

    pyrender imports trimesh whole (scipy.spatial, scipy.optimize and more with it: about half
    a second of CPU at every start, beside the tracker's start) for helpers physrig never
    calls; the one it does call, ``trimesh.transformations`` (a node's pose), is a module of
    plain numpy that loads alone."""
    if name in sys.modules:
        return
    spec = importlib.util.find_spec(name)
    if spec is None or spec.submodule_search_locations is None:
        return  # not installed (the import that needs it says so), or not a package
    _register_deferred(spec)


def _register_deferred(spec) -> ModuleType:
    """The module of ``spec``, made and registered in ``sys.modules`` with its code not yet run."""
    module = importlib.util.module_from_spec(spec)
    module.__class__ = _Deferred
    sys.modules[spec.name] = module
    return module


class _ViewerStandIn:
    """``pyrender.Viewer`` until it is first called: then pyrender's viewer module runs, and
    the call goes to its class."""

    def __init__(self, module: ModuleType):
        self._module = module

    def __call__(self, *args, **kwargs):
        _run(self._module)
        return self._module.Viewer(*args, **kwargs)


def _defer_viewer() -> None:
    """Put off pyrender's on-screen viewer, which pyrender's ``__init__`` imports: pyglet's
    windows and graphics, a seventh of a second of CPU at every start, for drawing physrig
    only does offscreen."""
    if "pyrender" in sys.modules or "pyrender.viewer" in sys.modules:
        return
    package = importlib.util.find_spec("pyrender")  # found, not imported
    if package is None or package.submodule_search_locations is None:
        return
    spec = importlib.machinery.PathFinder.find_spec("pyrender.viewer", package.submodule_search_locations)
    if spec is None:
        return
    module = _register_deferred(spec)
    module.Viewer = _ViewerStandIn(module)
