# The two commands of the README: `make demo` and `make test`. Both set up what is missing first.
.PHONY: setup demo test bench

setup:
	@bash scripts/setup.sh

demo: setup
	.venv/bin/kviz demo

test: setup
	@bash scripts/test.sh

# On demand, not part of the tests: every benchmark, bench/results.md (about ten minutes).
bench: setup
	.venv/bin/python bench/run_all.py
