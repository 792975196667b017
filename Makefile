# The two commands of the README: `make demo` and `make test`. Both set up .venv first
# (a no-op when nothing changed).
VENV ?= .venv
PY := $(VENV)/bin/python
BAG ?= bags/throw_000

.PHONY: venv demo test lint bench clean mutants

venv:
	@tools/setup_venv.sh

demo: venv
	@$(VENV)/bin/eva_ros demo $(BAG)

test: venv lint
	@$(PY) -m pytest -q test

# ruff (style), lint-imports (the layer contracts of .importlinter), mypy (types of the core)
lint: venv
	@$(VENV)/bin/ruff check .
	@$(VENV)/bin/lint-imports --no-cache
	@$(VENV)/bin/mypy

bench: venv
	@for b in bench/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

# mutation testing, on demand (slow: a test run per mutant; see tools/mutants.sh), e.g.
# make mutants MODULES=eva_ros/stream/sync.py BUDGET_S=1800
mutants: venv
	@MODULES="$(MODULES)" tools/mutants.sh

clean:
	rm -rf build install log .pytest_cache
