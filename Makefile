# `make test` and `make validate` each set the machine up first (idempotent).
PY := .venv/bin/python

.PHONY: setup petsc test lint typecheck validate bench bench-petsc bench-solvers tune-amg clean

setup:
	bash scripts/setup_env.sh

# PETSc/MPI back end (method="petsc"): Debian's PETSc + mpi4py + petsc4py (docs/petsc.md).
petsc: setup
	bash scripts/setup_petsc.sh

lint: setup
	.venv/bin/ruff check ffdem tests experiments
	.venv/bin/ruff format --check ffdem tests experiments

typecheck: setup
	.venv/bin/mypy ffdem

test: setup petsc lint typecheck
	$(PY) -m pytest -q

validate: setup
	$(PY) -m ffdem validate boussinesq --budget 130 --family-budget 360 --out validation/report
	$(PY) -m ffdem.validation.nonlinear --n 25 --out validation/report/nonlinear
	$(PY) -m ffdem.validation.hardcases --out validation/report/hardcases
	$(PY) -m ffdem.validation.arches --json validation/report/hardcases/arches.json > validation/report/hardcases/arches.txt && cat validation/report/hardcases/arches.txt
	$(PY) -m ffdem.validation.water --out validation/report/water
	$(PY) -m ffdem.validation.safety --out validation/report/safety
	$(PY) -m ffdem.validation.tunnel --out validation/report/tunnel

bench: setup
	$(PY) -m ffdem.benchmarks.bench_direct

# Solver suite (docs/performance.md); resumable, add ARGS=--large for 4e5 and 1e6 blocks.
bench-solvers: setup
	$(PY) -m ffdem.benchmarks.bench_solvers $(ARGS)

# An experiment, not part of the package (experiments/README.md).
tune-amg: setup
	$(PY) -m experiments.tune_amg

bench-petsc: petsc
	$(PY) -m ffdem.benchmarks.bench_petsc

clean:
	rm -rf .venv build *.egg-info .pytest_cache .mypy_cache .ruff_cache
