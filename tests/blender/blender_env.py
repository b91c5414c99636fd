"""Load Trapeze in bpy the way Blender does (shared by conftest.py and the subprocess scripts).

Call :func:`prepare` BEFORE ``import bpy``: bpy reads BLENDER_USER_RESOURCES
once, at import. Then :func:`enable` links the source tree as the extension
``bl_ext.user_default.trapeze`` and enables it.
"""

from __future__ import annotations

import os
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
MODULE = "bl_ext.user_default.trapeze"


def prepare(user_resources: str | None = None) -> str:
    if "bpy" in sys.modules:
        return os.environ.get("BLENDER_USER_RESOURCES", "")
    path = user_resources or tempfile.mkdtemp(prefix="trapeze-blender-")
    os.environ["BLENDER_USER_RESOURCES"] = path
    return path


def enable(source_dir: str = ROOT):
    """Link ``source_dir`` into the user extensions as ``trapeze`` and enable it; returns the module."""
    import bpy  # first: it puts Blender's own modules (addon_utils) on sys.path
    import addon_utils

    ext_dir = bpy.utils.user_resource("EXTENSIONS", path="user_default", create=True)
    link = os.path.join(ext_dir, "trapeze")
    if not os.path.lexists(link):
        os.symlink(source_dir, link, target_is_directory=True)
    # Blender only looks for extensions it knows of: refresh the repository's listing.
    mod = addon_utils.enable(MODULE, default_set=True, handle_error=_raise)
    if mod is None:
        raise RuntimeError(f"{MODULE} did not enable")
    return mod


def _raise(ex):
    raise ex


def disable() -> None:
    import bpy  # noqa: F401
    import addon_utils

    addon_utils.disable(MODULE, default_set=True, handle_error=_raise)
