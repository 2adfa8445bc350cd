# Two set-up commands on a fresh machine: `make demo` and `make test`.
# Each creates the virtual environment it needs (.venv) on first use.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: venv test lint demo paper compare sweep tune bench soak clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,experiments]'
	$(PY) -m pip install --quiet --no-deps MAVProxy==1.8.75 pyserial==3.5  # console only: no GUI deps
	touch $(STAMP)

venv: $(STAMP)

lint: $(STAMP)
	$(PY) -m ruff check .

# The suite, one test at a time (CI, `.ci/run`): on 2 cores, pytest-xdist workers load the
# machine enough to break real-time and peer tests (measured: 18 of 990 failed at -n 4).
# `make test TEST_WORKERS=4` runs all but the `serial` (wall-clock timing) tests on 4 workers,
# then those alone: faster on a bigger machine, not trusted on 2 cores.
TEST_WORKERS ?= 1
test: $(STAMP)
	$(PY) -m ruff check .
ifeq ($(TEST_WORKERS),1)
	MAVLINK20=1 $(PY) -m pytest -q
else
	MAVLINK20=1 $(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile -m "not serial"
	MAVLINK20=1 $(PY) -m pytest -q -m serial
endif

demo: $(STAMP)
	MAVLINK20=1 $(VENV)/bin/gs demo --out runs/demo

paper: $(STAMP)
	MAVLINK20=1 $(PY) -m experiments.paper --out results/paper

# The paper's scenario through the processes: quadsil's ft, pid, smc and PX4 SITL on simplant
# (PX4 from $$QUADSIL_PEERS or ../shared/peers, instance COMPARE_INSTANCE: 3 is also a test's, so
# no test may run meanwhile; PX4 is skipped without the peers):
# results/compare/{metrics.json, table.md, *.png}, the same without disturbances in
# results/compare/calm/. docs/controller.md, "PX4 in the comparison".
COMPARE_INSTANCE ?= 3
COMPARE_ARGS ?= --px4-tuned
compare: $(STAMP)
	MAVLINK20=1 $(PY) -m experiments.compare --out results/compare --instance $(COMPARE_INSTANCE) $(COMPARE_ARGS)
	MAVLINK20=1 $(PY) -m experiments.compare --out results/compare/calm --scenario calm --instance $(COMPARE_INSTANCE) $(COMPARE_ARGS)

# Every controller over N seeded random scenarios on dask (local cluster; SCHEDULER=tcp://h:8786
# for a remote one): results/sweep/{summary.json, boxplots.png}. Run before `make paper`.
SWEEP_ARGS ?=
sweep: $(STAMP)
	MAVLINK20=1 $(PY) -m experiments.sweep --out results/sweep $(if $(SCHEDULER),--scheduler $(SCHEDULER)) $(SWEEP_ARGS)

# The tuning of docs/controller.md (same rules for ft, pid, smc): results/tuning/tuning.json.
tune: $(STAMP)
	MAVLINK20=1 $(PY) -m experiments.tuning --out results/tuning $(if $(SCHEDULER),--scheduler $(SCHEDULER))

bench: $(STAMP)
	MAVLINK20=1 $(PY) -m bench.run
	MAVLINK20=1 $(VENV)/bin/gs bench --rate 500 --duration 60
	MAVLINK20=1 $(VENV)/bin/gs bench --rate 1000 --duration 60 --json results/bench/bench_1000hz.json
	MAVLINK20=1 $(VENV)/bin/gs bench --lockstep --rate 500 --duration 20 --json results/bench/bench_lockstep.json
	MAVLINK20=1 $(PY) -m bench.bench_scale --max 16 --duration 10

# 10 minutes of one process pair in real time, flying (docs/timing.md); not part of `make bench`.
soak: $(STAMP)
	MAVLINK20=1 $(VENV)/bin/gs bench --soak --duration 600 --json results/bench/soak.json

clean:
	rm -rf $(VENV) results runs .pytest_cache .ruff_cache
