"""Add-on preferences (Edit > Preferences > Add-ons > Trapeze)."""

from __future__ import annotations

from types import SimpleNamespace

import bpy
from bpy.props import FloatProperty, IntProperty

#: The extension's own package name (``bl_ext.<repo>.trapeze`` as Blender loads it).
ROOT_PACKAGE = __package__.rpartition(".")[0]

DEFAULTS = SimpleNamespace(hit_radius_px=12.0, precision_factor=0.1, magnifier_px=160, magnifier_zoom=4.0)


class TRAPEZE_AP_preferences(bpy.types.AddonPreferences):
    bl_idname = ROOT_PACKAGE

    hit_radius_px: FloatProperty(
        name="Grab radius", default=DEFAULTS.hit_radius_px, min=2.0, max=60.0, subtype="PIXEL",
        description="How close (screen pixels) a click must be to a mark to drag it",
    )
    precision_factor: FloatProperty(
        name="Precision drag", default=DEFAULTS.precision_factor, min=0.01, max=1.0,
        description="How much slower a mark moves while Shift is held",
    )
    magnifier_px: IntProperty(
        name="Magnifier size", default=DEFAULTS.magnifier_px, min=40, max=600, subtype="PIXEL",
        description="Side of the magnifier shown while dragging (screen pixels)",
    )
    magnifier_zoom: FloatProperty(
        name="Magnifier zoom", default=DEFAULTS.magnifier_zoom, min=1.0, max=32.0,
        description="Screen pixels per photo pixel in the magnifier",
    )

    def draw(self, _context):
        col = self.layout.column()
        for name in vars(DEFAULTS):  # every preference, in the order DEFAULTS lists them
            col.prop(self, name)


def get_prefs(context=None):
    """The add-on's preferences, or the defaults when they cannot be reached."""
    try:
        ctx = context if context is not None else bpy.context
        addon = ctx.preferences.addons.get(ROOT_PACKAGE)
    except AttributeError:
        addon = None
    return addon.preferences if addon is not None and addon.preferences is not None else DEFAULTS


CLASSES = (TRAPEZE_AP_preferences,)

# Each module registers its own classes (in order; unregistered in reverse).
register, unregister = bpy.utils.register_classes_factory(CLASSES)
