# brtcli: every target installs what it needs (a virtual environment in .venv, pinned by
# requirements.lock). The artifacts are file targets: each is the file a command writes, and
# depends on the scenario, the store and the code it is made from, so an edited scenario
# rebuilds its own artifacts only, `make -j2` is safe, and a `make paper` with nothing to do
# returns at once.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
LOCK := requirements.lock
BRTCLI := $(BIN)/brtcli

# Numba's compiled kernels in one folder (the CI workflow caches it between runs)
export NUMBA_CACHE_DIR ?= $(CURDIR)/.numba_cache

# What a store is made from: the solver's code (an edit recomputes, --force) and the scenario
# (an edit reuses the store if the solver hash is unchanged, else replaces it, --replace).
SOLVER_CODE := brtcli/__init__.py $(wildcard brtcli/model/*.py brtcli/solver/*.py) \
               brtcli/store/zarr_store.py
# What the charts, simulations and comparisons are made from, besides the store
READ_CODE := $(wildcard brtcli/encoding.py brtcli/errors.py brtcli/store/*.py brtcli/online/*.py \
                        brtcli/online/policies/*.py brtcli/simulation/*.py brtcli/figures/*.py \
                        brtcli/cli/*.py)

SCENARIO ?= paper
GRID := s1=0:15:6,v1=0:20:9,s2=0:15:6,v2=0:20:9
P := artifacts/paper
PAPER_FILES := $(P)/charts.json \
	$(P)/fig5_plan_decision1.png $(P)/fig6_plan_decision2.png \
	$(P)/fig7_fcfs_same_order.png $(P)/fig8_fcfs_different_order.png \
	$(P)/fcfs_grid.csv $(P)/safety_grid_worst.csv $(P)/safety_grid_random.csv \
	$(P)/safety_grid_worst_th0.3.csv \
	$(P)/min_delay_vs_fcfs_grid.csv $(P)/min_delay_vs_paper_sweep.png

.PHONY: all paper store charts gate ci test lint lock bench bench-hj bench-sweep clean help
.DELETE_ON_ERROR:
.SECONDARY:

help:
	@echo "make paper    compute the paper scenario's BRT store and write its charts, plans, FCFS"
	@echo "              comparisons and safety grids into artifacts/paper/ (only what is out of date)"
	@echo "make test     run the test suite (and ruff) on TEST_WORKERS=2 processes"
	@echo "make store    SCENARIO=NAME: compute artifacts/NAME/brt.zarr from scenarios/NAME.yaml"
	@echo "make charts   SCENARIO=NAME: the decision charts and value figures of that store"
	@echo "make gate     SCENARIO=NAME: certify the store (verify --repair), then a safety check over a grid of starts on it (exit 5 on a violation)"
	@echo "make ci       what .github/workflows/decision-charts.yml runs: store, charts, gate"
	@echo "make lock     re-pin requirements.lock from pyproject.toml (uv; extras test, sweep, sumo, s3)"
	@echo "make bench    benchmarks: paper compute wall time and memory, a BIG^4 paper store (default 101,"
	@echo "              about 20 min; BIG= skips it) and its decision accuracy, stage throughput vs memory"
	@echo "              bandwidth, decide, simulate and policy speed"
	@echo "make bench-sweep  a scenario sweep on Dask against the same scenarios one after another"
	@echo "make bench-hj optional: the same problem in hj_reachability (JAX, CPU), in .venv-hj"
	@echo "make clean    remove generated artifacts"

$(STAMP): pyproject.toml $(LOCK)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c $(LOCK) -e '.[test]' || { \
	  echo "warning: $(LOCK) does not fit pyproject.toml (run make lock); installing unpinned"; \
	  $(BIN)/python -m pip install --quiet -e '.[test]'; }
	touch $(STAMP)

lock: $(STAMP)
	$(BIN)/python -m pip install --quiet uv
	$(BIN)/uv pip compile pyproject.toml --extra test --extra sweep --extra sumo --extra s3 \
	  --python-version 3.11 \
	  --python-platform x86_64-manylinux_2_28 --no-header --annotation-style line -o $(LOCK)

all: paper

paper: $(PAPER_FILES)

store: artifacts/$(SCENARIO)/brt.zarr/zarr.json
charts: artifacts/$(SCENARIO)/charts.json
gate: artifacts/$(SCENARIO)/safety_gate.json
ci: charts gate

# The store: its root metadata file is the target (compute rewrites it; a reused store is
# touched so that make sees it up to date).
artifacts/%/brt.zarr/zarr.json: scenarios/%.yaml $(SOLVER_CODE) | $(STAMP)
	$(BRTCLI) compute $< --out artifacts/$*/brt.zarr --replace \
	  $(if $(filter-out $<,$?),--force)
	touch $@

artifacts/%/charts.json: artifacts/%/brt.zarr/zarr.json $(READ_CODE)
	$(BRTCLI) chart all artifacts/$*/brt.zarr --out-dir artifacts/$* --json > $@.tmp
	mv $@.tmp $@

# The certified store (docs/verify.md): `verify --repair` falsifies the store with CERT_STARTS
# random starts against four humans per round and raises the values by the margin the failures
# need, until a fresh round finds none; its report is certificate.json. No certificate within
# the rounds: exit 5, nothing made.
CERT_STARTS ?= 30000
BIG ?= 101
BIGSTORE := artifacts/bench/big$(BIG)/brt.zarr
artifacts/%/brt.certified.zarr/zarr.json: artifacts/%/brt.zarr/zarr.json $(READ_CODE)
	$(BRTCLI) verify artifacts/$*/brt.zarr --repair --starts $(CERT_STARTS) \
	  --out artifacts/$*/brt.certified.zarr --json -q > artifacts/$*/certificate.json.tmp
	mv artifacts/$*/certificate.json.tmp artifacts/$*/certificate.json
	touch $@

# Safety over a grid of starts on the certified store at the scenario's own threshold
# (control.threshold; GATE_THRESHOLD=X overrides): the report, and exit code 5 where a decision
# that guarantees safety was violated (the report is then kept as safety_gate_failed.json, and
# the target is not made).
# The threshold the gate ran at is a prerequisite too: a stamp file holding it, rewritten (so
# newer) whenever a gate or ci goal is asked for at another GATE_THRESHOLD than the last one.
GATE_STAMP := artifacts/$(SCENARIO)/.gate-threshold
ifneq ($(filter gate ci,$(MAKECMDGOALS)),)
$(shell mkdir -p $(dir $(GATE_STAMP)); echo '$(or $(GATE_THRESHOLD),scenario)' | cmp -s - \
  $(GATE_STAMP) || echo '$(or $(GATE_THRESHOLD),scenario)' > $(GATE_STAMP))
endif
artifacts/$(SCENARIO)/safety_gate.json: $(wildcard $(GATE_STAMP))

artifacts/%/safety_gate.json: artifacts/%/brt.certified.zarr/zarr.json $(READ_CODE)
	$(BRTCLI) simulate artifacts/$*/brt.certified.zarr --grid $(GRID) \
	  $(if $(GATE_THRESHOLD),--threshold $(GATE_THRESHOLD)) \
	  --fail-on-violation --json > $@.tmp || { rc=$$?; mv $@.tmp $(@:.json=_failed.json); exit $$rc; }
	mv $@.tmp $@

PSTORE := $(P)/brt.zarr
PMARK := $(PSTORE)/zarr.json

$(P)/fig5_plan_decision1.png: $(PMARK) $(READ_CODE)
	$(BRTCLI) simulate $(PSTORE) --state 0,10,2,5 --plot $@
$(P)/fig6_plan_decision2.png: $(PMARK) $(READ_CODE)
	$(BRTCLI) simulate $(PSTORE) --state 0,10,2,15 --plot $@
$(P)/fig7_fcfs_same_order.png: $(PMARK) $(READ_CODE)
	$(BRTCLI) compare-fcfs $(PSTORE) --at s1=0,v1=10,s2=2 --sweep v2=0:20:81 --only agree --plot $@
$(P)/fig8_fcfs_different_order.png: $(PMARK) $(READ_CODE)
	$(BRTCLI) compare-fcfs $(PSTORE) --at s1=0,v1=10,s2=2 --sweep v2=0:20:81 --only differ --plot $@
$(P)/fcfs_grid.csv: $(PMARK) $(READ_CODE)
	$(BRTCLI) compare-fcfs $(PSTORE) --grid $(GRID) --out $@
$(P)/safety_grid_worst.csv: $(PMARK) $(READ_CODE)
	$(BRTCLI) simulate $(PSTORE) --grid $(GRID) --out $@
$(P)/safety_grid_random.csv: $(PMARK) $(READ_CODE)
	$(BRTCLI) simulate $(PSTORE) --grid $(GRID) --samples 10 --out $@
$(P)/safety_grid_worst_th0.3.csv: $(PMARK) $(READ_CODE)
	$(BRTCLI) simulate $(PSTORE) --grid $(GRID) --threshold -0.3 --out $@
# the grid table, with the histogram min_delay_minus_fcfs.png drawn beside it
$(P)/min_delay_vs_fcfs_grid.csv: $(PMARK) $(READ_CODE)
	$(BRTCLI) compare $(PSTORE) --policy min-delay --against fcfs --grid $(GRID) --out $@ \
	  --plot $(P)/min_delay_minus_fcfs.png
$(P)/min_delay_vs_paper_sweep.png: $(PMARK) $(READ_CODE)
	$(BRTCLI) compare $(PSTORE) --policy min-delay --against paper --at s1=0,v1=10,s2=2 \
	  --sweep v2=0:20:81 --plot $@

# The suite runs on TEST_WORKERS pytest-xdist processes (TEST_WORKERS=0: in this process only);
# an idle worker takes over the other's remaining tests (worksteal; tests/conftest.py orders them)
TEST_WORKERS ?= 2
test: $(STAMP)
	$(BIN)/ruff check brtcli tests bench
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist worksteal

bench: $(STAMP) $(PMARK)
	$(BIN)/python bench/bench_solver.py $(if $(BIG),--big $(BIG) --big-out $(BIGSTORE))
	$(if $(BIG),$(BIN)/python bench/bench_store_accuracy.py --store $(BIGSTORE) \
	  --json artifacts/bench/store_accuracy_$(BIG).json)
	$(BIN)/python bench/bench_decide.py
	$(BIN)/python bench/bench_simulate.py
	$(BIN)/python bench/bench_policies.py

bench-sweep: $(STAMP)
	$(BIN)/python bench/bench_sweep.py

bench-hj: $(STAMP)
	test -x .venv-hj/bin/python || $(PYTHON) -m venv .venv-hj
	.venv-hj/bin/python -m pip install --quiet 'jax>=0.4' 'hj-reachability>=0.7' -e .
	.venv-hj/bin/python bench/bench_hj.py --grid 31 --t-max 8 --json artifacts/bench/hj_31.json
	.venv-hj/bin/python bench/bench_hj.py --grid 41 --t-max 2 --json artifacts/bench/hj_41.json

clean:
	rm -rf artifacts/*/
