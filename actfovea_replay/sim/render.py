"""Offscreen OpenGL rendering of MuJoCo scenes on the CPU (EGL first, OSMesa as fallback).

The GL platform is chosen once per process, the first time a context is needed:

1. ``MUJOCO_GL`` if it names ``egl`` or ``osmesa`` (it is set to :data:`DEFAULT_GL_BACKEND` by
   :mod:`actfovea_replay.sim` when unset, before MuJoCo is imported there);
2. otherwise EGL, then OSMesa.

Contexts are created through ``mujoco.egl`` / ``mujoco.osmesa`` directly rather than through
``mujoco.Renderer``, because ``mujoco`` picks ``Renderer``'s platform when it is first imported
(often by the kinematics package, before this module could set ``MUJOCO_GL``).

OSMesa note: with PyOpenGL 3.1.10 an OSMesa context that is still alive at interpreter shutdown
fails in ``OSMesaMakeCurrent(None, ...)`` with "No array-type handler for type NoneType": PyOpenGL
imports its ``None`` array handler lazily and that import fails once ``sys.meta_path`` is gone.
Rendering itself works; :class:`OffscreenRenderer` therefore frees its context explicitly
(``close()`` and an ``atexit`` hook) while the interpreter is still intact.

Images are (H, W, 3) uint8 RGB with row 0 at the top of the picture.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import weakref
from typing import Any, Final

import mujoco
import numpy as np
import numpy.typing as npt

__all__ = [
    "DEFAULT_GL_BACKEND",
    "SUPPORTED_GL_BACKENDS",
    "OffscreenRenderer",
    "gl_backend",
    "renderer_info",
]

DEFAULT_GL_BACKEND: Final = "egl"
"""GL platform used when ``MUJOCO_GL`` is unset (Mesa llvmpipe through EGL on CPU-only hosts)."""
SUPPORTED_GL_BACKENDS: Final = ("egl", "osmesa")
"""Headless platforms tried, in this order after the one ``MUJOCO_GL`` names."""

_state: dict[str, Any] = {"backend": None, "cls": None, "info": None, "errors": []}
_live: weakref.WeakSet[OffscreenRenderer] = weakref.WeakSet()


def _context_class() -> tuple[str, Any]:
    """(backend name, GLContext class) of the process-wide GL platform, chosen on first use."""
    if _state["cls"] is not None:
        return str(_state["backend"]), _state["cls"]
    wanted = os.environ.get("MUJOCO_GL", "").lower().strip()
    order = [wanted] if wanted in SUPPORTED_GL_BACKENDS else []
    order += [b for b in SUPPORTED_GL_BACKENDS if b not in order]
    errors: list[str] = []
    for backend in order:
        try:
            if backend == "egl":
                from mujoco.egl import GLContext
            else:
                from mujoco.osmesa import GLContext
            cls: Any = GLContext
            probe = cls(1, 1)
            probe.free()
        except Exception as err:  # any import or driver failure means: try the next one
            errors.append(f"{backend}: {type(err).__name__}: {err}")
            continue
        _state["backend"], _state["cls"], _state["errors"] = backend, cls, errors
        # Registered after mujoco.egl/osmesa registered their own teardown, so (atexit being
        # last-in first-out) our contexts are freed while the GL display still exists.
        atexit.register(_close_all)
        return backend, cls
    msg = "no headless OpenGL platform works: " + "; ".join(errors)
    raise RuntimeError(msg)


def gl_backend() -> str:
    """Name of the GL platform in use (``"egl"`` or ``"osmesa"``), choosing it if needed."""
    return _context_class()[0]


def _query_gl_strings() -> dict[str, str]:
    # PyOpenGL ships type hints from 4.0 on; 3.x is untyped.
    from OpenGL import GL  # type: ignore[import-untyped, unused-ignore]

    def text(name: int) -> str:
        value = GL.glGetString(name)
        return value.decode("utf-8", "replace") if isinstance(value, bytes) else str(value)

    return {
        "gl_vendor": text(GL.GL_VENDOR),
        "gl_renderer": text(GL.GL_RENDERER),
        "gl_version": text(GL.GL_VERSION),
    }


def renderer_info() -> dict[str, str]:
    """What renders the images, for logs: backend, GL vendor/renderer/version, MuJoCo version.

    Keys: ``backend`` (``egl``/``osmesa``), ``gl_vendor``, ``gl_renderer`` (e.g. ``llvmpipe
    (LLVM 15.0.6, 256 bits)``), ``gl_version``, ``mujoco_version``, ``pyopengl_version`` and
    ``fallback_errors`` (why earlier platforms were skipped, empty if none). Creates a 1x1
    context on first call if no renderer exists yet.
    """
    backend, cls = _context_class()
    if _state["info"] is None:
        context = cls(1, 1)
        try:
            context.make_current()
            strings = _query_gl_strings()
        finally:
            context.free()
        import OpenGL

        _state["info"] = {
            "backend": backend,
            **strings,
            "mujoco_version": str(mujoco.__version__),
            "pyopengl_version": str(getattr(OpenGL, "__version__", "unknown")),
            "fallback_errors": " | ".join(_state["errors"]),
        }
    return dict(_state["info"])


class OffscreenRenderer:
    """Renders RGB and segmentation images of one model's cameras into an offscreen buffer.

    Args:
        model: the ``mujoco.MjModel`` (its ``vis.global_.offwidth/offheight`` must be at least
            ``width``/``height``).
        width, height: image size [px].
        shadows, reflections: MuJoCo's ``mjRND_SHADOW`` / ``mjRND_REFLECTION`` scene flags.
        max_geom: capacity of the abstract scene.
    """

    def __init__(
        self,
        model: Any,
        width: int,
        height: int,
        *,
        shadows: bool = False,
        reflections: bool = False,
        max_geom: int = 2000,
    ) -> None:
        _, cls = _context_class()
        self._width, self._height = int(width), int(height)
        self._gl: Any = cls(max(self._width, 1), max(self._height, 1))
        self._gl.make_current()
        self._model = model
        self._ctx: Any = mujoco.MjrContext(model, int(mujoco.mjtFontScale.mjFONTSCALE_100))
        mujoco.mjr_setBuffer(int(mujoco.mjtFramebuffer.mjFB_OFFSCREEN), self._ctx)
        self._scene: Any = mujoco.MjvScene(model, maxgeom=max_geom)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(shadows)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = int(reflections)
        self._rect = mujoco.MjrRect(0, 0, self._width, self._height)
        self._camera: Any = mujoco.MjvCamera()
        self._camera.type = int(mujoco.mjtCamera.mjCAMERA_FIXED)
        self._rgb = np.empty((self._height, self._width, 3), dtype=np.uint8)
        _live.add(self)

    @property
    def scene(self) -> Any:
        """The ``mujoco.MjvScene`` (its ``flags`` say what is rendered)."""
        return self._scene

    @property
    def shadows(self) -> bool:
        """Whether shadows are rendered."""
        return bool(self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW])

    def _draw(self, data: Any, camera_id: int, option: Any) -> None:
        if self._ctx is None:
            msg = "renderer is closed"
            raise RuntimeError(msg)
        self._gl.make_current()
        self._camera.fixedcamid = int(camera_id)
        mujoco.mjv_updateScene(
            self._model,
            data,
            option,
            None,
            self._camera,
            int(mujoco.mjtCatBit.mjCAT_ALL),
            self._scene,
        )
        mujoco.mjr_render(self._rect, self._scene, self._ctx)
        mujoco.mjr_readPixels(self._rgb, None, self._rect, self._ctx)

    def render(self, data: Any, camera_id: int, option: Any) -> npt.NDArray[np.uint8]:
        """(H, W, 3) uint8 RGB image of camera ``camera_id`` for state ``data``."""
        self._draw(data, camera_id, option)
        return np.ascontiguousarray(np.flipud(self._rgb))

    def render_segmentation(self, data: Any, camera_id: int, option: Any) -> npt.NDArray[np.int32]:
        """(H, W, 2) int32 ``[object id, mjtObj type]`` per pixel; ``[-1, -1]`` = background."""
        flags = self._scene.flags
        saved = (
            int(flags[mujoco.mjtRndFlag.mjRND_SEGMENT]),
            int(flags[mujoco.mjtRndFlag.mjRND_IDCOLOR]),
        )
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = 1
        flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = 1
        try:
            self._draw(data, camera_id, option)
        finally:
            flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = saved[0]
            flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = saved[1]
        rgb = np.flipud(self._rgb).astype(np.int32)
        ids = rgb[..., 0] + rgb[..., 1] * 256 + rgb[..., 2] * 65536 - 1
        table = np.full((int(self._scene.ngeom) + 1, 2), -1, dtype=np.int32)
        for i in range(int(self._scene.ngeom)):
            geom = self._scene.geoms[i]
            if int(geom.segid) >= 0:
                table[int(geom.segid) + 1] = (int(geom.objid), int(geom.objtype))
        out: npt.NDArray[np.int32] = table[np.clip(ids + 1, 0, table.shape[0] - 1)]
        return out

    def close(self) -> None:
        """Free the MuJoCo and GL contexts (idempotent)."""
        if self._ctx is not None:
            if self._gl is not None:
                self._gl.make_current()
            self._ctx.free()
            self._ctx = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None


def _close_all() -> None:
    """Free live contexts before interpreter teardown (see the OSMesa note in the module doc)."""
    for renderer in list(_live):
        with contextlib.suppress(Exception):  # teardown is best effort
            renderer.close()
