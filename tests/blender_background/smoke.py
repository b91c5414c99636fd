"""Background smoke test of the Blender 4.3 tier: install the extension zip
in a real Blender, check it is enabled, disable it, enable it again.

    tools/blender_tier.py background tests/blender_background/smoke.py --zip dist/...zip

Needs no scipy when the zip bundles none and the add-on's registration does
not import the solver; with a bundled cp313 scipy wheel it also checks that
the add-on's scipy is the bundled one.
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import addon_utils  # noqa: E402
import bpy  # noqa: E402

import bgtest  # noqa: E402
from bgtest import MODULE, check  # noqa: E402


def scenario(args):
    import numpy

    print(f"Blender {bpy.app.version_string}, Python {sys.version.split()[0]}, numpy {numpy.__version__}")
    user = os.environ.get("BLENDER_USER_RESOURCES", "")
    check(user, "BLENDER_USER_RESOURCES is not set: the run would write into the root's home")
    ext_dir = bpy.utils.user_resource("EXTENSIONS", path="user_default")
    check(ext_dir.startswith(user), f"extensions go to {ext_dir}, outside {user}")

    bgtest.install_extension(args.zip)
    installed = os.path.join(ext_dir, "trapeze")
    check(os.path.isfile(os.path.join(installed, "blender_manifest.toml")), f"nothing installed in {installed}")
    mod = sys.modules.get(MODULE)
    check(mod is not None and hasattr(mod, "register"), f"{MODULE} is not imported")
    print(f"installed and enabled {MODULE} from {args.zip} into {installed}")

    site = os.path.join(bpy.utils.user_resource("EXTENSIONS"), ".local", "lib",
                        f"python{sys.version_info.major}.{sys.version_info.minor}", "site-packages")
    if os.path.isdir(os.path.join(site, "scipy")):
        import scipy

        check(os.path.realpath(scipy.__file__).startswith(os.path.realpath(site)),
              f"scipy comes from {scipy.__file__}, not the bundled wheel in {site}")
        print(f"bundled scipy {scipy.__version__} from {site}")
    else:
        print("the zip bundles no scipy wheel for this Python")

    addon_utils.disable(MODULE, default_set=True)
    check(MODULE not in bpy.context.preferences.addons, f"{MODULE} still enabled after disable")
    addon_utils.enable(MODULE, default_set=True)
    check(MODULE in bpy.context.preferences.addons, f"{MODULE} not enabled again")
    print("disable and enable again: ok")


bgtest.main(scenario)
