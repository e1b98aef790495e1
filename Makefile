# `make demo` and `make test` work on a fresh machine with only Python 3.11 and make.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-slow test-ci-slow test-floors test-rllib lint bench docs clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV) || python3 -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e ".[render,dev,rl,ipopt]"
	touch $(STAMP)

demo: $(STAMP)
	SDL_VIDEODRIVER=dummy $(BIN)/tsymp demo --out runs/demo

test: $(STAMP)
	SDL_VIDEODRIVER=dummy $(BIN)/python -m pytest -q

test-slow: $(STAMP)
	SDL_VIDEODRIVER=dummy $(BIN)/python -m pytest -q -m slow

# The slow tests that guard optimality and feasibility (marker slow_ci): the CI subset.
test-ci-slow: $(STAMP)
	SDL_VIDEODRIVER=dummy $(BIN)/python -m pytest -q -m "slow and slow_ci" --durations=20

# `make test-floors`: the lowest supported versions (.ci/floors.txt, pyproject.toml's lower
# bounds) in their own venv; the environment and RL tests and a planner smoke test.
FLOORS_VENV := .venv-floors
FLOORS_TESTS := tests/env tests/planners/rl tests/planners/test_plan_file_round_trip.py \
	tests/planners/tsympocnet/test_network_symplectic.py

$(FLOORS_VENV)/.installed: .ci/floors.txt pyproject.toml
	$(PYTHON) -m venv $(FLOORS_VENV) || python3 -m venv $(FLOORS_VENV)
	$(FLOORS_VENV)/bin/python -m pip install --quiet -c .ci/floors.txt -e ".[render,dev,rl]"
	$(FLOORS_VENV)/bin/python -m pip check
	touch $@

test-floors: $(FLOORS_VENV)/.installed
	SDL_VIDEODRIVER=dummy $(FLOORS_VENV)/bin/python -m pytest -q $(FLOORS_TESTS)

# `make test-rllib`: the `rllib` extra (ray[rllib], which pins its own gymnasium) beside the
# `rl` extra in one venv, as docs/rl.md tells users to install them; `pip check` must be clean.
# The RLlib backend's tests (they skip without ray elsewhere) and the SB3 tests run there.
RLLIB_VENV := .venv-rllib
RLLIB_TESTS := tests/planners/rl

$(RLLIB_VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(RLLIB_VENV) || python3 -m venv $(RLLIB_VENV)
	$(RLLIB_VENV)/bin/python -m pip install --quiet -e ".[rllib,rl,render,dev]"
	$(RLLIB_VENV)/bin/python -m pip check
	touch $@

test-rllib: $(RLLIB_VENV)/.installed
	SDL_VIDEODRIVER=dummy $(RLLIB_VENV)/bin/python -m pytest -q $(RLLIB_TESTS)

# `make docs`: the guide and the API reference (mkdocs + mkdocstrings) into site/.
$(VENV)/.installed-docs: $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e ".[docs]"
	touch $@

docs: $(VENV)/.installed-docs
	$(BIN)/mkdocs build --strict --site-dir site

lint: $(STAMP)
	$(BIN)/ruff check tsymp_env planners tests benchmarks examples

clean:
	rm -rf $(VENV) $(FLOORS_VENV) $(RLLIB_VENV) runs .pytest_cache
