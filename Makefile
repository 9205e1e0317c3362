# The README's two commands: `make demo` and `make test`. Both set up .venv from pyproject.toml first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.splinenav-install.stamp

.PHONY: demo test setup

demo: $(STAMP)
	$(BIN)/splinenav demo

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

setup: $(STAMP)

# Re-installs only when pyproject.toml changes (or the venv is new); the stamp lives inside .venv.
$(STAMP): pyproject.toml Makefile
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	@$(BIN)/python -m pip install -q --disable-pip-version-check -e ".[test,bench]"
	@touch $@
