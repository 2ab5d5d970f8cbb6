"""GL backend selection and its errors, each in a fresh interpreter (MuJoCo reads MUJOCO_GL once)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest


def _run(code: str, **env: str | None) -> subprocess.CompletedProcess:
    e = dict(os.environ)
    for k, v in env.items():
        if v is None:
            e.pop(k, None)
        else:
            e[k] = v
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=e, capture_output=True, text=True,
                          timeout=120)


COLLECT = """
    from swmctl.envs import CollectConfig, get_world
    from swmctl.errors import SwmctlError
    w = get_world("ogbench")
    try:
        w.collect_episode(w.check_config(CollectConfig(env="ogbench", policy="random", max_steps=2)), 0)
    except SwmctlError as e:
        print("SWMCTL_ERROR:", e)
        raise SystemExit(2)
"""


def _assert_clear_gl_error(p: subprocess.CompletedProcess) -> None:
    assert p.returncode == 2, p.stderr[-2000:]
    line = [x for x in p.stdout.splitlines() if x.startswith("SWMCTL_ERROR:")]
    assert len(line) == 1
    assert "libegl1 libgl1-mesa-dri" in line[0] and "libosmesa6" in line[0]


def test_invalid_backend_is_a_clear_error() -> None:
    _assert_clear_gl_error(_run(COLLECT, MUJOCO_GL="no-such-backend"))


def test_no_loadable_backend_is_a_clear_error() -> None:
    # Simulate a machine without libEGL and libOSMesa: the probe finds no library to load.
    code = textwrap.dedent("""
        import swmctl.envs.ogbench_cube.gl as gl
        gl.BACKEND_LIBS = {"egl": ("libswmctl-missing-egl.so.1",), "osmesa": ("libswmctl-missing-osmesa.so",)}
    """) + textwrap.dedent(COLLECT)
    p = _run(code, MUJOCO_GL=None)
    _assert_clear_gl_error(p)
    assert "MUJOCO_GL=<unset>" in p.stdout


def test_unset_backend_defaults_to_egl_and_user_value_is_kept() -> None:
    code = """
        import os, swmctl.envs.ogbench_cube.gl as gl
        print("CHOSEN", gl.ensure_gl(), os.environ["MUJOCO_GL"])
    """
    p = _run(code, MUJOCO_GL=None)
    assert p.returncode == 0, p.stderr
    import ctypes

    try:
        ctypes.CDLL("libEGL.so.1")
        assert "CHOSEN egl egl" in p.stdout
    except OSError:
        assert "CHOSEN osmesa osmesa" in p.stdout
    p = _run(code, MUJOCO_GL="osmesa")
    assert "CHOSEN osmesa osmesa" in p.stdout


def test_import_swmctl_does_not_load_mujoco() -> None:
    p = _run("""
        import sys, swmctl, swmctl.envs
        from swmctl.envs import CollectConfig, get_world
        w = get_world("ogbench")
        w.check_config(CollectConfig(env="ogbench", policy="expert", task="reach_red"))
        import swmctl.envs.ogbench_cube.world, swmctl.envs.ogbench_cube.tasks
        print("LOADED", "mujoco" in sys.modules, "ogbench.manipspace.envs.cube_env" in sys.modules)
    """)
    assert p.returncode == 0, p.stderr
    assert "LOADED False False" in p.stdout


@pytest.mark.skipif(sys.platform != "linux", reason="Linux GL backends")
def test_osmesa_without_library_is_a_clear_error() -> None:
    import ctypes

    for lib in ("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so"):
        try:
            ctypes.CDLL(lib)
            pytest.skip("OSMesa is installed here")
        except OSError:
            pass
    _assert_clear_gl_error(_run(COLLECT, MUJOCO_GL="osmesa"))


def test_mujoco_imported_first_without_backend_says_so() -> None:
    p = _run("import mujoco\n" + textwrap.dedent(COLLECT), MUJOCO_GL=None)
    _assert_clear_gl_error(p)
    assert "imported before swmctl" in p.stdout
