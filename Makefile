# Two entry points for a fresh machine with Python 3.11:
#   make repro   create .venv, install, register the kernel, run the whole DVC pipeline
#   make test    create .venv if needed, run the test suite
PYTHON ?= python3.11
VENV   ?= .venv
BIN     = $(VENV)/bin

.PHONY: repro test env lint bench clean-venv

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/pip install --quiet -e '.[dev]'
	$(BIN)/python -m ipykernel install --sys-prefix --name python3 --display-name "Python 3 (paperlib)"
	touch $@

env: $(VENV)/.installed

repro: env
	PATH="$(CURDIR)/$(BIN):$$PATH" $(BIN)/dvc repro

test: env
	$(BIN)/ruff check src tests benchmarks
	PATH="$(CURDIR)/$(BIN):$$PATH" $(BIN)/python -m pytest -q

bench: env
	$(BIN)/python benchmarks/planner.py
	$(BIN)/python benchmarks/tolerance.py -n 40
	$(BIN)/python benchmarks/yaw_turn.py
	$(BIN)/python benchmarks/hover_failures.py

clean-venv:
	rm -rf $(VENV)
