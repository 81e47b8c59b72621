# Two commands set everything up on a fresh machine with Python 3.11 and make:
#   make demo   - create .venv, install mcsmatch with its dev extras, run the simulated corridor demo
#   make test   - same environment: ruff check, then the whole test suite (API docs build included),
#                 one pytest worker per core (pytest-xdist; a test file stays on one worker)
# and a few more:
#   make bench  - timing benchmarks (pytest-benchmark, benchmarks/): how fast each stage is
#   make docs   - the HTML API reference from the docstrings, in docs/_build/html (warnings = errors)
#   make lint   - ruff check alone
# `mcsmatch bench` (the command, not this target) is a different thing: the accuracy-and-speed
# table of every matcher on synthetic scenes (README, "Benchmarks").
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test bench docs lint clean

# editable_mode=compat: the checkout is put on sys.path by a .pth file, so a script run from the
# folder above a clone named `mcsmatch` still imports the package, not the clone folder (the
# default finder-based editable install loses to that folder: README, "Troubleshooting").
# setuptools calls compat "transitional": should a future one refuse it, the default mode is used
# (and tests/test_build.py reports the clash again). "strict" would also do, but it imports the
# package from links under build/, which is confusing in tracebacks.
$(STAMP): pyproject.toml
	@echo "make: creating the virtual environment $(VENV) with $(PYTHON)"
	$(PYTHON) -m venv $(VENV)
	@echo "make: upgrading pip in $(VENV) (quiet; a few seconds)"
	$(BIN)/python -m pip install --quiet --upgrade pip
	@echo "make: installing mcsmatch and its dev extras into $(VENV): numpy, scipy, ortools,"
	@echo "      matplotlib, pytest, sphinx, ... (quiet; about a minute on a first run, mostly"
	@echo "      downloads; pip's errors still show)"
	$(BIN)/python -m pip install --quiet -e '.[dev]' --config-settings editable_mode=compat \
	  || $(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)
	@echo "make: $(VENV) is ready"

demo: $(STAMP)
	$(BIN)/mcsmatch demo --out results/demo

test: $(STAMP)
	$(BIN)/ruff check mcsmatch tests experiments benchmarks
	$(BIN)/python -m pytest -q -n auto --dist loadfile --doctest-modules tests mcsmatch

bench: $(STAMP)
	$(BIN)/python -m pytest benchmarks/bench_*.py --benchmark-enable --benchmark-only --benchmark-columns=min,median,max,rounds

docs: $(STAMP)
	rm -rf docs/api  # stubs of modules that no longer exist would fail the build
	$(BIN)/python -m sphinx -W --keep-going -q -b html docs docs/_build/html
	@echo "make: API reference written to docs/_build/html/index.html"

lint: $(STAMP)
	$(BIN)/ruff check mcsmatch tests experiments benchmarks

clean:
	rm -rf $(VENV) results .pytest_cache .benchmarks docs/_build docs/api
