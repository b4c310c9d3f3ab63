# The project's only entry points; CI (.ci/run) calls `make test`, the README names `make demo` and `make test`.
SHELL := /bin/bash
UV_VERSION := 0.13.8
# `python3 -m uv` works right after setup pip-installs uv, whatever PATH holds.
UV := $(shell command -v uv 2>/dev/null || echo "python3 -m uv")
RUN := $(UV) run --locked

MCAP_CHECK := tools/mcap_check

.PHONY: setup demo test lint typecheck format unit bench clean

## setup: install uv, every Python dependency from the lock, and the Node MCAP reader (idempotent)
setup: $(MCAP_CHECK)/node_modules/.package-lock.json
	@$(UV) --version >/dev/null 2>&1 || python3 -m pip install --quiet "uv==$(UV_VERSION)"
	$(UV) sync --locked --quiet

# An independent MCAP reader (@mcap/core) for the recording tests; reinstalled when its lock changes.
$(MCAP_CHECK)/node_modules/.package-lock.json: $(MCAP_CHECK)/package-lock.json
	npm ci --prefix $(MCAP_CHECK) --no-audit --no-fund --ignore-scripts --loglevel=error

## demo: the main job (today: the pulley-ratio design tool; later server + simulated orthosis + dashboard)
demo: setup
	$(RUN) cowalk demo

## test: the whole suite: lint, types, architecture contracts, unit and property tests
test: setup lint typecheck unit

lint:
	$(RUN) ruff check .
	$(RUN) ruff format --check .
	$(RUN) lint-imports
	$(RUN) hadolint docker/Dockerfile

typecheck:
	$(RUN) mypy

unit:
	$(RUN) pytest -q

format: setup
	$(RUN) ruff format .
	$(RUN) ruff check --fix .

## bench: speed and memory figures, printed (never asserted in tests)
bench: setup
	$(RUN) python -m benchmarks

clean:
	rm -rf .venv .pytest_cache .mypy_cache .ruff_cache build dist $(MCAP_CHECK)/node_modules
