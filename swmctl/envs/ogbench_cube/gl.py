"""Pick an OpenGL backend for MuJoCo before MuJoCo is imported.

MuJoCo reads ``MUJOCO_GL`` once, when ``mujoco`` is first imported; unset, it tries GLFW, which
needs a display and fails on a headless machine. So every path into MuJoCo in this package goes
through :func:`import_mujoco`, which chooses a backend first.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from types import ModuleType
from typing import Iterator

from swmctl.errors import SwmctlError

# Backends tried, in order, when the user has not set MUJOCO_GL, with the shared libraries that
# must load for each and the Debian packages that provide them.
BACKEND_LIBS: dict[str, tuple[str, ...]] = {
    "egl": ("libEGL.so.1", "libEGL.so"),
    "osmesa": ("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so"),
}
DEBIAN_PACKAGES: dict[str, str] = {"egl": "libegl1 libgl1-mesa-dri", "osmesa": "libosmesa6"}


def no_gl_message(detail: str = "") -> str:
    """The one-line error shown when no OpenGL backend works."""
    msg = ("no OpenGL backend for MuJoCo rendering could be loaded (MUJOCO_GL="
           f"{os.environ.get('MUJOCO_GL', '<unset>')}); install the Debian packages "
           f"'{DEBIAN_PACKAGES['egl']}' (MUJOCO_GL=egl) or '{DEBIAN_PACKAGES['osmesa']}' (MUJOCO_GL=osmesa)")
    if detail:
        msg += f" [{' '.join(detail.split())}]"
    return msg


def _loadable(backend: str) -> bool:
    for lib in BACKEND_LIBS.get(backend, ()):
        try:
            ctypes.CDLL(lib)
            return True
        except OSError:
            continue
    return False


def ensure_gl() -> str:
    """Set ``MUJOCO_GL`` (egl, else osmesa) unless the user set it; return the backend in use.

    Raises :class:`SwmctlError` when neither backend's libraries load.
    """
    user = os.environ.get("MUJOCO_GL", "").strip()
    if "mujoco" in sys.modules:
        # Too late to choose: MuJoCo already read MUJOCO_GL. Physics still works; rendering fails
        # later with the hint added by gl_errors.
        return user
    if user:
        return user  # respected as given; a wrong value fails in import_mujoco with a clear message
    for backend in BACKEND_LIBS:
        if _loadable(backend):
            os.environ["MUJOCO_GL"] = backend
            return backend
    raise SwmctlError(no_gl_message())


def import_mujoco() -> ModuleType:
    """Import ``mujoco`` after choosing a GL backend; GL problems become one-line SwmctlErrors."""
    ensure_gl()
    try:
        import mujoco
    except (ImportError, RuntimeError, OSError, AttributeError) as e:
        raise SwmctlError(no_gl_message(f"{type(e).__name__}: {e}")) from None
    return mujoco


@contextlib.contextmanager
def gl_errors() -> Iterator[None]:
    """Turn a failure to create a GL context (inside the block) into the one-line SwmctlError."""
    mujoco = import_mujoco()
    try:
        yield
    except (mujoco.FatalError, RuntimeError, AttributeError, OSError) as e:
        hint = ""
        if not os.environ.get("MUJOCO_GL"):
            hint = " (mujoco was imported before swmctl could set MUJOCO_GL: set it in the environment)"
        raise SwmctlError(no_gl_message(f"{type(e).__name__}: {e}{hint}")) from None


def import_ogbench_cube_env() -> type:
    """OGBench's ``CubeEnv`` class (imports MuJoCo, so a GL backend is chosen first)."""
    import_mujoco()
    from ogbench.manipspace.envs.cube_env import CubeEnv

    return CubeEnv
