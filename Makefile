# Two commands do all the set-up on a fresh machine:
#   make run    -- create .venv, install the project, run the paper's experiment (lic run)
#   make test   -- create .venv, install the project with its test extra, run the tests
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin

.PHONY: run test venv bench clean

$(BIN)/lic: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $(BIN)/lic

venv: $(BIN)/lic

run: venv
	$(BIN)/lic run

test: venv
	$(BIN)/python -m pytest

bench: venv
	$(BIN)/python benchmarks/run.py

clean:
	rm -rf build results .pytest_cache
