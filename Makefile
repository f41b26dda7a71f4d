# `make test` and `make validate` each set the machine up first (idempotent).
PY := .venv/bin/python

.PHONY: setup test lint typecheck validate bench clean

setup:
	bash scripts/setup_env.sh

lint: setup
	.venv/bin/ruff check ffdem tests validation benchmarks
	.venv/bin/ruff format --check ffdem tests validation benchmarks

typecheck: setup
	.venv/bin/mypy ffdem

test: setup lint typecheck
	$(PY) -m pytest -q

validate: setup
	$(PY) -m ffdem validate boussinesq --budget 160 --out validation/report

bench: setup
	$(PY) -m benchmarks.bench_direct

clean:
	rm -rf .venv build *.egg-info .pytest_cache .mypy_cache .ruff_cache
