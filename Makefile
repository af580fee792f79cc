# DexEMG — set-up, tests, demo and benchmarks. Every target creates .venv if needed.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
DEXEMG := $(VENV)/bin/dexemg
STAMP := $(VENV)/.installed
DEMO := demo_out

.PHONY: setup test demo bench bench-full lint clean

setup: $(STAMP)

# torch first, pinned: the CPU wheel on disk; a looser pin would pull a multi-GB CUDA build.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# Two pytest workers (pytest-xdist): the suite on both cores of the 2-core target machine.
test: setup
	$(PY) -m pytest -n 2

# ruff for style; lint-imports for the layer contract in pyproject.toml (which way imports point);
# mypy for the types and Protocols of src/ ([tool.mypy] in pyproject.toml).
lint: setup
	$(VENV)/bin/ruff check src tests benchmarks scripts
	$(VENV)/bin/lint-imports
	$(VENV)/bin/mypy src

# The whole pipeline on the built-in synthetic operator: record a training and a held-out
# session, retarget both, train EMG2Pose (2-minute budget) and the ridge (penalty chosen by
# cross-validation) and mean-pose baselines, evaluate on the held-out session (a new armband
# placement; active-frame figures, each model beside both baselines), drive the simulated hand
# from replayed EMG, run a small grasp benchmark.
demo: setup
	mkdir -p $(DEMO)
	$(DEXEMG) record --source synthetic --duration 3m --user 0 --session 0 -o $(DEMO)/train.mcap --force
	$(DEXEMG) record --source synthetic --duration 1m --user 0 --session 3 -o $(DEMO)/heldout.mcap --force
	$(DEXEMG) info $(DEMO)/train.mcap
	$(DEXEMG) retarget $(DEMO)/train.mcap -o $(DEMO)/train.labelled.mcap --force
	$(DEXEMG) retarget $(DEMO)/heldout.mcap -o $(DEMO)/heldout.labelled.mcap --force
	$(DEXEMG) train $(DEMO)/train.labelled.mcap --out $(DEMO)/emg2pose --time-budget 2m --force
	$(DEXEMG) train $(DEMO)/train.labelled.mcap --model ridge --out $(DEMO)/ridge --force
	$(DEXEMG) train $(DEMO)/train.labelled.mcap --model mean --out $(DEMO)/mean --force
	$(DEXEMG) eval --model $(DEMO)/emg2pose/best.pt --baseline $(DEMO)/ridge/best.pt \
	  --baseline $(DEMO)/mean/best.pt $(DEMO)/heldout.labelled.mcap -o $(DEMO)/report --force
	$(DEXEMG) teleop --sim --model $(DEMO)/emg2pose/best.pt --emg replay:$(DEMO)/heldout.labelled.mcap \
	  --duration 10s --no-panel --log $(DEMO)/teleop.mcap --force
	$(DEXEMG) sim bench --trials 2 --conditions trained -o $(DEMO)/sim --force
	@echo "demo done: report in $(DEMO)/report/report.html, teleop log $(DEMO)/teleop.mcap"

# Every benchmark in benchmarks/registry.py, with --quick (the quick variant of each results
# file); bench-full runs the full set (hours on 2 cores). docs/benchmarks.md lists them.
bench: setup
	$(PY) benchmarks/registry.py --run quick

bench-full: setup
	$(PY) benchmarks/registry.py --run full


clean:
	rm -rf $(DEMO) .pytest_cache .ruff_cache .import_linter_cache .grimp_cache
