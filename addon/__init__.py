"""Blender-side state and UI: properties, sidebar panels, preferences, overlays."""


def register():
    pass


def unregister():
    pass
