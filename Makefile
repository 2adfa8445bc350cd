# Two set-up commands on a fresh machine: `make demo` and `make test`.
# Each creates the virtual environment it needs (.venv) on first use.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: venv test lint demo paper bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	$(PY) -m pip install --quiet --no-deps MAVProxy==1.8.75 pyserial==3.5  # console only: no GUI deps
	touch $(STAMP)

venv: $(STAMP)

lint: $(STAMP)
	$(PY) -m ruff check .

test: $(STAMP)
	$(PY) -m ruff check .
	MAVLINK20=1 $(PY) -m pytest -q

demo: $(STAMP)
	MAVLINK20=1 $(VENV)/bin/gs demo --out runs/demo

paper: $(STAMP)
	MAVLINK20=1 $(PY) -m experiments.paper --out results/paper

bench: $(STAMP)
	MAVLINK20=1 $(PY) -m bench.run

clean:
	rm -rf $(VENV) results runs .pytest_cache .ruff_cache
