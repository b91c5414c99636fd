"""`trapeze build` from a Blender install:

    blender --background --python examples/blender_build.py -- PROJECT.json -o SCENE.blend [--render DIR] [--bake]

Runs the same code as ``trapeze build`` (``cli.blender_main``). Trapeze is
found, in this order:

1. the installed extension (Edit > Preferences > Get Extensions > Install
   from Disk, any repository), enabled for this run if it is not already;
2. the Trapeze checkout this script sits in (``..``), imported as the
   package ``trapeze`` - it needs scipy in Blender's Python, which the
   extension's zip bundles and a plain Blender does not have.

Without this file, with the extension installed, one line does the same:

    blender --background --python-expr "import bl_ext.user_default.trapeze.cli as t, sys; sys.exit(t.blender_main())" -- PROJECT.json -o SCENE.blend

Exit status as ``trapeze build``: 0 built, 2 refused (one line on stderr), 1 a bug.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))


def _installed_extension():
    """The enabled (or enabled now) Trapeze extension's cli module, or None."""
    try:
        import addon_utils
    except ImportError:  # the bpy module outside Blender before bpy is imported
        return None
    for mod in addon_utils.modules(refresh=False):
        name = mod.__name__
        if name.startswith("bl_ext.") and name.rsplit(".", 1)[-1] == "trapeze":
            if name not in sys.modules or not hasattr(sys.modules.get(name), "register"):
                addon_utils.enable(name, default_set=False)
            try:
                return importlib.import_module(name + ".cli")
            except ImportError:
                return None
    return None


def _checkout():
    """The checkout's cli module, its root imported as the package ``trapeze``."""
    root = os.path.dirname(HERE)
    if "trapeze" not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            "trapeze", os.path.join(root, "__init__.py"), submodule_search_locations=[root]
        )
        module = importlib.util.module_from_spec(spec)
        sys.modules["trapeze"] = module
        spec.loader.exec_module(module)
    return importlib.import_module("trapeze.cli")


def main() -> int:
    if "bpy" not in sys.modules and "BLENDER_USER_RESOURCES" not in os.environ:
        # not inside Blender (which imports bpy before running scripts) but the bpy module:
        # keep it out of the user's Blender configuration
        import tempfile

        os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="trapeze-blender-")
    try:
        import bpy  # noqa: F401  (inside Blender: always there)
    except ImportError:
        print("blender_build.py: run it with Blender: blender --background --python examples/blender_build.py "
              "-- PROJECT.json -o SCENE.blend", file=sys.stderr)
        return 2
    cli = _installed_extension()
    if cli is None:
        try:
            import scipy  # noqa: F401
        except ImportError:
            print("trapeze: error: scipy is missing from Blender's Python and the Trapeze extension is not installed: "
                  "install the extension's zip (Edit > Preferences > Get Extensions > Install from Disk), "
                  "it bundles scipy", file=sys.stderr)
            return 2
        cli = _checkout()
    return cli.blender_main()


if __name__ == "__main__":
    sys.exit(main())
