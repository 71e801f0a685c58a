# Two commands on a fresh machine: `make demo` (the main job on built-in defaults) and
# `make test`. Both build .venv with python3.12 when it is missing or older than the
# dependency files. Camera views and policy videos render headless with MuJoCo on EGL: pip
# brings PyOpenGL (via mujoco) and PyAV; the EGL library itself is the system's (Mesa libEGL,
# llvmpipe without a GPU), which pip cannot install.
PYTHON ?= python3.12
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export HF_HUB_OFFLINE ?= 1
export PYTHONUNBUFFERED := 1

.PHONY: venv demo test lint bench fuzz-long clean

venv: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e ".[dev]"
	@touch $(STAMP)

# The main job: transfer arm1/euclid -> arm2/manhattan (V5a) with a 1k-step target budget.
demo: $(STAMP)
	$(BIN)/rc-offline transfer --budget 1k --out runs/demo --overwrite

# The suite runs on pytest-xdist workers, one per core that other work leaves free (two on an
# idle two-core machine; none, i.e. in this process, beside busy neighbours, where a second
# worker only adds its imports); PYTEST_WORKERS=2 or 0 decides instead. Each test module is
# one unit of work, so its module-scoped fixtures (and the Ray tests' one cluster) are built
# once; the Ray tests' module, the longest, is handed out first (tests/conftest.py).
PYTEST_WORKERS ?= auto
PARALLEL := -n $(PYTEST_WORKERS) --dist loadfile

# The tests marked bitexact compare the bits of two computations made in one process; they
# run once more under another CPU kernel family (MKL's compatible path, ATen's scalar kernels),
# so a test whose equality holds only for this CPU's SIMD kernels fails here, not on a user's.
# (A handful of tests: in this process, where workers would cost more than they save; one of
# them checks that torch took the kernel family asked for.)
BITEXACT_KERNELS := MKL_CBWR=COMPATIBLE ATEN_CPU_CAPABILITY=default

test: $(STAMP)
	$(BIN)/ruff check rc_offline tests benchmarks
	$(BIN)/python -m pytest tests -q -p no:cacheprovider --durations=10 $(PARALLEL)
	$(BITEXACT_KERNELS) $(BIN)/python -m pytest tests -q -p no:cacheprovider -m bitexact

# On demand, not in `make test`: every fuzz target with hypothesis's "long" profile (1000
# examples each instead of 60; see docs/RELIABILITY.md for its last run and wall time).
fuzz-long: $(STAMP)
	RC_OFFLINE_HYPOTHESIS_PROFILE=long $(BIN)/python -m pytest tests/test_reliability_fuzz.py \
		-q -s -p no:cacheprovider --durations=0

lint: $(STAMP)
	$(BIN)/ruff check rc_offline tests benchmarks

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_envs.py

clean:
	rm -rf $(VENV) runs reports .pytest_cache .ruff_cache
