"""Fixtures for the tests that run Trapeze inside bpy (the Blender-as-a-module wheel).

The extension is loaded as Blender loads it: the source tree linked into a
temporary user-extensions folder as ``user_default/trapeze`` and enabled as
``bl_ext.user_default.trapeze``. BLENDER_USER_RESOURCES points at a temporary
folder before bpy is imported, so nothing is written to the user's own config.
"""

from __future__ import annotations

import os
import sys

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
if HERE not in sys.path:
    sys.path.insert(0, HERE)

import blender_env  # noqa: E402

try:
    import importlib.util

    HAVE_BPY = importlib.util.find_spec("bpy") is not None
except ValueError:
    HAVE_BPY = False


def pytest_configure(config):
    config.addinivalue_line("markers", "nobpy: a test in tests/blender that needs no bpy")


def pytest_collection_modifyitems(session, config, items):
    """Blender tests last: once bpy is imported it stays in sys.modules for the whole run."""
    here = os.path.normcase(HERE + os.sep)
    blender = [it for it in items if os.path.normcase(str(it.fspath)).startswith(here)]
    others = [it for it in items if not os.path.normcase(str(it.fspath)).startswith(here)]
    items[:] = others + blender
    for it in blender:
        if "nobpy" not in it.keywords:
            it.add_marker(pytest.mark.blender)


@pytest.fixture(scope="session")
def ext():
    """The enabled extension's module (``bl_ext.user_default.trapeze``)."""
    if not HAVE_BPY:
        pytest.skip("bpy is not installed (make venv installs the pinned wheel)")
    blender_env.prepare()
    mod = blender_env.enable()
    yield mod


@pytest.fixture
def bscene(ext):
    """A fresh, empty Blender file with the extension enabled; returns its scene."""
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    return bpy.context.scene


@pytest.fixture
def extmod(ext):
    """Look up a submodule of the loaded extension: extmod('operators.mark')."""

    def get(name):
        return sys.modules[f"{blender_env.MODULE}.{name}"]

    return get


def view3d_override():
    """``temp_override`` arguments for the file's 3D view (background mode has one window)."""
    import bpy

    win = bpy.context.window_manager.windows[0]
    area = next(a for a in win.screen.areas if a.type == "VIEW_3D")
    region = next(r for r in area.regions if r.type == "WINDOW")
    return {"window": win, "area": area, "region": region}


@pytest.fixture
def ui(bscene):
    return view3d_override()
