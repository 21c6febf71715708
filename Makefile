# Two entry points do all the set-up on a fresh machine:
#   make demo   - fly the default SITL scenario with the ground-station daemon, write a report
#   make test   - install everything (venv, packages, Debian's mosquitto and chromium) and run
#                 the tests
# Installs are pinned: constraints.txt for the project's environment, constraints-mavproxy.txt for
# MAVProxy's own tool environment. `make lock` resolves both afresh; tests/test_lock.py fails when
# pyproject.toml and the locks disagree.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
MAVPROXY_VENV := .tools/mavproxy
MAVPROXY_STAMP := $(MAVPROXY_VENV)/.installed
LOCK := constraints.txt
MAVPROXY_LOCK := constraints-mavproxy.txt
REPORT_DIR ?= reports/demo
SCENARIO ?= examples/single_obstacles.toml
SPEEDUP ?= 2
# The constraint also reaches pip's isolated build of the editable install (setuptools, wheel).
PIP_INSTALL = PIP_CONSTRAINT=$(CURDIR)/$(1) $(2)/bin/python -m pip install --quiet

.PHONY: venv demo test lint lock clean mosquitto mavproxy chromium

$(STAMP): pyproject.toml $(LOCK)
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(call PIP_INSTALL,$(LOCK),$(VENV)) pip setuptools wheel
	$(call PIP_INSTALL,$(LOCK),$(VENV)) -e '.[test,bench]'
	$(BIN)/python -m pip check
	touch $(STAMP)

$(MAVPROXY_STAMP): $(MAVPROXY_LOCK)
	test -x $(MAVPROXY_VENV)/bin/python || $(PY) -m venv $(MAVPROXY_VENV)
	$(call PIP_INSTALL,$(MAVPROXY_LOCK),$(MAVPROXY_VENV)) pip setuptools wheel
	$(call PIP_INSTALL,$(MAVPROXY_LOCK),$(MAVPROXY_VENV)) MAVProxy
	touch $(MAVPROXY_STAMP)

venv: $(STAMP)

mavproxy: $(MAVPROXY_STAMP)

mosquitto:
	@command -v mosquitto >/dev/null 2>&1 || test -x /usr/sbin/mosquitto || \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq mosquitto >/dev/null)

# The browser tests drive Debian's chromium with Playwright (never `playwright install`: its
# browser download cannot be reached here).
chromium:
	@test -x /usr/bin/chromium || \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null)

demo: $(STAMP)
	$(BIN)/gcs fly --scenario $(SCENARIO) --speedup $(SPEEDUP) --report-dir $(REPORT_DIR)

test: $(STAMP) $(MAVPROXY_STAMP) mosquitto chromium
	$(BIN)/python tools/lock.py check
	$(BIN)/python -m ruff check .
	$(BIN)/python -m mypy gcs vision guidance wireformat sitl flighttest
	$(BIN)/python -m pytest -q -p no:cacheprovider --durations=20

lint: $(STAMP)
	$(BIN)/python -m ruff check .
	$(BIN)/python -m mypy gcs vision guidance wireformat sitl flighttest

# Resolve every environment afresh from pyproject.toml (newest releases) and rewrite the locks.
lock:
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet packaging
	$(BIN)/python tools/lock.py write --python $(PY)

clean:
	rm -rf $(VENV) .tools reports
