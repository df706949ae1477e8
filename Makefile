# Two entry points for a fresh machine: `make demo` and `make test`. Both create .venv/ when needed.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp

.PHONY: env system-deps demo test lint bench clean

# Re-install only when the package metadata changes (idempotent).
$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check -e '.[sim,ros,planner,perception,ray,nyu,dev]'
	@touch $@

system-deps:
	@bash scripts/ensure-system-deps.sh

env: system-deps $(STAMP)

demo: env
	$(BIN)/agninav demo --out runs/demo --overwrite

lint: env
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks

test: env lint
	$(BIN)/python -m pytest

bench: env
	$(BIN)/python benchmarks/bench_labels.py

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache
