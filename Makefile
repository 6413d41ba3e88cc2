# Two entry points for a fresh machine with Python 3.11:
#   make repro   create .venv, install, register the kernel, run the whole DVC pipeline
#   make test    create .venv if needed, run the test suite
PYTHON ?= python3.11
VENV   ?= .venv
BIN     = $(VENV)/bin

# The pipeline's Jupyter kernel pins the numerical code paths (README: Reproducibility):
# float sums depend on the BLAS kernel, SIMD width and thread split that each library picks
# for the CPU at hand, and a flown trajectory amplifies a last-bit difference until
# DAgger relabels other states. On x86-64 with AVX2 and FMA every library is told to use
# its AVX2 path and OpenBLAS one thread, so any such CPU computes the same numbers.
AVX2 := $(shell grep -qw avx2 /proc/cpuinfo 2>/dev/null && grep -qw fma /proc/cpuinfo && echo yes)
ifeq ($(AVX2),yes)
KERNEL_ENV = --env OPENBLAS_CORETYPE Haswell --env OPENBLAS_NUM_THREADS 1 \
	--env MKL_CBWR AVX2 --env ATEN_CPU_CAPABILITY avx2 \
	--env NPY_DISABLE_CPU_FEATURES "X86_V4 AVX512_ICL AVX512_SPR"
endif

.PHONY: repro test env kernel lint bench clean-venv

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/pip install --quiet -e '.[dev]'
	$(MAKE) kernel
	touch $@

env: $(VENV)/.installed

kernel: | $(BIN)/python
	$(BIN)/python -m ipykernel install --sys-prefix --name python3 \
		--display-name "Python 3 (paperlib)" $(KERNEL_ENV)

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
