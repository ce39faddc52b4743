# brtcli: every target installs what it needs (a virtual environment in .venv).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: all paper test lint bench clean help

help:
	@echo "make paper   compute the paper scenario's BRT store and write its charts into artifacts/paper/"
	@echo "make test    run the test suite (and ruff)"
	@echo "make bench   benchmarks: solver throughput vs memory bandwidth, compute wall time"
	@echo "make clean   remove generated artifacts"

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

all: paper

paper: $(STAMP)
	$(BIN)/brtcli compute scenarios/paper.yaml

test: $(STAMP)
	$(BIN)/ruff check brtcli tests bench
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python bench/bench_solver.py

clean:
	rm -rf artifacts/*/
