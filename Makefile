# The two set-up commands of the README. Both create (or reuse) the environment at .venv first.
.PHONY: demo test lint

demo:
	scripts/bootstrap.sh
	.venv/bin/lcvn-bench build-dataset --demo --out work/demo

test:
	scripts/bootstrap.sh --label-studio >/dev/null
	.venv/bin/python -m pytest

lint:
	.venv/bin/ruff check lcvn_bench tests benchmarks
	.venv/bin/ruff format --check lcvn_bench tests benchmarks
	.venv/bin/mypy
