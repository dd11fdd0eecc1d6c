# Two commands on a fresh machine with Python 3.11 (see README):
#   make run    set up .venv and run the main job (the default study)
#   make test   set up .venv and run the whole test suite
PY ?= $(shell command -v python3.11 || command -v python3)
SHELL := /bin/bash
.SHELLFLAGS := -o pipefail -c
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: run test bench studies benchmarks qpsets clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[all,test]'
	touch $(STAMP)

# The main job's own output directory is replaced on every `make run` (--overwrite); a study run
# by hand into a directory that already holds runs is refused unless --resume or --overwrite.
run: $(STAMP)
	$(BIN)/mpcbench run --overwrite

# The gates first (lint, types), then the whole test suite over TEST_WORKERS processes
# (pytest-xdist; CI's machine has 2 cores).
TEST_WORKERS ?= 2
test: $(STAMP)
	@command -v chromium >/dev/null || command -v chromium-browser >/dev/null || \
		{ apt-get install -y -q chromium >/dev/null 2>&1 && echo "installed Debian's chromium (the HTML report's browser test)"; } || \
		echo "chromium could not be installed here: the HTML report's browser test will be skipped"
	$(BIN)/ruff check mpcbench solvers tests docs/plugin_example docs/system_example
	$(BIN)/mypy
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS)

bench: benchmarks

# Regenerate every committed table, figure and trace under results/ (about 32 minutes on 2 cores, 10 of them the budgets sweep).
studies: $(STAMP)
	for s in default optimisers disturbance robustness switching presets smoke budgets horizon realism systems; do \
		$(BIN)/mpcbench run studies/$$s.toml --workers 2 --quiet --overwrite --out results/$$s || exit 1; \
	done
	$(BIN)/mpcbench frontier results/budgets > /dev/null
	$(BIN)/mpcbench bench-horizon --quiet --out results/horizon/open-loop > /dev/null
	for s in masses afti16 cartpole; do \
		$(BIN)/mpcbench bench-horizon --system $$s --horizons 5,10,20,50,100,200 --steps 30 \
			--quiet --out results/horizon/system-$$s > /dev/null || exit 1; \
	done
	$(MAKE) qpsets

# The exported closed-loop QP set (62 seed QPs along the tuned cascade's flight; the files stay out
# of git) judged by certificate at every accuracy setting, beside qpbenchmark's verdicts on them.
qpsets: $(STAMP)
	rm -rf results/qpsets
	$(BIN)/mpcbench bench-qp --preset seed --steps 62 --backends daqp --export results/qpsets/qps > /dev/null
	$(BIN)/mpcbench bench-qp --problems results/qpsets/qps --qpbenchmark --out results/qpsets > /dev/null

# The performance benchmarks quoted in the README (ratios against their reference, one run each);
# everything printed is kept in results/bench/benchmarks.txt.
benchmarks: $(STAMP)
	mkdir -p results/bench
	{ $(BIN)/mpcbench bench sim && \
	  $(BIN)/mpcbench bench sim --controller mpc-smc --backend daqp && \
	  $(BIN)/mpcbench bench sim --controller mpc-smc --backend riccati --formulation sparse --prediction-horizon 100 --control-horizon full --duration 10 --repeat 3 && \
	  $(BIN)/mpcbench bench sim --controller mpc-smc --preset tuned-attitude --backend riccati --formulation sparse --prediction-horizon 100 --control-horizon full --duration 10 --repeat 3 && \
	  $(BIN)/mpcbench bench sim --plant rotorpy --duration 20 --dt 0.005 --repeat 1 && \
	  $(BIN)/mpcbench bench runner && \
	  $(BIN)/mpcbench bench meta --out results/bench && \
	  $(BIN)/mpcbench bench-qp --preset seed --out results/bench && \
	  $(BIN)/mpcbench bench-qp --preset tuned --out results/bench && \
	  $(BIN)/mpcbench bench-nmpc --compare && \
	  $(BIN)/mpcbench bench-nmpc --compare --disturbance seed --kappa 0.05; } 2>&1 | tee results/bench/benchmarks.txt
	for s in masses afti16 cartpole; do $(BIN)/mpcbench bench sim --system $$s || exit 1; done \
		> results/bench/system_sim.txt
	$(BIN)/mpcbench bench store > results/bench/bench_store.md
	$(BIN)/mpcbench bench store --large 100000 > results/bench/bench_store_large.md
	@echo "Missed targets (every line with a target is marked PASS or MISS):"
	@grep -hE '^MISS|\| MISS +\|' results/bench/benchmarks.txt results/bench/bench_store.md \
		results/bench/system_sim.txt \
		|| echo "  none"

clean:
	rm -rf $(VENV)
