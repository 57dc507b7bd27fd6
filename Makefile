# Every target installs what it needs first (a virtual environment in .venv), so each works on a fresh clone.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# torch is installed before the package, and only when none is installed: the pinned CPU build on these
# machines, while a machine that already has torch (e.g. a CUDA build) keeps it.
TORCH_SPEC ?= torch==2.13.0
STAMP := $(VENV)/.installed
# the docs extra (Sphinx) is installed by `make docs` only, on top of the rest
DOCS_STAMP := $(VENV)/.installed-docs
export OMP_NUM_THREADS ?= 1

.PHONY: install demo test test-fast docs lint format check-codestyle type commit-checks clean

$(STAMP): setup.cfg pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -c "import torch" 2>/dev/null || $(BIN)/python -m pip install --quiet "$(TORCH_SPEC)"
	$(BIN)/python -m pip install --quiet -e ".[tests]"
	touch $(STAMP)

install: $(STAMP)

$(DOCS_STAMP): $(STAMP) setup.cfg
	$(BIN)/python -m pip install --quiet -e ".[docs]"
	touch $(DOCS_STAMP)

## The main job on an embedded default: a local Pendulum expert dataset, MOORL training, evaluation, saved model
demo: install
	$(BIN)/python -m sb3_moorl.demo

## The whole test suite (what CI runs)
test: install
	$(BIN)/python -m pytest -n 2 --durations=10

## The test suite without the slow end-to-end tests
test-fast: install
	$(BIN)/python -m pytest -n 2 -m "not slow"

## The HTML documentation, docs/_build/html (warnings are errors; -E: every page read again, so none is missed)
docs: $(DOCS_STAMP)
	$(BIN)/python -m sphinx -E -W --keep-going -b html docs docs/_build/html

lint: install
	$(BIN)/ruff check sb3_moorl tests benchmarks scripts docs/conf.py

format: install
	$(BIN)/ruff format sb3_moorl tests benchmarks scripts docs/conf.py
	$(BIN)/ruff check --fix sb3_moorl tests benchmarks scripts docs/conf.py

check-codestyle: install
	$(BIN)/ruff format --check sb3_moorl tests benchmarks scripts docs/conf.py

type: install
	$(BIN)/mypy

commit-checks: check-codestyle lint type

clean:
	rm -rf $(VENV) demo_output docs/_build .pytest_cache .mypy_cache .ruff_cache
