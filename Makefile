# Two commands on a fresh machine:  `make demo` (the main job)  and  `make test` (the test suite).
# Both create the virtual environment on first use.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

# Nothing reaches for the network or writes outside the repository.
export HF_HUB_OFFLINE := 1
export TRANSFORMERS_OFFLINE := 1
export PREFECT_SERVER_ANALYTICS_ENABLED := false
export PREFECT_HOME := $(CURDIR)/.prefect
export DO_NOT_TRACK := 1
export MLFLOW_TRACKING_URI := sqlite:///$(CURDIR)/mlflow.db
export DVC_SITE_CACHE_DIR := $(CURDIR)/.dvc_site_cache
export DVC_NO_ANALYTICS := 1
export MPLBACKEND := Agg

.PHONY: demo test bench bench-floor repro setup browser
setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install --no-cache-dir -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/questmaps demo --out out/demo
	@echo "look at it in a browser:  $(VENV)/bin/questmaps serve out/demo/bundle   # http://127.0.0.1:8000/"

test: $(STAMP) browser
	$(PY) -m pytest

# Debian's chromium for the viewer's real-browser test (installed when run as root; skipped otherwise).
CHROMIUM := /usr/bin/chromium
browser:
	@if [ -x $(CHROMIUM) ]; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; \
	else echo "chromium not installed and not root: the browser test will be skipped (sudo apt-get install chromium)"; fi

bench: $(STAMP)
	$(PY) -m pytest benchmarks --benchmark-only --benchmark-enable -p no:cacheprovider

bench-floor: $(STAMP)
	nice $(PY) -m pytest benchmarks/test_floor_speed.py --benchmark-only --benchmark-enable -p no:cacheprovider -s

repro: $(STAMP)
	$(VENV)/bin/dvc repro
