"""OpenGL back-end checks for headless rendering (``MUJOCO_GL``), run before any GL context exists.

Two machine-level failures are caught here rather than left to surface as crashes:

* **EGL/OSMesa then triton.** Mesa's software drivers (llvmpipe) load their own ``libLLVM``
  when the first EGL or OSMesa context is created. Loading triton's C extension afterwards
  (``triton._C.libtriton``, which bundles a different LLVM) segfaults in ``import triton``,
  and Stable-Baselines3 imports triton through ``torch._dynamo`` when it builds an optimiser
  (``PPO.load``). Loading triton *first* works (checked with torch 2.14.1 + triton 3.8.0 and
  Mesa 22 EGL); closing the renderer first or ``GALLIUM_DRIVER=softpipe`` do not. So when a
  rendering env is built with one of those back-ends and triton is installed, it is imported
  here, before the context (0.2 s, once per process).
* **Missing system libraries.** With ``MUJOCO_GL=osmesa`` and no libOSMesa, ``import mujoco``
  fails deep inside PyOpenGL with ``AttributeError: 'NoneType' object has no attribute
  'glGetError'``; :func:`check_backend` names the Debian package instead.
"""

from __future__ import annotations

import ctypes.util
import importlib
import importlib.util
import os

# Back-end -> (shared library PyOpenGL loads, Debian packages that provide it).
SYSTEM_LIBRARIES = {
    "egl": ("EGL", "libegl1 libgl1-mesa-dri"),
    "osmesa": ("OSMesa", "libosmesa6"),
}
_MESA_BACKENDS = ("egl", "osmesa")


def backend() -> str | None:
    """The OpenGL back-end requested through ``MUJOCO_GL`` (lower case), or ``None``."""
    value = os.environ.get("MUJOCO_GL")
    return value.lower() if value else None


def check_backend(backends: tuple[str, ...] = tuple(SYSTEM_LIBRARIES)) -> None:
    """Raise ``ImportError`` naming the missing system package if ``MUJOCO_GL`` is one of
    ``backends`` and its library is absent."""
    name = backend()
    if name not in backends:
        return
    library, packages = SYSTEM_LIBRARIES[name]
    if ctypes.util.find_library(library) is None:
        raise ImportError(
            f"MUJOCO_GL={name} needs the system library lib{library}, which is not installed: "
            f"apt-get install {packages} (or set MUJOCO_GL to another back-end: egl, osmesa, glfw)"
        )


def prepare_rendering() -> None:
    """Call before the first GL context of the process: checks the back-end, preloads triton."""
    check_backend()
    if backend() in _MESA_BACKENDS and importlib.util.find_spec("triton") is not None:
        try:
            importlib.import_module("triton")  # before Mesa's libLLVM: see the module docstring
        except Exception:  # noqa: BLE001 - a broken triton install is torch's problem, not rendering's
            pass
