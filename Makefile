# The two commands a newcomer runs: `make demo` and `make test`.
# Both create .venv (Python 3.11) when it is missing and install every pinned
# dependency, so nothing relies on what an earlier session installed by hand.

PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: venv test demo bench clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip==24.3.1
	$(PY) -m pip install --quiet -e '.[dev,bench]'
	@touch $@

# On every core: pytest-xdist's workers, one a core (`make test JOBS=0` runs in one process). Each
# worker imports bpy and computes a module's fixture again if it gets some of that module's tests.
JOBS ?= auto
test: $(STAMP)
	$(PY) -m pytest -q -n $(JOBS)

demo: $(STAMP)
	$(PY) examples/demo.py
	@echo "trapeze is installed in $(VENV), not on the PATH: run $(VENV)/bin/trapeze --help, or activate the environment first: . $(VENV)/bin/activate"

bench: $(STAMP)
	$(PY) -m bench

clean:
	rm -rf out build dist .pytest_cache

# --- Blender extension ------------------------------------------------------
# `make extension`: fetch the scipy wheels into wheels/ (git-ignored), stage a
# build copy of the source whose manifest lists them, run Blender's own
# blender_ext.py validate + build --split-platforms: one zip per platform in dist/.
EXT_PLATFORMS ?= linux-x64,windows-x64,macos-x64,macos-arm64

.PHONY: extension
extension: $(STAMP)
	$(PY) tests/blender/build_extension.py --platforms $(EXT_PLATFORMS) --out dist --wheels wheels

# --- Blender versions ---------------------------------------------------------
# `make test-versions`: the add-on tier (tests/blender; under 5.3, NumPy 2, the
# whole suite) under the bpy wheel of
# each supported Blender (4.2 LTS, 4.5 LTS, 5.0, 5.3), each with the Python and
# NumPy that Blender bundles, in its own virtual environment cached outside the
# repository (${XDG_CACHE_HOME:-~/.cache}/trapeze/versions/), re-created when its
# pins change. Needs python3.11 and python3.13 (on PATH or from pyenv). Prints a
# table; fails if any release fails. See docs/testing-blender.md.
.PHONY: test-versions
test-versions:
	python3 tools/test_versions.py

# --- Blender 4.3 test tier --------------------------------------------------
# `make test-blender`: a real Blender (Debian 13's 4.3.2, Python 3.13) in a
# Debian 13 root built once with debootstrap and cached outside the repository
# ($TRAPEZE_BLENDER_ROOT, default /var/cache/trapeze/trixie-root). Needs root.
# Builds the extension zip (make extension, Linux only), then runs the scripts
# in tests/blender_background/ under `blender --background` and those in
# tests/blender_ui/ in the real UI under Xvfb. See docs/testing-blender.md.
.PHONY: test-blender
test-blender:
	python3 tools/blender_tier.py all

# --- README screenshots -------------------------------------------------------
# `make screenshots`: runs the marking, detect and tools scenarios of the Blender tier (needs root,
# like test-blender) and crops their screenshots into docs/img/ (ImageMagick in
# the Debian 13 root), the ones the README shows. Commit the result.
.PHONY: screenshots
screenshots:
	python3 tools/blender_tier.py screenshots
