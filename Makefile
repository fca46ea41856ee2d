# Fluid Fish: `make demo` sets up and runs the main job, `make test` sets up and runs the tests.
VENV ?= .venv
PY := $(VENV)/bin/python
export AMENT_PREFIX_PATH := $(abspath $(VENV))
export VENV := $(abspath $(VENV))

.PHONY: robustness-map replication-controls replication-controls-report replication-sine-grid replication-rules test-busy replication-limits replication-limits-save replication-limits-report replication-full-save optimisers optimisers-ppo optimisers-save optimisers-report optimisers-pilot optimisers-ppo-rewards robustness-ellipsoid-gaits rl-setup setup lint test test-fast demo bench soak dask-worker robustness replication replication-full replication-full-report replication-pybullet-report replication-sensitivity replication-sensitivity-report replication-md clean clean-venv

setup:
	@bash tools/setup.sh

# ruff at ament_flake8's 99 columns (pyproject.toml's [tool.ruff]): lint, then the format check.
lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

# The suite on TEST_JOBS processes (pytest-xdist; each claims a ROS domain of its own, and each
# test file runs whole on one of them, so a module's fixtures are made once). 2 for this
# 2-core machine; TEST_JOBS=auto on a bigger one, TEST_JOBS=0 for one process.
TEST_JOBS ?= 2
test: lint
	$(PY) -m pytest -q -n $(TEST_JOBS) --dist loadfile $(PYTEST_ARGS)

# The suite under load, as CI must survive it: a fresh clone, one core kept busy, another run
# on its own domain, RUNS suites in a row (tools/busy_suite.sh; about 15-20 min a suite).
RUNS ?= 5
test-busy:
	RUNS=$(RUNS) bash tools/busy_suite.sh

test-fast: setup
	$(PY) -m pytest -q -m "not ros" $(PYTEST_ARGS)

DEMO := runs/demo-$(shell date -u +%Y%m%dT%H%M%SZ)
demo: setup
	$(VENV)/bin/fluidfish evolve --generations 5 --population 30 --seed 1 --fluid-density 998.2 --out $(DEMO) --bag $(DEMO)/bag
	$(VENV)/bin/fluidfish analyze $(DEMO)/bag --out $(DEMO)/figures
	@echo "demo: results in $(DEMO): generations.csv, best_genome.json, bag/ (rosbag2, MCAP), figures/ (PNG, GIF, summary.md)"

# The paper's experiments at the reduced scale REPLICATION.md states (resumable: run it again to
# continue), then its figures and statistics into docs/replication/. That run was made on PyBullet,
# before the MuJoCo world existed, and stays on it so that this target regenerates what it reports.
REPLICATION_SCALE ?= --trials 10 --generations 50 --population 30
replication: setup
	$(VENV)/bin/fluidfish experiment all --baselines $(REPLICATION_SCALE) --engine pybullet --out runs/replication --resume
	$(VENV)/bin/fluidfish analyze runs/replication --out docs/replication
	cp runs/replication/summary.md runs/replication/summary.json docs/replication/

# The paper's full scale: 8 conditions x 30 trials x 250 generations x 30, on the MuJoCo world (the
# experiment's default engine; about 2 h on 2 idle cores, 14 h on PyBullet).
# Trials run trial-major, so a partial run has equal trials per condition. Stop it at any time and
# run it again to continue; replication-full-report draws whatever trials are finished.
replication-full: setup
	$(PY) tools/finished_trials.py restore docs/replication/full/trials runs/full-mujoco
	nice -n 19 $(VENV)/bin/fluidfish experiment all --trials 30 --generations 250 --population 30 --out runs/full-mujoco --resume
	$(MAKE) replication-full-save replication-full-report

# Keep the full grid's finished trials (their results, best genomes and mid-run elites) in
# docs/replication/full/trials, so that the next session's --resume continues it.
replication-full-save: setup
	$(PY) tools/finished_trials.py save runs/full-mujoco docs/replication/full/trials

