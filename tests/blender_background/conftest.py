# Scripts here run inside a real Blender (tools/blender_tier.py), not pytest.
collect_ignore_glob = ["*.py"]
