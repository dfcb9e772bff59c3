# The two quickstart commands:  make demo   and   make test
.PHONY: setup demo test bench clean

setup:
	@bash scripts/setup.sh

demo: setup
	.venv/bin/facelift run examples/demo/case.json -o out/demo

test: setup
	@bash scripts/run_tests.sh

bench: setup
	.venv/bin/python benchmarks/run_all.py

clean:
	rm -rf out .pytest_cache