replication-full-report: setup
	$(VENV)/bin/fluidfish analyze runs/full-mujoco --out docs/replication/full
	cp runs/full-mujoco/summary.md runs/full-mujoco/summary.json runs/full-mujoco/timing.json docs/replication/full/
	$(MAKE) replication-md

# Claims 1-8 judged by docs/replication/RULES.md on the paper's scale: every trial's gait measured
# again from its genome (runs/full-mujoco, made by replication-full), into docs/replication/full/
# rules.{json,md}; then REPLICATION.md.
replication-rules: setup
	$(PY) -m fluidfish_lab.analysis.verdicts runs/full-mujoco docs/replication/full --controls runs/controls
	$(MAKE) replication-md

# The controls of RULES.md section 6 that evolve: random search of the RCGA's budget in air and
# water (claim 4b), and the paper's literal setting (its drag law, one engine step of 1/60 s, no
# centre-of-mass law) across the six densities, 10 trials x 250 x 30, on the MuJoCo world: the
# grid's engine, so that random search meets the RCGA it is judged against on the same physics,
# and a joint-coordinate integrator that drifts as PhysX's and PyBullet's do (docs/model.md);
# resumable, about 20 min on 2 cores (on PyBullet, --engine pybullet, about 3 h).
CONTROLS_SCALE := --trials 10 --generations 250 --population 30
replication-controls: setup
	$(PY) tools/finished_trials.py restore docs/replication/controls/trials runs/controls
	nice -n 19 $(VENV)/bin/fluidfish experiment controls --engine mujoco $(CONTROLS_SCALE) --out runs/controls --resume
	$(PY) tools/finished_trials.py save runs/controls docs/replication/controls/trials
	$(MAKE) replication-controls-report

# The controls' numbers (docs/replication/controls/controls.json: random search against the
# grid's RCGA, the literal setting with its drift in vacuum and its claims by the rules), then
# claim 4b by the rules and REPLICATION.md.
replication-controls-report: setup
	$(PY) -m fluidfish_lab.analysis.control_runs runs/controls runs/full-mujoco docs/replication/controls
	$(MAKE) replication-rules

# The sine baseline over a grid that contains its optimum (frequencies to the controller's
# Nyquist rate, waves either way, amplitudes to the joint limit), per condition of the grid:
# docs/replication/controls/sine_grid.{csv,md} (a minute).
replication-sine-grid: setup
	$(PY) -m fluidfish_lab.analysis.controls docs/replication/controls

# A sensitivity study of an unstated parameter behind claim 5 (5 joints less far than 2): the
# torque per joint. Here the fish's joints share 0.02 N m (2 joints: 0.01 each, as in the grid).
replication-sensitivity: setup
	$(PY) tools/finished_trials.py restore docs/replication/sensitivity-torque/trials runs/sensitivity-torque
	nice -n 19 $(VENV)/bin/fluidfish experiment topology --total-torque 0.02 --trials 10 --generations 250 --population 30 --out runs/sensitivity-torque --resume
	$(MAKE) robustness-rules-tau0.02 replication-sensitivity-report

replication-sensitivity-report: setup
	$(VENV)/bin/fluidfish analyze runs/sensitivity-torque --out docs/replication/sensitivity-torque
	cp runs/sensitivity-torque/summary.md runs/sensitivity-torque/summary.json runs/sensitivity-torque/timing.json docs/replication/sensitivity-torque/
	$(MAKE) replication-md

# The same grid's partial run on PyBullet (runs/full, stopped at 55 trials when the MuJoCo world
# came), which REPLICATION.md compares trial by trial.
replication-pybullet-report: setup
	$(VENV)/bin/fluidfish analyze runs/full --out docs/replication/full-pybullet
	cp runs/full/summary.md runs/full/summary.json runs/full/timing.json docs/replication/full-pybullet/

# The robustness study of the verdicts (REPLICATION.md "Robustness"): the paper's grid at 10
# trials x 250 x 30 under the default physics and under each variant declared in
# fluidfish_lab/grid.py (ROBUSTNESS; `fluidfish experiment --list-variants`), in
# runs/robust-NAME (resumable: run it again to continue). `make robustness-NAME` runs one and
# draws its report into docs/replication/robustness/NAME/; `make robustness` runs them all.
robustness: setup
	for v in $$($(VENV)/bin/fluidfish experiment --list-variants); do $(MAKE) robustness-$$v || exit 1; done

