# GraspZoo: `make demo` and `make test` set everything up from nothing (a .venv in this folder).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.graspzoo-installed
DEMO   := checkpoints/demo

.PHONY: venv demo test readme-check bench clean

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@# a venv made before the 3d extra moved to open3d-cpu: drop the full build first (both own open3d/)
	@if [ "$$(uname -sm)" = "Linux x86_64" ] && $(PY) -m pip show -q open3d >/dev/null 2>&1 \
	    && ! $(PY) -m pip show -q open3d-cpu >/dev/null 2>&1; then $(PY) -m pip uninstall -y -q open3d; fi
	$(PY) -m pip install --quiet --disable-pip-version-check -e ".[dev,sim,export,3d,wandb]"
	@touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	rm -rf $(DEMO)
	$(PY) -m zoo fit experiment=demo run_dir=$(DEMO)
	$(PY) -m zoo data make synthetic_planar --out $(DEMO)/scenes --n 1 --size 300x300 --seed 7 --depth z
	$(PY) -m zoo predict ckpt=$(DEMO)/checkpoints/last.ckpt input=$(DEMO)/scenes/01/pcd0100d.tiff output=$(DEMO)/overlay.png
	@echo "demo: checkpoint $(DEMO)/checkpoints/last.ckpt, overlay $(DEMO)/overlay.png"

# two test processes by default (the suite is mostly single-threaded CLI runs); TEST_WORKERS=0 runs in one
TEST_WORKERS ?= 2
test: $(STAMP)
	$(PY) -m pytest -q -n $(TEST_WORKERS)

# every command README.md and docs/*.md show, run at smoke size (tests/test_readme_commands.py; the cheap ones are in `make test`)
readme-check: $(STAMP)
	$(PY) -m pytest -q -n $(TEST_WORKERS) -m slow tests/test_readme_commands.py

bench: $(STAMP)
	$(PY) benchmarks/run_all.py

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis benchmarks/out
