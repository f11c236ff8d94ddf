# Quick start (see README):  make bench   |   make test
# Both targets create .venv on first use (torch 2.13.0 CPU first, then the package
# with all extras) and are idempotent: a second run reuses the environment.
PY ?= python3
VENV := .venv
STAMP := $(VENV)/.ztt-installed

.PHONY: setup bench test lint clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(VENV)/bin/python -m pip install -q --upgrade pip
	$(VENV)/bin/python -m pip install -q torch==2.13.0
	$(VENV)/bin/python -m pip install -q -e ".[all]"
	touch $(STAMP)

setup: $(STAMP)

bench: $(STAMP)
	$(VENV)/bin/ztt bench

test: $(STAMP)
	$(VENV)/bin/python -m pytest -n 2 -q

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) results .pytest_cache
