# The set-up commands: `make demo`, `make test` and `make test-fast` (the suite without its `slow` tests).
# Each creates .venv if it is missing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast install clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	$(BIN)/python -c "from services.matcher.search import warm_compiled; warm_compiled()"  # numba's loops, cached
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/sbd demo

test: $(STAMP)
	$(BIN)/python -m pytest -q --durations=25  # the slowest tests, in every CI log: the suite must stay well under 10 min

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

clean:
	rm -rf $(VENV) out .pytest_cache
