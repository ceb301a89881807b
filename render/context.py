"""Standalone (headless) OpenGL contexts for off-screen rendering.

Create a context only inside the process that uses it: a context created before ``fork`` makes the
child hang, so parallel workers must use ``multiprocessing.get_context("spawn")`` and each create
their own. EGL needs no X display (``DISPLAY`` may be unset); on Debian 12 it needs the packages
``libegl1 libgl1 libgl1-mesa-dri`` (Mesa llvmpipe renders on the CPU; a GPU driver is used where
one is installed).
"""
from __future__ import annotations

import moderngl

REQUIRED_GL = 330
DEBIAN_PACKAGES = "libegl1 libgl1 libgl1-mesa-dri"
_SOFTWARE = ("llvmpipe", "softpipe", "swrast", "software rasterizer", "lavapipe")


class GLContextError(RuntimeError):
    """No OpenGL context could be opened (the message names the packages to install)."""


def create_context(backend: str = "egl") -> moderngl.Context:
    """A standalone moderngl context (OpenGL >= 3.3 core) on ``backend`` ('egl' by default).

    Raises GLContextError (a RuntimeError) with one line naming the packages to install if no
    context can be opened.
    """
    try:
        ctx = moderngl.create_context(standalone=True, backend=backend, require=REQUIRED_GL)
    except Exception as exc:  # glcontext raises plain Exceptions with multi-line texts
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise GLContextError(f"cannot open an OpenGL {REQUIRED_GL // 100}.{REQUIRED_GL % 100 // 10} context "
                           f"on backend {backend!r} ({first}); on Debian/Ubuntu install: "
                           f"apt-get install {DEBIAN_PACKAGES}") from None
    return ctx


def renderer_name(ctx: moderngl.Context) -> str:
    """The GL_RENDERER string, e.g. 'llvmpipe (LLVM 15.0.6, 256 bits)' or 'NVIDIA H100/PCIe/SSE2'."""
    return str(ctx.info.get("GL_RENDERER", ""))


def is_software_renderer(ctx: moderngl.Context) -> bool:
    """True when the context rasterises on the CPU (Mesa llvmpipe / softpipe / swrast)."""
    name = renderer_name(ctx).lower()
    return any(s in name for s in _SOFTWARE)
