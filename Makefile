# Two commands on a fresh machine:
#   make demo   set up (first run: a few minutes) and run the rearrangement demo in simulation
#   make test   set up and run the whole test suite (what CI runs)
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
export JEMALLOC := $(firstword $(wildcard /usr/lib/x86_64-linux-gnu/libjemalloc.so.2 /usr/lib/aarch64-linux-gnu/libjemalloc.so.2))

.PHONY: setup test test-fast test-ros test-faults demo lint format clean help

help:
	@echo "make demo       set up and run the closed-loop rearrangement demo (sim + perception + planner + recorder)"
	@echo "make test       set up and run all tests (CI)"
	@echo "make test-fast  unit tests only (no multi-process ROS tests)"
	@echo "make test-ros   only the multi-process ROS tests"
	@echo "make test-faults only the fault-injection tests (docs/reliability.md)"
	@echo "make lint       ruff"
	@echo "make setup      only create/update .venv (idempotent)"

setup:
	@bash scripts/setup.sh

test: setup
	@bash scripts/run_tests.sh

test-fast: setup
	@bash scripts/run_tests.sh -m "not ros"

test-ros: setup
	@bash scripts/run_tests.sh -m ros

test-faults: setup
	@bash scripts/run_tests.sh -m faults

demo: setup
	@LD_PRELOAD=$(JEMALLOC) $(VENV)/bin/workcell demo

lint: setup
	@$(VENV)/bin/ruff check src tests scripts

format: setup
	@$(VENV)/bin/ruff format src tests scripts

clean:
	rm -rf build log install .pytest_cache