robustness-%: setup
	$(PY) tools/finished_trials.py restore docs/replication/robustness/$*/trials runs/robust-$*
	nice -n 19 $(VENV)/bin/fluidfish experiment robustness --variant $* --out runs/robust-$* --resume
	$(MAKE) robustness-rules-$* robustness-report-$*

# A variant's claims 1-8 judged by docs/replication/RULES.md (each trial's gait measured again
# from its genome, claim 7's mid-run elite from its bag; both cached beside the genome and kept),
# into docs/replication/robustness/NAME/rules.{json,md}. The default row is the paper's scale's
# first 10 trials of each condition.
robustness-rules-default: setup
	$(PY) tools/finished_trials.py restore docs/replication/full/trials runs/full-mujoco
	$(PY) -m fluidfish_lab.analysis.verdicts runs/full-mujoco docs/replication/robustness/default --trials 10 --variant
	$(MAKE) robustness-map
	$(PY) tools/finished_trials.py save runs/full-mujoco docs/replication/full/trials

# The shared torque's row: the grid's fluids (its first 10 trials) with the sensitivity study's
# topologies (make replication-sensitivity), its trials kept as a variant's.
robustness-rules-tau0.02: setup
	$(PY) tools/finished_trials.py restore docs/replication/full/trials runs/full-mujoco
	$(PY) tools/finished_trials.py restore docs/replication/sensitivity-torque/trials runs/sensitivity-torque
	$(PY) -m fluidfish_lab.analysis.verdicts runs/full-mujoco docs/replication/robustness/tau0.02 --trials 10 --variant --replaced-by runs/sensitivity-torque
	$(MAKE) robustness-map
	$(PY) tools/finished_trials.py save runs/sensitivity-torque docs/replication/sensitivity-torque/trials

robustness-rules-%: setup
	$(PY) tools/finished_trials.py restore docs/replication/robustness/$*/trials runs/robust-$*
	$(PY) -m fluidfish_lab.analysis.verdicts runs/robust-$* docs/replication/robustness/$* --variant
	$(MAKE) robustness-save-$* robustness-map

# The variants' verdicts by RULES.md in one picture: docs/replication/robustness/fig_rules.png
# (and .csv), a row a variant, a column a claim; fig_rules_parts.png (and .csv), a column a part.
robustness-map: setup
	$(PY) -m fluidfish_lab.analysis.robustness_map docs/replication/robustness

# The finished trials of a variant, kept in the repository (tools/finished_trials.py: results,
# not bags), so that a variant longer than one session continues in the next; run it while the
# variant runs to keep what has finished so far, and commit docs/replication/robustness/NAME.
robustness-save-%: setup
	$(PY) tools/finished_trials.py save runs/robust-$* docs/replication/robustness/$*/trials

# What the fish evolved under MuJoCo's ellipsoid model swims by: two of its genomes swum again
# with the model's lift terms off and under the other fluid models (docs/model.md, "MuJoCo's fluid models").
robustness-ellipsoid-gaits: setup
	$(PY) tools/ellipsoid_gaits.py docs/replication/robustness/mujoco-ellipsoid/ellipsoid_gaits.csv

robustness-report-%: setup
	$(VENV)/bin/fluidfish analyze runs/robust-$* --out docs/replication/robustness/$* --no-gif
	cp runs/robust-$*/summary.md runs/robust-$*/summary.json runs/robust-$*/timing.json runs/robust-$*/experiment.json docs/replication/robustness/$*/
	$(MAKE) replication-md

# The actuator's limits swept (docs/replication/RULES.md section 6): each joint's torque limit x
# the six densities, and the speed cap x three torques in air and water, 10 trials x 250 x 30 a
# cell (resumable; its finished trials kept in docs/replication/limits/trials, as the
# robustness variants'); `make replication-limits-save` while it runs, then commit.
LIMITS_SCALE := --trials 10 --generations 250 --population 30
replication-limits: setup
	$(PY) tools/finished_trials.py restore docs/replication/limits/trials runs/limits
	nice -n 19 $(VENV)/bin/fluidfish experiment limits $(LIMITS_SCALE) --out runs/limits --resume
	$(MAKE) replication-limits-save replication-limits-report

