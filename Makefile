# etswarm — every target creates .venv from pyproject.toml when it is missing.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
# one BLAS thread per process: 2 cores, many small matrices, many agent processes
export OPENBLAS_NUM_THREADS ?= 1
export OMP_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1

.PHONY: test run bench lint structure venv clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

test: $(STAMP)
	$(BIN)/pytest -q

run: $(STAMP)
	$(BIN)/etswarm run paper-example-3 --steps 10000 --time-scale 2

bench: $(STAMP)
	$(BIN)/python -m benchmarks

structure: $(STAMP)
	$(BIN)/python tests/importgraph.py

lint: $(STAMP)
	$(BIN)/ruff check protocol agents scenarios etswarm tests benchmarks
	$(BIN)/mypy protocol agents

clean:
	rm -rf $(VENV) build *.egg-info
