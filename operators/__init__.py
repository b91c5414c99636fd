"""Blender operators: thin translators between Blender state and trapeze.core."""


def register():
    pass


def unregister():
    pass
