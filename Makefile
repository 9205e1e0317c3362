# The README's two commands: `make demo` and `make test`. Both set up .venv from pyproject.toml first.
# demo installs the project alone; test adds the test tools and OMPL (the benchmarks' peer).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
DEMO_STAMP := $(VENV)/.splinenav-demo.stamp
TEST_STAMP := $(VENV)/.splinenav-test.stamp

.PHONY: demo test setup

demo: $(DEMO_STAMP)
	$(BIN)/splinenav demo

test: $(TEST_STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

setup: $(TEST_STAMP)

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# Re-installs only when pyproject.toml (or this file) changes; the stamps live inside .venv.
$(DEMO_STAMP): pyproject.toml Makefile | $(BIN)/python
	@$(BIN)/python -m pip install -q --disable-pip-version-check -e .
	@touch $@

$(TEST_STAMP): pyproject.toml Makefile | $(BIN)/python
	@$(BIN)/python -m pip install -q --disable-pip-version-check -e ".[test,bench]"
	@touch $@ $(DEMO_STAMP)
