# Everything a fresh clone needs: `make demo` runs the main job, `make test` runs every check.
# Both create the virtual environment in .venv, install the pinned packages and build the
# Rust core into it with maturin.

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
OUT ?= out/demo

.PHONY: demo test lint rust-test py-test build build-testing browser bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(VENV)/.deps: requirements/lock.txt | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements/lock.txt
	touch $@

# maturin rebuilds only what changed; running it every time keeps the extension in step with
# the Rust sources.
build: $(VENV)/.deps
	VIRTUAL_ENV=$(abspath $(VENV)) $(BIN)/maturin develop --release --quiet

# The tests also check the core's primitives directly (the cargo feature `testing`).
build-testing: $(VENV)/.deps
	VIRTUAL_ENV=$(abspath $(VENV)) $(BIN)/maturin develop --release --quiet \
		--features pyo3/extension-module,testing

demo: build
	$(BIN)/attrecon demo --out $(OUT)

lint: $(VENV)/.deps
	$(BIN)/ruff check python tests benchmarks examples
	$(BIN)/ruff format --check python tests benchmarks examples
	PYTHONPATH=python $(BIN)/lint-imports --no-cache pyproject.toml
	cargo fmt --all --check
	cargo clippy --workspace --all-targets --all-features --quiet -- -D warnings

rust-test:
	cargo test --package attrecon-core --quiet

# The report test opens the HTML page in headless Chromium (Debian's package).
browser:
	@command -v chromium >/dev/null 2>&1 || { \
		if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
			apt-get update -q >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium >/dev/null; \
		else echo "install chromium (Debian package) for the report test"; fi; }

py-test: build-testing browser
	$(BIN)/python -m pytest -q

test: lint rust-test py-test

bench: build
	$(BIN)/python benchmarks/run.py

clean:
	rm -rf $(VENV) target out
