# Two commands set everything up on a fresh machine with Python 3.11 and make:
#   make demo   - create .venv, install mcsmatch with its dev extras, run the simulated corridor demo
#   make test   - same environment, run the whole test suite
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test bench lint clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/mcsmatch demo --out results/demo

test: $(STAMP)
	$(BIN)/python -m pytest -q --doctest-modules tests mcsmatch

bench: $(STAMP)
	$(BIN)/python -m pytest benchmarks --benchmark-enable --benchmark-only --benchmark-columns=min,median,max,rounds

lint: $(STAMP)
	$(BIN)/ruff check mcsmatch tests experiments benchmarks

clean:
	rm -rf $(VENV) results .pytest_cache .benchmarks
