"""What differs between the Blender releases Trapeze supports (4.2 LTS to 5.3), in one place.

Every version-dependent code path of the add-on asks this module; the maths
in ``core`` takes the answer as a plain argument and never sees a version.

Camera view framing (Blender 5.3). Up to 5.2 the 3D view's camera view maps
the region's width (or height, by the camera's sensor fit against the
region's own shape) to the camera's sensor at zoom factor 1. Blender 5.3
fits the render frame inside the region instead, by the render aspect
(``BKE_camera_params_from_view3d`` sets ``aspect_override`` and
``BKE_camera_params_compute_viewplane`` uses ``BKE_camera_frame_size``;
``versioning_503.cc``'s ``do_versioning_camera_view_zoom`` converts older
files to it). :func:`camera_view_fits_render_aspect` says which rule the
running Blender uses; ``core.tool.marking.camera_border`` implements both.

Exit of the bpy module (Blender 4.2 and 4.5). There, a Python function given
to ``bpy.props`` as a callback (``update=``) keeps one reference that is never
released, not even by unregistering the class (measured: its reference count
stays one up in bpy 4.2.23 and 4.5.17; in 5.0.1 it drops back). The function
keeps its module's globals alive, and they hold ``bpy``: the bpy module is
then never freed, so the exit that Blender runs when it is freed
(``bpy_module_free``) never runs, and at process exit Blender's static
space-type list frees Python classes after Python is gone: a segmentation
fault after all work is done (``trapeze build`` exiting -11 after writing its
.blend; in 4.5 a hang instead, in the sound thread's static destructor).
:func:`install_exit_fix` disables the extension at interpreter exit, while
Python still runs, then drops the ``bpy`` name from the extension's own module
globals and empties typing's generic-alias caches (which pin bpy the same way,
measured after scipy's import and a glTF export), so nothing keeps bpy and
Blender's exit runs as it should.
"""

from __future__ import annotations

import atexit
import sys

#: The first release whose camera view fits the render frame by the render aspect.
CAMERA_FRAME_FIT_SINCE = (5, 3, 0)
#: The first release that releases bpy.props callbacks (no crash at the bpy module's exit).
PROPS_CALLBACKS_RELEASED_SINCE = (5, 0, 0)


def blender_version() -> tuple:
    # late import: this module releases bpy at exit (below) and holds no bpy name of its own
    import bpy

    return tuple(bpy.app.version)


def camera_view_fits_render_aspect(version=None) -> bool:
    """True when the camera view fits the render frame to the region by the render aspect (5.3 on)."""
    return tuple(version or blender_version()) >= CAMERA_FRAME_FIT_SINCE


def needs_exit_fix(version=None) -> bool:
    return tuple(version or blender_version()) < PROPS_CALLBACKS_RELEASED_SINCE


_EXIT_FIX = {"installed": False}


def install_exit_fix(package: str) -> None:
    """On releases that leak bpy.props callbacks, let the bpy module be freed at exit (see above).

    ``package`` is the extension's module name (``bl_ext.user_default.trapeze``
    or ``trapeze``). Installed once per process; does nothing on 5.0 on.
    """
    if _EXIT_FIX["installed"] or not needs_exit_fix():
        return
    atexit.register(_release_at_exit, package)
    _EXIT_FIX["installed"] = True


def _release_at_exit(package: str) -> None:
    # First unregister, while Python fully runs, so that nothing of ours is left
    # for Blender's own exit to call; then drop the names that pin bpy.
    try:
        # late import: as in blender_version()
        import bpy

        root = sys.modules.get(package)
        if package in bpy.context.preferences.addons:
            # late import: addon_utils exists only in Blender itself, which enabled the extension here
            import addon_utils

            addon_utils.disable(package, default_set=False)
        elif root is not None and hasattr(bpy.types.Scene, "trapeze"):  # registered directly (trapeze build)
            root.unregister()
    except Exception as e:  # noqa: BLE001  (an exit path: say so, and still release bpy below)
        print(f"trapeze: unregistering at exit failed: {e}", file=sys.stderr)
    for name, mod in list(sys.modules.items()):
        if mod is not None and (name == package or name.startswith(package + ".")):
            getattr(mod, "__dict__", {}).pop("bpy", None)
    # typing's caches of parametrised generics hold classes, their methods'
    # globals and so bpy: after scipy is imported, a glTF export (Blender's own
    # exporter) leaves such an entry and the bpy module outlives Python, and
    # 4.5 then hangs at exit in its sound thread's static destructor.
    typing = sys.modules.get("typing")
    for clear in getattr(typing, "_cleanups", ()):
        clear()
