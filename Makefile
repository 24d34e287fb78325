# dynaroute-sumo. Every target builds .venv from pyproject.toml first when needed,
# so on a fresh machine `make straight-road` or `make test` does all the set-up.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# Where the experiment targets write (scripts/docs_figures.sh sets it).
RESULTS ?= results

.PHONY: help test test-ns3 straight-road lane-merge experiment-platoon network-experiment joint-experiment sensitivity sweep bench lint clean validate-channel ns3-reference

help:  ## list the targets, one line each
	@awk -F':.*## ' '/^[a-z0-9-]+:.*## /{printf "  %-20s %s\n", $$1, $$2}' $(MAKEFILE_LIST)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,compiled]'
	touch $(STAMP)

.venv: $(STAMP)

test: $(STAMP)  ## unit + integration tests (real SUMO through libsumo)
	$(BIN)/python -m pytest -q

test-ns3: $(STAMP)  ## the ns-3-in-the-loop test (installs the optional ns3 extra, GPL-2.0; ~11 min the first time)
	$(BIN)/python -m pip install --quiet -e '.[dev,ns3]'
	$(BIN)/python -m pytest -q tests/integration/test_ns3_backend.py

straight-road: $(STAMP)  ## paper section 6.1 scenario -> results/straight_road/<run-id>/
	$(BIN)/dynaroute run sumo_scenarios/straight_road

lane-merge: $(STAMP)  ## two lanes narrow to one -> results/lane_merge/<run-id>/
	$(BIN)/dynaroute run sumo_scenarios/lane_merge

experiment-platoon: $(STAMP)  ## experiment 2: every controller x 30 conditions (leaders, channels, relays) x 5 seeds
	$(BIN)/dynaroute experiment platoon --seeds 5 --out $(RESULTS)/experiment_platoon

sensitivity: $(STAMP)  ## DMPC vs beacon loss 0-100% x 3 leader modes x relay none/platoon+rsu x 5 seeds
	$(BIN)/dynaroute experiment sensitivity --seeds 5 --out $(RESULTS)/experiment_sensitivity

network-experiment: $(STAMP)  ## experiment 1: L_sat sweep, then 7 variants (4 methods, queue term, 2 on the Table-1 channel) x (6 loads + 2 intervals, relative to L_sat) x 5 seeds, and the eq. 19 ablation
	$(BIN)/dynaroute experiment network --seeds 5 --duration 10 --out $(RESULTS)/experiment_network

joint-experiment: $(STAMP)  ## joint vs sequential / route-only / control-only, 6 conditions x 5 seeds of 10 s
	$(BIN)/dynaroute experiment joint --seeds 5 --duration 10 --out $(RESULTS)/experiment_joint

sweep: $(STAMP)  ## small default sweep (load x router, 2 seeds) on all cores -> results/sweeps/load_router/
	$(BIN)/dynaroute sweep sweeps/load_router.toml --out $(RESULTS)/sweeps/load_router

bench: $(STAMP)  ## timing of the loop, our overhead over bare libsumo, cost against size (8-1000 vehicles), sweep throughput, DMPC solvers, routers, joint -> results/bench.json, docs/bench_*.md
	$(BIN)/dynaroute bench sumo_scenarios/straight_road --repeat 5 --out results/bench.json --docs docs

validate-channel: $(STAMP)  ## the abstract channel against the committed ns-3 reference -> results/validate_channel/
	$(BIN)/dynaroute validate channel --out $(RESULTS)/validate_channel

ns3-reference: $(STAMP)  ## regenerate validation/ns3_pdr_vs_distance.csv with ns-3 (installs the optional ns3 extra, GPL-2.0)
	$(BIN)/python -m pip install --quiet -e '.[dev,ns3]'
	$(BIN)/python scripts/ns3_reference.py --out validation/ns3_pdr_vs_distance.csv

lint: $(STAMP)  ## ruff
	$(BIN)/ruff check dynaroute_sumo tests scripts

clean:  ## remove results, cached networks and the virtual environment
	find results -mindepth 1 ! -name .gitkeep -exec rm -rf {} +
	rm -rf sumo_scenarios/*/build .pytest_cache .ruff_cache .hypothesis
	rm -rf $(VENV) *.egg-info
