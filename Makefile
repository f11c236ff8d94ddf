# Quick start (see README):  make bench   |   make test
# Each target builds what it needs in .venv on first use and is idempotent: a stamp
# per layer records what is installed, and a second run reuses it.
#   make bench : the package and its core dependencies (numpy, scipy, numba,
#                gymnasium, matplotlib, tqdm): all the benchmark needs.
#   make test  : torch (the one pin below) first, then the package with every extra.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
# The single pin of torch; pyproject.toml only asks torch>=2.2 (for installs outside make).
TORCH_VERSION := 2.13.0
CORE := $(VENV)/.ztt-core
ALL := $(VENV)/.ztt-all

.PHONY: setup bench test lint clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(CORE): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e .
	touch $(CORE)

$(ALL): pyproject.toml $(CORE)
	$(BIN)/python -m pip install -q "torch==$(TORCH_VERSION)"
	$(BIN)/python -m pip install -q -e ".[all]"
	touch $(ALL)

setup: $(ALL)

bench: $(CORE)
	$(BIN)/ztt bench

test: $(ALL)
	$(BIN)/python -m pytest -n 2 -q

lint: $(ALL)
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) results .pytest_cache
