# Two commands a fresh machine needs (see README):
#   make demo   - create .venv, install, run a filtered demo rollout on the built-in scenario
#   make test   - create .venv, install with every extra, run the test suite
#   make lint   - ruff and mypy over the package (CI runs it before the tests)
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test bench lint clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch first and pinned: a CPU build is on disk; anything else pulls a multi-GB CUDA build
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[viz,train,solvers,dev,ray]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/mlccst rollout --scenario paper --method mlccst --steps 1500 --seed 0 \
		--out runs/demo --save-trajectory --snapshots 1,700,1500

test: $(STAMP)
	$(PY) -m pytest -n 2 -q

bench: $(STAMP)
	$(PY) benchmarks/bench_shield.py

lint: $(STAMP)
	$(VENV)/bin/ruff check mlccst_env tests benchmarks train.py
	$(VENV)/bin/mypy

clean:
	rm -rf $(VENV) runs .pytest_cache
