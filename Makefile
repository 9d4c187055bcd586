# Two commands on a fresh machine: `make demo` and `make test`. Each creates .venv first.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test test-fast lint format bench coverage clean venv docs-tables

venv: $(STAMP)

# torch first, pinned, so that no larger build is pulled in by a dependency; then the project.
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.14.1 torchvision==0.29.1
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/locmap demo

# the suite in TEST_WORKERS processes (pytest-xdist), a test file to a process: one process
# kept one of the two cores busy (18.6 min in CI on 2 cores, 10 min with two); the slowest
# tests are listed at the end, to see what to trim
TEST_WORKERS ?= 2
test: $(STAMP)
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile --durations=15

test-fast: $(STAMP)
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile -m "not slow"

coverage: $(STAMP)
	$(PY) -m pytest -q --cov=locmap --cov-report=term-missing tests/locmap

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

format: $(STAMP)
	$(PY) -m ruff format .
	$(PY) -m ruff check --fix .

# every registered benchmark (`locmap bench WHAT` runs one), one JSON object a line
bench: $(STAMP)
	$(VENV)/bin/locmap bench all

# the demo (cached stages are reused), then docs/experiments.md's demo table and plot
# rewritten from its results/study-demo/table.csv: published numbers are what the code prints
docs-tables: $(STAMP)
	$(VENV)/bin/locmap demo
	$(PY) -m locmap.study.publish --results results/study-demo docs/experiments.md
	cp results/study-demo/map_error_vs_ate.png docs/img/demo_map_error_vs_ate.png

clean:
	rm -rf $(VENV) results .pytest_cache
