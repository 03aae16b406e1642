# The two commands of the README: `make demo` and `make test`. Both set up what is missing first.
.PHONY: setup demo test

setup:
	@bash scripts/setup.sh

demo: setup
	.venv/bin/kviz demo

test: setup
	@bash scripts/test.sh
