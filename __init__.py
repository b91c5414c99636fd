"""Trapeze: cameras and boxes from parallel lines in photos.

This file is the Blender extension's entry point and the root of the
``trapeze`` Python package. It must stay importable without Blender
(``import trapeze.core`` runs it), so Blender modules are imported only
inside :func:`register` and :func:`unregister`.
"""


def register():
    # late import: this file must import without Blender (`import trapeze.core` runs it)
    from . import addon, operators

    addon.register()
    operators.register()


def unregister():
    # late import: as in register()
    from . import addon, operators

    operators.unregister()
    addon.unregister()
