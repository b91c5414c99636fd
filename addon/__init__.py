"""Blender-side state and UI of Trapeze: properties, sidebar panels, preferences, overlays.

Data (all survive save and reopen; marks are in the project file's image pixels)
-------------------------------------------------------------------------------
``scene.trapeze`` (:class:`properties.TRAPEZE_PG_scene`):
    ``photos``        collection of TRAPEZE_PG_photo; ``name`` = photo id,
                      ``object`` (the camera object, named after the id),
                      ``image`` (path as in the project file), ``filepath``
                      (resolved), ``size`` (W, H), ``camera`` (body id),
                      ``pixel_aspect`` (x, y set by a solve), ``solved``
    ``active_photo``  index; setting it makes that photo's camera the scene
                      camera and sets render resolution (100 %) and pixel aspect
    ``cameras``       collection of TRAPEZE_PG_camera (bodies); ``name`` = id;
                      priors ``focal_known``/``focal_px``, ``principal_point``
                      ('CENTER' | 'KNOWN' | 'FREE') and ``principal_point_px``,
                      ``aspect_known``/``aspect`` (fv/fu), ``skew_known``/``skew``;
                      ``implicit`` for a photo's own camera ("@photo:<id>")
    ``active_camera`` index
    ``shapes``        collection of TRAPEZE_PG_shape; ``name`` = id, ``kind``
                      ('TRAPEZIUM' | 'PARALLELEPIPED'), ``preset``, trapezium
                      priors ``use_r/r``, ``use_angle/angle_deg``, ``use_t/t``,
                      ``isosceles``, ``use_length/length``; box priors
                      ``use_angle_ab/angle_ab`` (bc, ca), ``use_length_a/length_a``
                      (b, c), ``use_ratio_b_a/ratio_b_a`` (c_a, c_b); ``marks``:
                      collection of TRAPEZE_PG_mark (``photo``, ``label`` X1..X4
                      or 000..111, ``co`` = (u, v) image pixels); a lines
                      set's ``line_source`` is the file's ``source`` ('' absent,
                      'hand', 'detected': Detect Lines' sets)
    ``active_shape``  index
    ``units``, ``project_dir`` (image paths are relative to it)
    ``result``        the last solve as a trapeze.result JSON document
                      (``result_io.stored_result(scene)`` reads it, cached)
    ``result_project`` the fingerprint of the project it answers
                      (``scene_io.fingerprint``; ``result_io.result_is_current``)
    ``result_stale``  marks, sizes or priors changed since (the properties'
                      update callbacks: the sidebar's warning)
    ``live_solve``, ``show_overlay``, ``show_residuals``, ``snap_marks``  UI toggles
``object.trapeze.photo_id``: the photo a camera object shows ('' otherwise).

Exact numbers: Blender keeps float properties in single precision; every group
also stores the project file's doubles (``exact``), read with
``properties.get_exact(pg, name)``; unknown project-file fields are kept as JSON
in ``extra``/``known_extra`` and written back on export.

Modules, each importing only those above it and core (operators/ sits on top):
``camera_view`` (the active photo's camera, render settings, camera view map),
``properties``, ``preferences``, ``scene_io`` (scene <-> core.Project; the
scene-change API every operator uses: ``add_shape``, ``remove_shape``,
``remove_photo``, ``set_marks``, ``invalidate``, ``unique_id``), ``result_io``
(the stored result, typed and cached; a Result onto the photo cameras; ``solve_scene``),
``draw_gpu``/``overlay``, ``pixels`` (an image's pixels sRGB-encoded whatever its format),
``snapping`` (a photo's pixels for ``core.image.snap``), ``mark_edits``/``mark_tool``
(the marking tool: each action's scene edits; its states and events),
``detection`` (Detect Lines: a photo's pixels and priors to ``core.detect_lines``, its sets into the scene),
``panels``, ``scene_builder``/``scene_render``/``batch``.

Sidebar (View3D > Sidebar > Trapeze): panels TRAPEZE_PT_photos, _cameras,
_shapes, _solve (Solve, Build Scene), _file. Preferences: grab radius, precision factor, magnifier.
Building the scene (no classes to register): ``scene_builder`` (the Trapeze
collection: cameras, meshes, projected or baked textures; ``plan_build`` then
``apply_build``), ``scene_render`` (check renders, side-by-side PNGs) and
``batch`` (``trapeze build``: project file -> .blend).
The overlay (``overlay.overlay_items`` computes, ``draw_gpu`` draws) shows the
active photo's marks in camera view: parallel sides in orange, box edges by
axis (a red, b green, c blue), corner labels, residuals coloured by size.
"""

from . import compat, overlay, panels, preferences, properties

# Each module owns its classes and its register()/unregister(); this file only
# calls them in order and undoes them in reverse.
_MODULES = (properties, preferences, panels, overlay)


def register():
    for mod in _MODULES:
        mod.register()
    compat.install_exit_fix(__package__.rpartition(".")[0])


def unregister():
    for mod in reversed(_MODULES):
        mod.unregister()
