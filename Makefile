# cdpr_ros: `make demo` runs the simulated robot graph, `make test` runs the tests.
# Both create/update .venv/ (ros-jazzy-* wheels from PyPI), install this repo into it in editable
# mode and build the cdpr_msgs interface package into it. Steps are keyed on stamp files, so a
# second run with nothing changed only checks timestamps.

SHELL := /bin/bash
.SHELLFLAGS := -euo pipefail -c
.DEFAULT_GOAL := help

PYTHON ?= python3
VENV ?= .venv
VPY := $(VENV)/bin/python
# Inputs (runtime, build, test; each line pinned) and their full resolve with hashes, made by
# `make lock` with uv (pinned below, in its own venv under build/) for CPython 3.11 on Linux
# x86_64. torch's CPU build is no PyPI file: uv takes it from TORCH_WHEELS (pip's find-links on
# these machines), and the lock names that folder for pip. LOCK_ARGS=--upgrade moves every pin
# that the inputs leave free; otherwise the lock's versions are kept.
REQS := requirements/base.txt requirements/build.txt requirements/test.txt
LOCK := requirements/lock.txt
UV_VERSION := 0.13.8
LOCK_VENV := build/lock-tools
TORCH_WHEELS ?= /opt/wheels
MSG_SRCS := $(wildcard msg_defs/msg/*.msg) $(wildcard msg_defs/srv/*.srv) msg_defs/CMakeLists.txt msg_defs/package.xml \
            tools/build_msgs.sh tools/fix_wheel_cmake.py
LINT_PATHS := $(wildcard cdpr_ros sim_node tests tools bench launch) setup.py

STAMP_DEPS := $(VENV)/.stamp-deps
STAMP_DEV := $(VENV)/.stamp-develop
STAMP_MSGS := $(VENV)/.stamp-msgs

.PHONY: help setup lock demo test lint pytest bench soak clean distclean

help:
	@echo "make demo   - run the simulated robot graph (PLANT=mujoco: the sim on MuJoCo)"
	@echo "make test   - lint + tests"
	@echo "make setup  - only create/update $(VENV), build cdpr_msgs, install GL libraries (root)"
	@echo "make lock   - re-resolve $(LOCK) (hashes) from requirements/{base,build,test}.txt"
	@echo "make lint   - ruff check, mypy on every product module (pyproject.toml [tool.mypy])"
	@echo "make bench  - speed benchmarks (controller compute, the closed loop against bare rclpy,"
	@echo "              policy inference, env throughput, servo round trip, training throughput,"
	@echo "              the recorder beside a 1 kHz loop) -> results/bench.*, loop.*,"
	@echo "              training_speed.*, recorder.*"
	@echo "make soak   - 10-minute 500 Hz soak of the graph with the recorder -> results/soak.json"
	@echo "make clean  - remove build outputs (keeps $(VENV)); distclean also removes $(VENV)"

setup: $(STAMP_DEPS) $(STAMP_DEV) $(STAMP_MSGS) gl-libs

# Offscreen OpenGL for `cdpr-eval render` (MuJoCo's renderer on EGL, Mesa's software rasteriser:
# no GPU, no display): Debian 12's packages, installed when one is missing and this runs as root;
# otherwise (or if apt-get fails) one line says what to install, and the render test skips
# naming what it lacks.
# Checked on every run (dpkg-query, milliseconds): a removed library is installed again.
GL_PACKAGES := libegl1 libopengl0 libegl-mesa0 libgl1-mesa-dri
.PHONY: gl-libs
gl-libs:
	@missing=$$(for p in $(GL_PACKAGES); do \
	  dpkg-query -W -f='$${Status}\n' "$$p" 2>/dev/null | grep -q '^install ok installed$$' \
	    || echo "$$p"; done | xargs); \
	if [ -z "$$missing" ]; then exit 0; fi; \
	if ! command -v apt-get >/dev/null || ! command -v dpkg-query >/dev/null; then \
	  echo "make setup: no apt-get/dpkg here: for cdpr-eval render install EGL and Mesa's" \
	       "software OpenGL yourself (Debian: $$missing); its test skips without them"; \
	elif [ "$$(id -u)" != 0 ]; then \
	  echo "make setup: cdpr-eval render needs $$missing: run as root" \
	       "'apt-get install -y --no-install-recommends $$missing' (its test skips without)"; \
	else \
	  echo "make setup: installing $$missing (offscreen OpenGL for cdpr-eval render)"; \
	  export DEBIAN_FRONTEND=noninteractive; \
	  { apt-get update -qq && apt-get install -y -qq --no-install-recommends $$missing \
	      >/dev/null; } || echo "make setup: apt-get could not install $$missing; cdpr-eval" \
	      "render says what it lacks, its test skips naming it"; \
	fi

$(VPY):
	$(PYTHON) -m venv $(VENV)

# Runtime, build and test requirements from their one locked resolve, every file checked against
# its hash; reruns when the lock changes (a changed input without `make lock` fails
# tests/test_requirements.py). The lock's pip first: the venv's bundled one takes twice as long
# over the lock (177 s against 94 s on a fresh venv here).
$(STAMP_DEPS): $(LOCK) | $(VPY)
	$(VPY) -m pip install -q --require-hashes --no-deps \
	  -r <(awk '/^pip==/ {p = 1; print; next} p && /^ / {print; next} {p = 0}' $(LOCK))
	$(VPY) -m pip install -q --require-hashes -r $(LOCK)
	touch $@

lock:
	test -x $(LOCK_VENV)/bin/uv || { $(PYTHON) -m venv $(LOCK_VENV) && \
	  $(LOCK_VENV)/bin/pip install -q uv==$(UV_VERSION); }
	env -u UV_INDEX -u UV_INDEX_URL -u UV_DEFAULT_INDEX -u UV_EXTRA_INDEX_URL -u UV_FIND_LINKS \
	  $(LOCK_VENV)/bin/uv pip compile --quiet --no-config --python-version 3.11 \
	  --python-platform x86_64-manylinux_2_28 --find-links $(TORCH_WHEELS) --emit-find-links \
	  --generate-hashes --custom-compile-command 'make lock' $(LOCK_ARGS) -o $(LOCK) $(REQS)

# Editable install: console scripts land in $(VENV)/bin (PEP 660; setup.cfg's lib/cdpr_ros
# script dir applies to colcon's `setup.py install` only). The editable finder maps the top-level
# packages that exist at install time, so a new one (sim_node/__init__.py) triggers a reinstall.
$(STAMP_DEV): setup.py setup.cfg package.xml $(wildcard */__init__.py) $(STAMP_DEPS)
	$(VPY) -m pip install -q --no-deps --no-build-isolation -e .
	touch $@

