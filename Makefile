# Two entry points do all the set-up on a fresh machine:
#   make demo   - fly the default SITL scenario with the ground-station daemon, write a report
#   make test   - install everything (venv, packages, Debian's mosquitto) and run the tests
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
REPORT_DIR ?= reports/demo
SCENARIO ?= examples/single_obstacles.toml
SPEEDUP ?= 2

.PHONY: venv demo test lint clean mosquitto

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,bench]'
	touch $(STAMP)

venv: $(STAMP)

mosquitto:
	@command -v mosquitto >/dev/null 2>&1 || test -x /usr/sbin/mosquitto || \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq mosquitto >/dev/null)

demo: $(STAMP)
	$(BIN)/gcs fly --scenario $(SCENARIO) --speedup $(SPEEDUP) --report-dir $(REPORT_DIR)

test: $(STAMP) mosquitto
	$(BIN)/python -m ruff check .
	$(BIN)/python -m mypy gcs vision guidance wireformat sitl flighttest
	$(BIN)/python -m pytest -q -p no:cacheprovider --durations=20

lint: $(STAMP)
	$(BIN)/python -m ruff check .
	$(BIN)/python -m mypy gcs vision guidance wireformat sitl flighttest

clean:
	rm -rf $(VENV) reports
