# Two entry points for a fresh machine: `make demo` and `make test`.
# Each bootstraps what it needs: the Debian libraries, a .venv and the package.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
DEB_PACKAGES := graphviz libusb-1.0-0 libgl1 libgomp1 chromium
STAMP := $(VENV)/.installed
OUT ?= out

.PHONY: demo test test-fast lint typecheck bench docs docs-images system-deps venv clean

demo: $(STAMP)
	$(VENV)/bin/bt-insert run --cell sim --scene nuc-backpanel --peg hdmi --seed 0 --out $(OUT)

# Every test process (each worker, the command line run in a subprocess, an evaluation's
# worker processes) loads the modules compiled and assertion-rewritten once, also where the
# environment asks Python not to write them (PYTHONDONTWRITEBYTECODE).
TEST_ENV := PYTHONDONTWRITEBYTECODE=

# One pytest worker per core (two here); worksteal evens out the whole-tree episodes.
test: $(STAMP)
	$(TEST_ENV) $(PY) -m pytest -n auto --dist worksteal

# The inner loop: unit and behaviour tests, no whole-tree episodes (the `episode` marker).
test-fast: $(STAMP)
	$(TEST_ENV) $(PY) -m pytest -n auto --dist worksteal -m "not episode"

lint: $(STAMP)
	$(VENV)/bin/ruff check bt_insert trees drivers tests benchmarks examples
	$(VENV)/bin/ruff format --check bt_insert trees drivers tests benchmarks examples

typecheck: $(STAMP)
	$(VENV)/bin/mypy bt_insert trees drivers examples

# The configuration reference, from the models' field descriptions (a test checks it is current).
docs: $(STAMP)
	$(PY) -m bt_insert.config_reference --out docs/configuration.md

# The pictures in docs/: the viewer as the test suite's browser shows it, and the overview.
docs-images: $(STAMP)
	BT_INSERT_DOCS=docs $(PY) -m pytest -q tests/test_viewer.py -k replay

# The benchmarks' baselines (open3d) are the `bench` extra, not part of the default install.
bench: $(STAMP)
	$(PY) -m pip install --quiet -e '.[bench]'
	for f in benchmarks/bench_*.py; do echo "== $$f"; $(PY) $$f || exit 1; done

system-deps:
	@bash scripts/system_deps.sh $(DEB_PACKAGES)

venv: $(STAMP)

# torch is pinned to the CPU build that lies on this machine's disk; the rest comes from PyPI.
$(STAMP): pyproject.toml | system-deps
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

clean:
	rm -rf $(VENV) $(OUT) build *.egg-info
