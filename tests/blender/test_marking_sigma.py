"""The project's marking_sigma_px survives the add-on: import, solve and export keep it."""

from __future__ import annotations

import json

import scenes
from trapeze import core


def test_marking_sigma_is_kept_by_import_solve_and_export(bscene, tmp_path):
    import bpy

    path, _, _ = scenes.write_project(str(tmp_path), images=True)
    doc = scenes.load_json(path)
    doc["marking_sigma_px"] = 2.5
    with open(path, "w") as f:
        json.dump(doc, f)
    assert bpy.ops.trapeze.import_project(filepath=path) == {"FINISHED"}
    assert bpy.ops.trapeze.solve() == {"FINISHED"}
    result = json.loads(bscene.trapeze.result)
    assert result["sigma_prior_px"] == 2.5 and result["sigma_source"] in ("prior", "prior+residuals")
    out = str(tmp_path / "again.json")
    assert bpy.ops.trapeze.export_project(filepath=out) == {"FINISHED"}
    assert scenes.load_json(out)["marking_sigma_px"] == 2.5
    assert core.load_project(out).marking_sigma_px == 2.5
