# The two commands of the README: `make demo` and `make test`. Each sets up .venv when needed, then runs.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.aam-installed
export MUJOCO_GL ?= egl

.PHONY: setup demo test test-fast lint docs bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV) || { echo "make: cannot create a venv; on Debian run: sudo apt-get install python3-venv" >&2; exit 1; }

# torch first, pinned to the CPU wheel, so that no dependency can pull an unpinned (CUDA) build.
$(STAMP): $(BIN)/python pyproject.toml scripts/system_deps.sh
	bash scripts/system_deps.sh
	$(BIN)/python -m pip install --upgrade --quiet pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[dev,figures,distributed,marl,rl,docs,viewer]'
	touch $(STAMP)

setup: $(STAMP)

demo: setup
	$(BIN)/aam run scenarios/three_obstacles.toml --video render/three_obstacles.mp4 --json render/three_obstacles.json \
		--record render/three_obstacles.nc

# both cores: a test file runs on one worker, so its module fixtures are built once
test: setup
	$(BIN)/lint-imports
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet --site-dir build/site
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

test-fast: setup
	$(BIN)/python -m pytest -q -n 2 --dist loadfile -m "not slow"

lint: setup
	$(BIN)/ruff check aam_mujoco tests benchmarks examples
	$(BIN)/lint-imports

# the documentation site (mkdocs.yml) into build/site (ignored); every internal link and docstring checked
docs: setup
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir build/site

bench: setup
	for b in benchmarks/*.py; do $(BIN)/python $$b --quick || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache
