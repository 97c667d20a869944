# cml: every target creates .venv and installs what it needs (Debian packages included) when missing.
SHELL := /bin/bash
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
SYSTEM_PACKAGES := libegl1 libgl1 libgl1-mesa-dri libegl-mesa0 libosmesa6 espeak-ng
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.DEFAULT_GOAL := help
.PHONY: help setup system-deps demo test test-full lint bench clean

help: ## list the targets
	@grep -E '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-10s %s\n", $$1, $$2}'

system-deps: ## install the Debian packages MuJoCo's offscreen rendering needs (when missing)
	@missing=""; for p in $(SYSTEM_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then echo "installing:$$missing"; \
	  SUDO=""; [ "$$(id -u)" = 0 ] || SUDO=sudo; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; fi

$(STAMP): pyproject.toml
	$(MAKE) system-deps
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.14.1 torchvision==0.29.1
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

setup: $(STAMP) ## create .venv and install cml with its dependencies

demo: setup ## the main job on the embedded default data; writes outputs/demo/REPORT.md
	$(PY) -m cml.demo --out outputs/demo

test: setup ## the test suite (fast tests; slow ones run in test-full)
	$(PY) -m pytest -q

test-full: setup ## every test, slow ones included
	$(PY) -m pytest -q -m ""

lint: setup ## ruff and mypy
	$(VENV)/bin/ruff check cml tests benchmarks
	$(VENV)/bin/mypy

bench: setup ## run the benchmarks; each prints a table
	@set -e; for b in benchmarks/bench_*.py; do echo "== $$b"; $(PY) $$b; done

clean: ## remove build outputs (keeps .venv)
	rm -rf outputs build *.egg-info .pytest_cache .mypy_cache .ruff_cache
