# Two targets, as the README's Quickstart: `make demo` and `make test`.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# test processes (pytest-xdist): one per core of the 2-core machines the suite is sized for
TEST_WORKERS ?= 2

$(BIN)/enoto: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e .
	@touch $@

.PHONY: demo test install bench format
install: $(BIN)/enoto

demo: $(BIN)/enoto
	$(BIN)/enoto demo --out demo-run

test: $(BIN)/enoto
	$(BIN)/pip install -q -e '.[test]'
	$(BIN)/ruff format --check src tests benchmarks
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/mypy
	$(BIN)/python -m pytest tests -n $(TEST_WORKERS) --dist loadgroup --durations=30

format: $(BIN)/enoto
	$(BIN)/pip install -q -e '.[test]'
	$(BIN)/ruff format src tests benchmarks

bench: $(BIN)/enoto
	$(BIN)/python benchmarks/compare_d3rlpy.py
