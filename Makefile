# The two set-up commands: `make demo` and `make test`. Both create .venv when missing.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# make demo VEHICLE=sitl | px4-sitl: the real ArduCopter / PX4 SITL from MBPF_SITL_TOOLS
VEHICLE ?= sim

.PHONY: test test-fast lint demo bench clean venv browser

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,bench]'
	touch $(STAMP)

venv: $(STAMP)

# The map page's browser test needs Chromium: Debian's package, installed here when missing and
# apt-get is usable (root); otherwise that one test skips and says why.
browser:
	@command -v chromium >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) >/dev/null 2>&1; } || \
	  echo "chromium not installed: the map page's browser test will skip"

# Three workers (pytest-xdist) on two cores: the real-SITL tests run one after another in one of
# them (their fixed ports and instances; see tests/conftest.py), the rest of the suite in the
# others. Most tests wait on a vehicle's clock rather than compute, so the third worker pays: the
# whole suite took 7.5 min with three and 10 min with two on the same 2-core machine.
# `make test JOBS=0` runs everything in one process.
JOBS ?= 3
XDIST = $(if $(filter 0,$(JOBS)),,-n $(JOBS) --dist loadgroup)

test: $(STAMP) browser
	$(PY) -m pytest -q -p no:cacheprovider $(XDIST)

# The quick loop while editing: every test but the end-to-end ones (marked slow) and those that
# fly the real ArduCopter and PX4 SITLs. `make test` stays the whole suite, and CI runs that.
test-fast: $(STAMP)
	$(PY) -m pytest -q -p no:cacheprovider $(XDIST) -m "not slow and not ardupilot_sitl and not px4_sitl"

# ruff and mypy, configured in pyproject.toml; .ci/run runs this after the tests.
lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m mypy

demo: $(STAMP)
	$(PY) -m mbpf_uav demo --out out --vehicle $(VEHICLE)

bench: $(STAMP)
	$(PY) -m benchmarks

clean:
	rm -rf $(VENV) out .pytest_cache
