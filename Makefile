# blindspots: the two commands a fresh machine needs.
#   make all   builds the tool and runs the study on pipeline.toml
#   make test  runs the whole test suite (Rust, then Python Polars checks)

CARGO  ?= cargo
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python

.PHONY: all build test test-rust test-python bench clean

all: build
	./target/release/blindspots run

build:
	$(CARGO) build --release --locked

test: test-rust test-python

test-rust:
	$(CARGO) test --locked

# The Python checks read the tables the way users do, with Polars, compare
# the forest with scikit-learn's and Dawid-Skene with crowd-kit's, and run
# the Snakefile through Snakemake; the
# virtual environment is created (and the pinned packages installed) once.
# crowd-kit (requirements-nodeps.txt) is installed without its declared
# dependencies: its Dawid-Skene needs only pandas, attrs and nltk (pinned in
# requirements.txt), not transformers or pyarrow.
$(VENV)/.installed: tests/python/requirements.txt tests/python/requirements-nodeps.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r tests/python/requirements.txt
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps -r tests/python/requirements-nodeps.txt
	touch $@

test-python: $(VENV)/.installed
	$(CARGO) build --locked --bin blindspots
	$(CARGO) build --locked --release --example forest
	BLINDSPOTS_FOREST_BIN=target/release/examples/forest $(PY) -m pytest -q tests/python

# Benchmarks are run on purpose, never as part of `make test`.
bench:
	$(CARGO) bench --locked --bench pipeline

clean:
	rm -rf target $(VENV)
	find data -mindepth 1 -maxdepth 1 ! -name README.md -exec rm -rf {} +
