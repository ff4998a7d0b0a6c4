# Quick start:  make run   (reproduce the paper into results/)
#               make test  (the whole test suite)
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test lint clean venv

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e ".[test,dask,notebooks,bench]"
	touch $(STAMP)

venv: $(STAMP)

# BLAS on one thread: SLSQP's iterates depend on the summation order of a threaded BLAS (measured: the
# v_max = 2.4 row took 83 SLSQP iterations on one thread, 126 on two, before SLSQP checked the shortest-path
# certificate first), so the report is the same every run
run: $(STAMP)
	OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 $(BIN)/scp-planner reproduce --out results

test: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check scp_planner tests experiments

clean:
	rm -rf $(VENV) results .pytest_cache
