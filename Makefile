# etswarm — every target creates .venv from pyproject.toml when it is missing.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
# one BLAS thread per process: 2 cores, many small matrices, many agent processes
export OPENBLAS_NUM_THREADS ?= 1
export OMP_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1

.PHONY: test run bench bench-vs lint structure venv clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# everything, in one pytest-xdist pass of 3 workers on the 2 cores: the tests that start processes
# (marker swarm) spend most of their time waiting for real-time steps, so a third worker fills the
# idle CPU. Each swarm module stays on one worker (its shared swarm starts once) and they start
# first, the slow ones at the head (tests/conftest.py); every such test holds on a loaded machine
# (a late message is checked against the replay of what the agents received)
test: $(STAMP)
	$(BIN)/pytest -q -n 3 --dist loadgroup --no-loadscope-reorder

# 5 ms per step: 2 ms (time scale 2) was late on this 2-core machine under load (docs/swarm.md,
# "The verdict"); the report ends with the verdict, and a hint when the pace was not kept
run: $(STAMP)
	$(BIN)/etswarm run paper-example-3 --steps 5000 --time-scale 5

bench: $(STAMP)
	$(BIN)/python -m benchmarks

# the bench of this checkout beside an older commit's (default: the code before issue 12), module
# by module in turns on this machine, with the ratio of each measure (benchmarks/versus.py)
REF ?= a63c138
bench-vs: $(STAMP)
	$(BIN)/python -m benchmarks.versus --ref $(REF)

structure: $(STAMP)
	$(BIN)/python tests/kits/importgraph.py

# mypy reads the layers under their installed names (etswarm.protocol, ...) from a tree of links,
# so every import between them is followed (an editable install's import hook is not)
TYPECHECK := build/typecheck
lint: $(STAMP)
	$(BIN)/ruff check protocol agents scenarios etswarm tests benchmarks
	rm -rf $(TYPECHECK) && mkdir -p $(TYPECHECK)/etswarm
	ln -s $(CURDIR)/etswarm/*.py $(TYPECHECK)/etswarm/
	for d in protocol agents scenarios; do ln -s $(CURDIR)/$$d $(TYPECHECK)/etswarm/$$d; done
	cd $(TYPECHECK) && $(CURDIR)/$(BIN)/mypy -p etswarm.protocol -p etswarm.agents

clean:
	rm -rf $(VENV) build *.egg-info
