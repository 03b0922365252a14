# sc_ros — one-command setup, test, demo and benchmarks.
# `make setup` is idempotent: stamps make a second run a no-op.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
STAMPS := $(VENV)/.stamps
# Tests and benchmarks keep DDS traffic on this machine.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST

.PHONY: setup test demo bench lint clean

setup: $(STAMPS)/editable

$(STAMPS)/venv:
	@command -v $(PYTHON) >/dev/null || { echo "error: $(PYTHON) not found (sc_ros needs Python 3.11)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	@mkdir -p $(STAMPS) && touch $@

$(STAMPS)/requirements: requirements.txt requirements-nodeps.txt $(STAMPS)/venv
	$(PIP) install -q --disable-pip-version-check -r requirements.txt
	$(PIP) install -q --disable-pip-version-check --no-deps -r requirements-nodeps.txt
	@touch $@

$(STAMPS)/vision_msgs: $(STAMPS)/requirements interfaces/build_vision_msgs.sh interfaces/requirements-build.txt $(wildcard interfaces/vision_msgs/msg/*.msg) interfaces/vision_msgs/CMakeLists.txt
	interfaces/build_vision_msgs.sh $(VENV)
	@touch $@

$(STAMPS)/editable: $(STAMPS)/vision_msgs setup.py setup.cfg
	$(PIP) install -q --disable-pip-version-check --no-deps --no-build-isolation -e .
	@touch $@

test: setup
	$(PY) -m pytest -q -n 2 test

lint: setup
	$(VENV)/bin/ruff check .

demo: setup
	$(PY) -m sc_ros.bag.demo

bench: setup
	$(PY) -m bench.run

clean:
	rm -rf $(VENV) build *.egg-info bench/results