replication-limits-save: setup
	$(PY) tools/finished_trials.py save runs/limits docs/replication/limits/trials

replication-limits-report: setup
	$(VENV)/bin/fluidfish analyze runs/limits --out docs/replication/limits --no-gif
	cp runs/limits/summary.md runs/limits/summary.json runs/limits/timing.json runs/limits/experiment.json docs/replication/limits/

# The field's optimisers on the paper's task at its budget (REPLICATION.md "The field's
# optimisers"): RCGA, CMA-ES, ARS and OpenAI-ES, 10 seeds of 250 x 30 each in water with 2 joints
# (resumable), then its report; `make optimisers-ppo` adds PPO (stable-baselines3 and torch,
# installed by `make rl-setup`: about 3 GB of wheels). `make optimisers-pilot` re-runs the pilot
# that chose the evolution strategies' settings, `make optimisers-ppo-rewards` the comparison of
# PPO's rewards (a few minutes).
OPT_SCALE := --trials 10 --generations 250 --population 30
optimisers: setup
	$(PY) tools/finished_trials.py restore docs/replication/optimisers/trials runs/optimisers
	nice -n 19 $(VENV)/bin/fluidfish experiment optimisers $(OPT_SCALE) --out runs/optimisers --resume
	$(MAKE) optimisers-save optimisers-report

optimisers-ppo: rl-setup
	$(PY) tools/finished_trials.py restore docs/replication/optimisers/trials runs/optimisers
	nice -n 19 $(VENV)/bin/fluidfish experiment optimisers --ppo $(OPT_SCALE) --out runs/optimisers --resume
	$(MAKE) optimisers-save optimisers-report

# The study's finished trials kept in the repository, as for the robustness variants (run it
# while the study runs, then commit docs/replication/optimisers/trials).
optimisers-save: setup
	$(PY) tools/finished_trials.py save runs/optimisers docs/replication/optimisers/trials

optimisers-report: setup
	$(VENV)/bin/fluidfish analyze runs/optimisers --out docs/replication/optimisers --no-gif
	cp runs/optimisers/summary.md runs/optimisers/summary.json runs/optimisers/timing.json runs/optimisers/experiment.json docs/replication/optimisers/
	$(MAKE) replication-md

optimisers-pilot: setup
	mkdir -p docs/replication/optimisers
	$(PY) tools/optimiser_pilot.py docs/replication/optimisers/pilot.csv

optimisers-ppo-rewards: rl-setup
	mkdir -p docs/replication/optimisers
	$(PY) tools/ppo_rewards.py docs/replication/optimisers/ppo_rewards.csv

rl-setup: setup
	$(PY) -m pip install --quiet --disable-pip-version-check -e ".[rl]"

# REPLICATION.md, rendered from its template and the summaries above (every number in it).
replication-md: setup
	$(VENV)/bin/fluidfish report --docs docs/replication --template docs/replication/REPLICATION.template.md --out REPLICATION.md

# A Dask worker of this environment for `fluidfish experiment --scheduler` (docs/cluster.md): make dask-worker SCHEDULER=tcp://HOST:8786 [NWORKERS=2]
NWORKERS ?= $(shell nproc)
dask-worker: setup
	@test -n "$(SCHEDULER)" || { echo "make dask-worker: give SCHEDULER=tcp://HOST:8786 (the scheduler's address)" >&2; exit 2; }
	$(VENV)/bin/dask worker $(SCHEDULER) --nworkers $(NWORKERS) --nthreads 1

bench: setup
	$(VENV)/bin/fluidfish bench --record docs/bench.md

# 300 paper-length episodes through the three nodes: memory per process, no process left after.
soak: setup
	$(VENV)/bin/fluidfish soak --episodes 300 --steps 300 --population 4

clean:
	rm -rf build .pytest_cache

clean-venv: clean
	rm -rf $(VENV)
