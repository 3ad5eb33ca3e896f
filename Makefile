# Thermal Twin: two commands for users (make demo, make test), the rest for developers.
PYTHON ?= $(shell command -v python3.11 2>/dev/null || command -v python3)
VENV := .venv
VPY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
DEMO_OUT ?= out/facade

.PHONY: venv test test-all demo demo-real lint extension samples bench clean datasets

venv: $(STAMP)

# Re-run pip whenever the pins change; pip is a no-op when everything is already there.
$(STAMP): requirements.txt requirements-nodeps.txt
	@$(PYTHON) -c 'import sys; assert sys.version_info[:2] == (3, 11), "Thermal Twin needs Python 3.11 (the bpy module pins it), found " + sys.version' 
	test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	$(VPY) -m pip install --quiet --disable-pip-version-check --no-deps --ignore-requires-python -r requirements-nodeps.txt
	touch $@

# The real datasets (datasets/sources.json): checked where they are, fetched at pinned commits where not.
datasets: venv
	$(VPY) tools/datasets.py

# make test leaves out the tests marked slow (pyproject.toml): long ones whose claims faster tests
# in this run also hold (each says which). make test-all runs every test.
test: venv datasets
	$(VPY) -m pytest -m "not slow"

test-all: venv datasets
	$(VPY) -m pytest

lint: venv
	$(VENV)/bin/ruff check .

# The demo uses the projection engine (the same samples as the CameraLight bake, computed on the CPU).
demo: venv
	$(VPY) -m thermal_addon bake sample_scenes/facade/survey.toml --out $(DEMO_OUT) --resolution 1024 --engine projection
	@echo "Demo outputs: $(DEMO_OUT)/ (temperature.exr, views.exr, std.exr, raw.exr, report.json, preview.png, thermal_twin.blend)"

# The real DJI survey (dji-thermal-cli converts its R-JPEGs to degrees C like DJI's SDK).
demo-real: venv datasets
	$(VPY) tools/demo_real.py --out out/dji_real

extension: venv
	$(VPY) tools/build_extension.py --out dist

samples: venv
	$(VPY) -m sample_scenes.tiny.generate
	$(VPY) -m sample_scenes.facade.generate
	$(VPY) -m sample_scenes.facade_points.generate
	$(VPY) -m sample_scenes.facade_pairs.generate
	$(VPY) -m sample_scenes.plate.generate

clean:
	rm -rf dist wheels out .pytest_cache
