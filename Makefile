# Two commands a fresh machine needs (see README):
#   make demo   - create .venv, install, run a filtered demo rollout on the built-in scenario
#   make test   - create .venv, install with every extra, run the test suite
#   make lint   - ruff and mypy over the package (CI runs it before the tests)
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test bench lint clean core-check rllib-check

$(STAMP): pyproject.toml Makefile
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch first and pinned: a CPU build is on disk; anything else pulls a multi-GB CUDA build
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[viz,train,solvers,dev,ray,torchrl]'
	# compile the numba kernels once into their on-disk cache (~46 s of CPU; parallel on idle cores), so no run compiles
	$(PY) -m mlccst_env.kernels
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/mlccst rollout --scenario paper --method mlccst --steps 1500 --seed 0 \
		--out runs/demo --overwrite --save-trajectory --snapshots 1,700,1500

test: $(STAMP)
	$(PY) -m pytest -n 2 -q

# Quick pass of the five speed benchmarks (small sizes, few rounds; see benchmarks/README.md
# for the full runs). BASELINE=<git ref> adds the before column measured in the same run:
#   make bench BASELINE=bccb3dd
BENCH_BASE = $(if $(BASELINE),--baseline $(BASELINE))
bench: $(STAMP)
	$(PY) -c "import mpe2" 2>/dev/null || $(PY) -m pip install --quiet -e '.[bench]'
	$(PY) benchmarks/bench_filter.py --sizes 8 64 256 --calls 60 --rounds 3 $(BENCH_BASE)
	$(PY) benchmarks/bench_env.py --seconds 0.3 --rounds 3 $(BENCH_BASE)
	$(PY) benchmarks/bench_ppo.py --timesteps 4096 --rounds 1 $(BENCH_BASE)
	$(PY) benchmarks/bench_qp.py --sizes 8 64 --states 30 --rounds 3 $(BENCH_BASE)
	$(PY) benchmarks/bench_torchrl.py --batch 64 --seconds 0.5 --rounds 3 $(BENCH_BASE)

lint: $(STAMP)
	$(VENV)/bin/ruff check mlccst_env tests benchmarks train.py
	$(VENV)/bin/mypy

# The three commands on the core install (no extras, no torch), as after `pip install mlccst_env`:
# figures and GIFs are skipped with one line naming the extra; an explicit --snapshots errors.
CORE_VENV ?= .venv-core
CORE_OUT  ?= runs/core-check
CORE      := $(CORE_VENV)/bin/mlccst

$(CORE_VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(CORE_VENV)
	echo '*' > $(CORE_VENV)/.gitignore
	$(CORE_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(CORE_VENV)/bin/python -m pip install --quiet -e .
	$(CORE_VENV)/bin/python -m mlccst_env.kernels
	touch $@

core-check: $(CORE_VENV)/.installed
	$(CORE_VENV)/bin/python -c "import importlib.util as u, sys; \
		extra = [m for m in ('matplotlib', 'imageio', 'torch', 'ray', 'osqp') if u.find_spec(m)]; \
		sys.exit(f'not a core install, has {extra}' if extra else 0)"
	$(CORE) rollout --num-robots 6 --steps 20 --save-trajectory --quiet --overwrite \
		--out $(CORE_OUT)/rollout
	$(CORE) compare --num-robots 6 --steps 20 --methods mlccst mccst --quiet --overwrite \
		--out $(CORE_OUT)/compare
	$(CORE) scale --sizes 6 8 --trials 1 --methods mlccst mccst --steps 20 --workers 2 \
		--quiet --overwrite --out $(CORE_OUT)/scale
	if $(CORE) rollout --num-robots 6 --steps 2 --snapshots 1 --quiet --overwrite \
		--out $(CORE_OUT)/snapshots; then echo 'core-check: --snapshots must fail'; exit 1; fi
	@echo "core-check: rollout, compare and scale ran on the core install"

# `mlccst train --backend rllib` in a venv of its own: RLlib pins gymnasium 1.2.2, the main
# venv has 1.4. Tiny RLlib runs (local sampling, two env runners), eval and the exported policy.
RLLIB_VENV ?= .venv-rllib

$(RLLIB_VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(RLLIB_VENV)
	echo '*' > $(RLLIB_VENV)/.gitignore
	$(RLLIB_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(RLLIB_VENV)/bin/python -m pip install --quiet torch==2.13.0
	$(RLLIB_VENV)/bin/python -m pip install --quiet -e '.[rllib,dev]'
	$(RLLIB_VENV)/bin/python -m mlccst_env.kernels
	touch $@

rllib-check: $(RLLIB_VENV)/.installed
	$(RLLIB_VENV)/bin/python -m pytest -q tests/test_rllib.py

clean:
	rm -rf $(VENV) runs .pytest_cache
