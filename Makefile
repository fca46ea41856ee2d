# Fluid Fish: `make demo` sets up and runs the main job, `make test` sets up and runs the tests.
VENV ?= .venv
PY := $(VENV)/bin/python
export AMENT_PREFIX_PATH := $(abspath $(VENV))
export VENV := $(abspath $(VENV))

.PHONY: setup test test-fast demo bench replication clean clean-venv

setup:
	@bash tools/setup.sh

test: setup
	$(PY) -m pytest -q $(PYTEST_ARGS)

test-fast: setup
	$(PY) -m pytest -q -m "not ros" $(PYTEST_ARGS)

DEMO := runs/demo-$(shell date -u +%Y%m%dT%H%M%SZ)
demo: setup
	$(VENV)/bin/fluidfish evolve --generations 5 --population 30 --seed 1 --fluid-density 998.2 --out $(DEMO) --bag $(DEMO)/bag
	$(VENV)/bin/fluidfish analyze $(DEMO)/bag --out $(DEMO)/figures
	@echo "demo: results in $(DEMO): generations.csv, best_genome.json, bag/ (rosbag2, MCAP), figures/ (PNG, GIF, summary.md)"

# The paper's experiments at the scale REPLICATION.md states (resumable: run it again to continue),
# then its figures and statistics into docs/replication/.
REPLICATION_SCALE ?= --trials 10 --generations 50 --population 30
replication: setup
	$(VENV)/bin/fluidfish experiment all --baselines $(REPLICATION_SCALE) --out runs/replication --resume
	$(VENV)/bin/fluidfish analyze runs/replication --out docs/replication
	cp runs/replication/summary.md runs/replication/summary.json docs/replication/

bench: setup
	$(VENV)/bin/fluidfish bench

clean:
	rm -rf build .pytest_cache

clean-venv: clean
	rm -rf $(VENV)
