# Two commands do all the set-up on a fresh machine:  `make demo`  and  `make test`.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test lint install browser clean

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	@# the CPU build of torch on this platform, before the project (else pip takes a CUDA build)
	$(PY) -m pip install -q torch==2.13.0 || $(PY) -m pip install -q 'torch>=2.4'
	$(PY) -m pip install -q -e '.[dev,ray]'
	@# MAVProxy (third-party router in the MAVLink tests) without its own requirements: they pull
	@# opencv-python, which clashes with opencv-python-headless; the router needs only pyserial
	$(PY) -m pip install -q --no-deps 'mavproxy>=1.8.70' 'pyserial>=3.5'
	@touch $(STAMP)

install: $(STAMP)

# headless Chromium for the browser tests, nginx + openssl for the TLS-proxy test (Debian
# packages; Playwright cannot fetch its own browser here)
browser:
	@{ command -v chromium && command -v nginx && command -v openssl; } >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium nginx openssl >/dev/null; \
	  else echo "missing: apt-get install -y chromium nginx openssl (browser / proxy tests will fail or skip)"; fi; }

demo: $(STAMP)
	$(VENV)/bin/safeland demo $(ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check safeland webui tests tools
	$(VENV)/bin/ruff format --check safeland webui tests tools
	$(VENV)/bin/mypy safeland
	$(VENV)/bin/lint-imports

# two workers, whole test files to each (a module's browser and servers are set up once): many
# tests wait on real time (live flights, link cuts, pages), so two at once halve the wall time on
# 2 cores; `make test PYTEST_WORKERS=0` runs everything in one process
PYTEST_WORKERS ?= 2
test: $(STAMP) browser lint
	$(VENV)/bin/pytest -q -n $(PYTEST_WORKERS) --dist loadfile $(PYTEST_ARGS)

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
