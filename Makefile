# The two set-up commands of the README. Both create (or reuse) the environment at .venv first.
.PHONY: demo test lint

# The demo world holds two deliberately broken recordings, so the build ends "partly done" (exit
# code 4, docs/cli.md) with the dataset built from the rest; any other non-zero code fails.
demo:
	scripts/bootstrap.sh
	.venv/bin/lcvn-bench build-dataset --demo --out work/demo || [ $$? -eq 4 ]

test:
	scripts/bootstrap.sh --label-studio >/dev/null
	.venv/bin/python -m pytest

lint:
	.venv/bin/ruff check lcvn_bench tests benchmarks
	.venv/bin/ruff format --check lcvn_bench tests benchmarks
	.venv/bin/mypy
