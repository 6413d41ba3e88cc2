# Two entry points for a fresh machine with Python 3.11:
#   make repro   create .venv, install, register the kernel, run the whole DVC pipeline
#   make test    create .venv if needed, run the test suite (two processes, then the wall-clock tests)
PYTHON ?= python3.11
VENV   ?= .venv
BIN     = $(VENV)/bin

.PHONY: repro test env kernel lint bench clean-venv

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

# constraints.txt: the exact library versions behind dvc.lock (README: Reproducibility).
$(VENV)/.installed: pyproject.toml constraints.txt | $(BIN)/python
	$(BIN)/pip install --quiet -c constraints.txt -e '.[dev]'
	$(MAKE) kernel
	touch $@

env: $(VENV)/.installed

# The pipeline's kernel, with the numerical pins of paperlib.numerics (README: Reproducibility).
kernel: | $(BIN)/python
	$(BIN)/python -m paperlib.numerics

repro: env
	PATH="$(CURDIR)/$(BIN):$$PATH" $(BIN)/dvc repro

# The tests in TEST_WORKERS processes, a test file each at a time (pytest-xdist), then the
# wall-clock ones (marker realtime: MAVLink flights, failsafe timeouts) alone, unloaded.
TEST_WORKERS ?= 2
test: env
	$(BIN)/ruff check src tests benchmarks
	PATH="$(CURDIR)/$(BIN):$$PATH" $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder -m "not realtime"
	PATH="$(CURDIR)/$(BIN):$$PATH" $(BIN)/python -m pytest -q -m realtime

bench: env
	$(BIN)/python benchmarks/planner.py
	$(BIN)/python benchmarks/tolerance.py -n 40
	$(BIN)/python benchmarks/yaw_turn.py
	$(BIN)/python benchmarks/hover_failures.py

clean-venv:
	rm -rf $(VENV)
