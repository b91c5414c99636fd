# Scripts here run in the real UI inside a real Blender (tools/blender_tier.py), not pytest.
collect_ignore_glob = ["*.py"]
