"""Blender operators: thin translators between Blender state and trapeze.core.

Operators (all report a core.TrapezeError as one ERROR line and return
CANCELLED with the scene unchanged; those that change the scene have
``bl_options = {'REGISTER', 'UNDO'}``; repeated warnings of one kind come as
one WARNING with a count; a file path "//name" in a .blend not yet saved is
refused, not taken from Blender's working folder):

``trapeze.import_project(filepath)``    read a project file into the scene
                                        (replaces its Trapeze data; images
                                        relative to the file; a missing image is
                                        a WARNING, the photo is kept). Also in
                                        File > Import. Refused before the scene
                                        changes: any file the core cannot read
                                        ("could not read FILE: reason"), an id
                                        with a NUL or a lone surrogate, a photo
                                        size outside Blender's 4 to 65536
                                        pixels, an image path over 1023 bytes, a
                                        prior beyond its property's range, more
                                        than 1,000 photos, 1,000 shapes or 50,000
                                        marks (``scene_io.MAX_PHOTOS``...). An id
                                        longer than a Blender name (63 bytes
                                        before 5.0, 255 since) is kept whole in
                                        the Trapeze data; only the object named
                                        after it is cut (a WARNING).
``trapeze.export_project(filepath)``    write the scene as a project file
                                        (lossless; image paths made relative to
                                        the new file; a face without corners yet
                                        is left out, a WARNING). What it writes
                                        passes the import's own checks, so it
                                        imports again. Also in File > Export.
``trapeze.import_fspy(filepath)``      read an fSpy project (.fspy) into the scene
                                        (core.io.fspy's mapping: lines sets, priors,
                                        the photo's frame); the embedded photo is
                                        written beside a saved .blend, else to a
                                        temporary folder and packed into the
                                        .blend. Also in File > Import. A refused
                                        file changes nothing.
``trapeze.load_result(filepath)``       apply a trapeze.result file (e.g. from
                                        the command line) to the photo cameras:
                                        all or nothing (numbers finite in single
                                        precision, R a rotation to 1e-6, K upper
                                        triangular with positive focal lengths),
                                        and only a result of the scene's project:
                                        it places a photo, its photos and the
                                        shapes it solved are the scene's, of the
                                        same kinds, marked with the same labels
``trapeze.add_photo(filepath, photo_id='', camera='')``
                                        a camera object named after the photo,
                                        the image as a STRETCH background,
                                        render size = the image's; a new camera
                                        body unless ``camera`` names one
``trapeze.remove_photo(photo_id='')``   the photo, its camera object, its marks
``trapeze.activate_photo(photo_id='', view=True)``
                                        scene camera, render size, pixel aspect
                                        follow the photo; camera view in the 3D view
``trapeze.restore_photo_camera(photo_id='')``
                                        a photo whose camera object was deleted
                                        gets it back (image, render settings,
                                        the stored solve's camera); marks and
                                        priors are kept. Solve, Load Result and
                                        Build Scene do this too (a WARNING).
``trapeze.add_camera(name='camera', assign=False)``, ``trapeze.remove_camera(name='')``
``trapeze.add_shape(kind='PARALLELEPIPED'|'TRAPEZIUM'|'LINES'|'POINT'|'FACE',
                    preset='NONE'|'RECTANGLE'|'PARALLELOGRAM'|'RHOMBUS'|'SQUARE', name='')``
                                        named "box", the preset ("trapezium",
                                        "rectangle"...), "lines", "point", "face";
                                        unmarked, it changes no result
``trapeze.remove_shape(name='')``, ``trapeze.clear_marks(name='', photo_id='')``
``trapeze.solve()``                     marks + priors -> core.solve -> every
                                        solved photo camera: lens, sensor
                                        (HORIZONTAL fit), shift, pose; pixel
                                        aspect on the render settings of the
                                        active photo; result in scene.trapeze.result.
                                        Scene units are never changed.
``trapeze.build_scene(solve=False, bake=False, bake_size=1024)``
                                        the ``Trapeze`` collection: photo cameras,
                                        a mesh per solved shape (named after
                                        it), each face textured by projecting
                                        the photo that sees it best (neutral
                                        where none does); ``bake``: one image
                                        per object with UVs instead. Updates in
                                        place on a second run; solves first when
                                        the stored result does not answer the
                                        project as it is now (``result_io.
                                        result_is_current``: a script's rename or
                                        marks too); a missing image is a WARNING;
                                        ``bake_size`` outside 16..16384 (from a
                                        script) is refused, not clamped. See
                                        ``addon/scene_builder.py``.
``trapeze.mark(shape_type='BOX'|'TRAPEZIUM'|'RECTANGLE'|'PARALLELOGRAM'|'RHOMBUS'|
               'SQUARE'|'LINES'|'EDIT', shape='', line_direction='X'|'Y'|'Z'|'FREE')``
                                        the modal marking tool in camera view;
                                        ``shape`` marks an existing shape in the
                                        active photo. Keys: left click corner or
                                        drag a mark, Shift precision, S skip a
                                        hidden box corner, Backspace undo corner,
                                        Enter finish shape / leave, N new shape,
                                        Esc/right-click cancel shape / put a
                                        dragged mark back / leave. Lines: press,
                                        drag and release along an edge for a
                                        segment (into the set of
                                        ``line_direction``, or ``shape``),
                                        Ctrl+click a line for one more point on
                                        it, N a new set. Each finished shape,
                                        segment, point or drag is one undo step.

``trapeze.detect_lines(scope='ACTIVE'|'ALL')``
                                        the photo's own straight edges grouped
                                        into lines sets (``core.detect_lines``,
                                        ``addon/detection.py``): the active
                                        photo, or every photo with an image and
                                        no hand-marked lines; a photo's earlier
                                        detected lines are replaced. Modal from
                                        the sidebar (progress, Esc cancels with
                                        nothing changed), one undo step; then
                                        the live solve. A photo without two
                                        directions: "found no two vanishing
                                        directions in photo 'x': mark lines by hand".
``trapeze.clear_detected(scope='ALL'|'ACTIVE')``
                                        remove the detected lines sets (the
                                        file's ``"source": "detected"``); hand
                                        marks stay

Modules: ``common`` (reporting), ``project_io``, ``import_fspy``, ``edit``, ``solve``,
``build``, ``detect`` (Detect Lines: its ``start``, ``handle``, ``finish`` take the operator, context and
event, so tests drive them with stand-ins), ``mark`` (the marking tool's operator: its keymap turns events
into ``addon.mark_tool``'s actions, whose ``start``, ``handle``, ``finish`` take the context and a session,
so tests drive them with stand-ins). Operators
only translate: the scene changes go through ``addon.scene_io`` and
``addon.result_io``; the maths is ``core``'s. Each module registers its own
classes; this file only calls them in order and in reverse.
"""

from . import build, detect, edit, import_fspy, mark, project_io, solve

_MODULES = (project_io, import_fspy, edit, solve, build, mark, detect)


def register():
    for mod in _MODULES:
        mod.register()


def unregister():
    for mod in reversed(_MODULES):
        mod.unregister()
