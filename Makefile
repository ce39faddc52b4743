# brtcli: every target installs what it needs (a virtual environment in .venv).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: all paper test lint bench bench-hj clean help

help:
	@echo "make paper   compute the paper scenario's BRT store and write its charts into artifacts/paper/"
	@echo "make test    run the test suite (and ruff)"
	@echo "make bench   benchmarks: solver throughput vs memory bandwidth, compute wall time"
	@echo "make bench-hj  optional: the same problem in hj_reachability (JAX, CPU), in .venv-hj"
	@echo "make clean   remove generated artifacts"

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

all: paper

paper: $(STAMP)
	$(BIN)/brtcli compute scenarios/paper.yaml
	$(BIN)/brtcli chart all artifacts/paper/brt.zarr --out-dir artifacts/paper

test: $(STAMP)
	$(BIN)/ruff check brtcli tests bench
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python bench/bench_solver.py
	$(BIN)/python bench/bench_decide.py
	$(BIN)/python bench/bench_simulate.py

bench-hj: $(STAMP)
	test -x .venv-hj/bin/python || $(PYTHON) -m venv .venv-hj
	.venv-hj/bin/python -m pip install --quiet 'jax>=0.4' 'hj-reachability>=0.7' -e .
	.venv-hj/bin/python bench/bench_hj.py --grid 25 --t-max 4

clean:
	rm -rf artifacts/*/
