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

.PHONY: demo test bench repro setup
setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/questmaps demo --out out/demo

test: $(STAMP)
	$(PY) -m pytest

bench: $(STAMP)
	$(PY) -m pytest benchmarks --benchmark-only --benchmark-enable -p no:cacheprovider

repro: $(STAMP)
	$(VENV)/bin/dvc repro