$(STAMP_MSGS): $(MSG_SRCS) $(STAMP_DEPS)
	tools/build_msgs.sh $(VENV) build/cdpr_msgs
	touch $@

# DDS kept on this host (discovery and data: UDP bound to 127.0.0.1 by the Fast DDS profile, the
# range left to it) and on a private domain per run, logs in a temp dir. README "Network".
# PLANT=mujoco runs the sim on MuJoCo (the model built from the robot description); DEMO_ARGS
# passes any other cdpr-demo option (e.g. DEMO_ARGS="--duration 30 --mujoco-model map.yaml").
PLANT ?= point
demo: setup
	export ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT; \
	export FASTRTPS_DEFAULT_PROFILES_FILE=$(CURDIR)/config/fastdds_loopback.xml; \
	export FASTDDS_DEFAULT_PROFILES_FILE=$(CURDIR)/config/fastdds_loopback.xml; \
	export ROS_DOMAIN_ID=$${ROS_DOMAIN_ID:-$$(( $$$$ % 100 + 1 ))}; \
	export ROS_LOG_DIR=$${ROS_LOG_DIR:-$$(mktemp -d -t cdpr-demo-log.XXXXXX)}; \
	$(VPY) -m cdpr_ros.cli.demo --plant $(PLANT) $(DEMO_ARGS)

# Speed figures (medians and ratios measured in one run); not part of the tests.
bench: setup
	$(VPY) -m bench
	$(VPY) -m bench.loop
	$(VPY) -m bench.training
	$(VPY) -m bench.recorder

# 10 minutes of the graph at 500 Hz with the recorder on: lost commands, rates, RSS growth
# (results/soak.json, and the soak section of results/reliability.md). DDS kept on this host by
# bench/soak.py itself, as for the demo. SOAK_ARGS="--duration 60" for a shorter run.
soak: setup
	$(VPY) -m bench.soak $(SOAK_ARGS)

lint: $(STAMP_DEPS)
	$(VENV)/bin/ruff check $(LINT_PATHS)
	$(VENV)/bin/mypy

# Two workers: the DDS tests one at a time on one of them (tests/conftest.py puts them in one
# xdist group), the ROS-free ones beside them on the other, as CI's CPU hog sits beside them.
pytest: setup
	$(VPY) -m pytest tests -q --durations=15 -n 2 --dist loadgroup

test: setup
	$(MAKE) --no-print-directory lint
	$(VENV)/bin/mkdocs build --strict   # docs/ -> build/docs; a warning (broken link) fails
	$(MAKE) --no-print-directory pytest

clean:
	rm -rf build install log .pytest_cache .ruff_cache .mypy_cache *.egg-info

distclean: clean
	rm -rf $(VENV)
