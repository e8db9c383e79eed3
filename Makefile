# Two commands do all the set-up on a machine with Python >= 3.11 (with venv), gcc and make:
#   make run    -- create .venv, install the project (runtime dependencies only), run the paper's
#                  experiment (lic run); about a minute the first time
#   make test   -- also install the test and robots extras (pytest, ecospy with TBB from PyPI,
#                  libcosimpy, ...; pinocchio and example-robot-data for the URDF robot plant;
#                  about 1 GB), run the test suite; several minutes
# Afterwards the command line is .venv/bin/lic (or `. .venv/bin/activate`, then lic).
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin

.PHONY: run test venv venv-test bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# stamps: reinstall when pyproject.toml changes
$(VENV)/.installed-runtime: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .
	touch $@

$(VENV)/.installed-test: $(VENV)/.installed-runtime
	$(BIN)/python -m pip install --quiet -e ".[test,robots]"
	touch $@

venv: $(VENV)/.installed-runtime

venv-test: $(VENV)/.installed-test

run: venv
	$(BIN)/lic run

test: venv-test
	$(BIN)/python -m pytest

# benchmark 3 runs ecospy, whose engine needs the tbb wheel's libtbb.so.12 in $(VENV)/lib
bench: venv-test
	LD_LIBRARY_PATH="$(abspath $(VENV))/lib$${LD_LIBRARY_PATH:+:$$LD_LIBRARY_PATH}" $(BIN)/python benchmarks/run.py

# build products and caches only: results/ holds the user's runs and is never deleted here
clean:
	rm -rf build .pytest_cache .hypothesis
