# The README's two set-up commands: `make demo` and `make test`.
PYTHON ?= $(shell command -v python3.11 2>/dev/null || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: demo test lint types unit bench clean browser

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/pingnav demo --out out/demo

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks scripts
	$(BIN)/ruff format --check src tests benchmarks scripts
	$(BIN)/lint-imports --no-cache --no-logo

types: $(STAMP)
	$(BIN)/mypy src/pingnav

# Debian's headless Chromium and its driver, for the browser tests (tests/browser.py).
browser:
	@if [ ! -x /usr/bin/chromium ] || [ ! -x /usr/bin/chromedriver ]; then \
		$(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get update -qq && \
		$(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium chromium-driver; \
	fi

unit: $(STAMP) browser
	$(BIN)/python -m pytest -n 2 -q -m "not serial"
	$(BIN)/python -m pytest -q -m serial

test: lint types unit

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_features.py --out benchmarks/out
	$(BIN)/python benchmarks/bench_routing.py --out benchmarks/out
	$(BIN)/python benchmarks/bench_walker.py --out benchmarks/out
	$(BIN)/python benchmarks/bench_localizer.py --out benchmarks/out
	$(BIN)/python benchmarks/bench_guided_walk.py --out benchmarks/out
	$(BIN)/python benchmarks/bench_cohort.py --out benchmarks/out
	$(BIN)/python benchmarks/bench_dynamics.py --out benchmarks/out
	$(BIN)/python benchmarks/bench_personalization.py --out benchmarks/out
	$(BIN)/python benchmarks/bench_mpc.py --out benchmarks/out
	$(BIN)/python benchmarks/bench_decision.py --out benchmarks/out
	$(BIN)/python benchmarks/bench_navigation.py --out benchmarks/out

clean:
	rm -rf $(VENV) out benchmarks/out .pytest_cache .mypy_cache .ruff_cache
