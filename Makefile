# Two commands do all the set-up on a fresh Debian machine:
#   make demo   install everything, then run presets/demo.yaml into outputs/demo
#   make test   install everything, then run the test suite on Taichi's CPU backend
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# Debian packages: the Vulkan loader and Mesa's software driver let GGUI render
# offscreen without a GPU; xvfb + xdotool drive the viewer test; lammps reads the
# exported data file in the export test.
DEBS      := libvulkan1 mesa-vulkan-drivers
TEST_DEBS := xvfb xdotool xauth lammps

.PHONY: demo test install system-deps system-test-deps bench clean

install: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip "setuptools>=77"   # the wheel test builds offline (tests/test_package.py)
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

system-deps:
	@sh tools/debs.sh $(DEBS)

system-test-deps:
	@sh tools/debs.sh $(DEBS) $(TEST_DEBS)

demo: install system-deps
	$(VENV)/bin/workbench run presets/demo.yaml --out outputs/demo

test: install system-test-deps
	$(VENV)/bin/python -m pytest -q --durations=15 tests

bench: install
	$(VENV)/bin/workbench bench

clean:
	rm -rf $(VENV) .pytest_cache
