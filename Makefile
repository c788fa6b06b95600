# femor — the two set-up commands are `make demo` and `make test` (see README.md).
SHELL := /bin/bash
CARGO ?= cargo
# Pin the MPI implementation (see .cargo/config.toml); override to build against Open MPI.
export MPI_PKG_CONFIG ?= mpich
FEMOR := target/release/femor

.PHONY: demo test bench fuzz bootstrap build lint unit clean

bootstrap:
	@bash scripts/bootstrap

build: bootstrap
	$(CARGO) build --release --workspace --bins

# The main job on a built-in model: no input needed.
demo: build
	$(FEMOR) demo

lint: bootstrap
	$(CARGO) fmt --all --check
	$(CARGO) clippy --release --workspace --all-targets -- -D warnings

# Every test: formatting and lints, unit and doc tests, the MPI integration tests
# (mpiexec -n 2, 3, 4, launched by tests/ through the harness), the MPI-free build
# and the benchmark smoke run.
test: lint
	$(CARGO) build --release --workspace --bins
	set -o pipefail; $(CARGO) test --release --workspace 2>&1 | tee target/test.log
	$(CARGO) check --release --workspace --no-default-features
	$(FEMOR) bench --quick --discard
	@bash scripts/test-summary target/test.log

bench: build
	$(FEMOR) bench --full

# 100 000 mutants per parser (suite `fuzz`, recorded in bench/RESULTS.md).
fuzz: build
	$(FEMOR) bench fuzz

clean:
	$(CARGO) clean
