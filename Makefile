# Quick start: `make demo` runs a stow in the pybullet cell, `make test` runs the suite.
# Both build .venv from nothing (pinned installs) on a fresh machine.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: venv demo test test-slow system-deps bench affordance-table clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip==24.3.1
	$(BIN)/python -m pip install --quiet -e '.[dev,realsense]'
	touch $(STAMP)

# What some tests need from the system: libusb for pyrealsense2 (the RealSense tests on
# rs.software_device). Installed with apt-get where we run as root (as CI does); elsewhere
# those tests skip with a message. The browser tests install Chromium the same way.
system-deps:
	@if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends libusb-1.0-0 >/dev/null) \
	      || echo "make: libusb-1.0-0 not installed; the RealSense tests will skip"; \
	  else echo "make: libusb-1.0-0 missing (apt-get install libusb-1.0-0); the RealSense tests will skip"; fi; \
	fi

demo: $(STAMP)
	$(BIN)/pickfirst run --deployment deployments/sim.toml

test: $(STAMP) system-deps
	$(BIN)/python -m pytest -q

test-slow: $(STAMP) system-deps
	$(BIN)/python -m pytest -q -m slow

bench: $(STAMP)
	$(BIN)/python -m bench.run_all

# The baseline table (docs/datagen.md): a labelled sim test split of novel objects, then
# the geometric suction and grasp baselines against it, Table 2 layout.
AFFORDANCE_DATA ?= runs/affordance-data
affordance-table: $(STAMP)
	$(BIN)/pickfirst sim datagen --out $(AFFORDANCE_DATA) --split test --scenes 30 --seed 0 --workers 2 --overwrite
	$(BIN)/pickfirst eval affordances --data $(AFFORDANCE_DATA) --split test --out runs/affordance-table

clean:
	rm -rf $(VENV) runs .pytest_cache
