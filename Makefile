# Two commands do all the set-up on a fresh Debian 12 machine (README.md "Quick start"):
#   make demo   create .venv, install the package, describe the scripted sample log and audit
#               every shipped sample log (`actfovea info`, `actfovea audit -o build/demo-audit`)
#   make test   install the dev dependencies into the same venv, lint, type-check, run the tests
# Installs are stamped, so a second run only re-installs when pyproject.toml changed.

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
SAMPLE := sample_logs/scripted_reach.mcap
SAMPLE_LOGS := $(SAMPLE) sample_logs/sim_clean.mcap sample_logs/sim_pause.mcap \
	sample_logs/sim_overlay.mcap sample_logs/sim_delay_honest sample_logs/sim_delay_restamped.mcap \
	sample_logs/sim_drift.mcap sample_logs/sim_freeze.bag
# Debian packages the package and its tests need at run time: a venv-capable Python, and the
# OpenGL libraries MuJoCo renders offscreen with (EGL via Mesa llvmpipe, OSMesa as the fallback).
DEBIAN_PACKAGES := libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libosmesa6 libglib2.0-0
# Debian packages only the tests need: headless Chromium opens the HTML reports.
TEST_DEBIAN_PACKAGES := chromium
PYTEST_ARGS ?=

.PHONY: demo test test-all lint system-deps test-system-deps sample-logs clean

system-deps:
	@PYTHON="$(PYTHON)" sh .ci/ensure-debian-packages $(DEBIAN_PACKAGES)

$(VENV)/.core-installed: pyproject.toml .ci/constraints.txt | system-deps
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c .ci/constraints.txt -e .
	@touch $@

# Checked on every `make test` (a dpkg query when nothing is missing), not only on a new venv.
test-system-deps:
	@PYTHON="$(PYTHON)" sh .ci/ensure-debian-packages $(DEBIAN_PACKAGES) $(TEST_DEBIAN_PACKAGES)

$(VENV)/.dev-installed: $(VENV)/.core-installed | test-system-deps
	$(BIN)/python -m pip install --quiet -c .ci/constraints.txt -e '.[dev]'
	@touch $@

demo: $(VENV)/.core-installed
	$(BIN)/actfovea info $(SAMPLE)
	$(BIN)/actfovea audit $(SAMPLE_LOGS) -o build/demo-audit

lint: $(VENV)/.dev-installed
	$(BIN)/ruff check actfovea_replay tests bench
	$(BIN)/ruff format --check actfovea_replay tests bench
	$(BIN)/mypy

test: $(VENV)/.dev-installed test-system-deps lint
	$(BIN)/python -m pytest $(PYTEST_ARGS)

# Also installs [torch] (pytorch-kinematics; its PyPI torch wheels are large) for the parity test.
test-all: $(VENV)/.dev-installed
	$(BIN)/python -m pip install --quiet -c .ci/constraints.txt -e '.[dev,torch]'
	$(BIN)/python -m pytest -m "torch or not torch" $(PYTEST_ARGS)

# Regenerate the shipped sample logs: byte for byte on the same machine and renderer; on another
# one the same content within the tolerances of docs/regression-testing.md.
sample-logs: $(VENV)/.core-installed
	$(BIN)/python -m actfovea_replay.samples.scripted --out $(SAMPLE)
	$(BIN)/python -m actfovea_replay.samples.sim_logs --out sample_logs

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
