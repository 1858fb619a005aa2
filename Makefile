# agv_graph_control: developer and CI entry points. Every target but `clean`
# depends on the pinned virtual environment .venv (built once; rebuilt only
# when requirements.txt or the packaging files change).

# The ROS 2 Jazzy wheels are built for CPython 3.11 (requirements.txt): python3.11 when it is on
# the PATH, else python3, which the venv target checks.
PYTHON ?= $(shell command -v python3.11 2>/dev/null || echo python3)
VENV := .venv
VPY := $(VENV)/bin/python
STAMP := $(VENV)/.agv-installed
DEMO_DURATION ?= 40
PYTEST_ARGS ?= -q --timeout=300
# Test processes (pytest-xdist): one per core of the 2-core CI machine. Every ROS test has its own
# ROS_DOMAIN_ID per worker session, so workers never see each other's nodes. PYTEST_WORKERS=0: one process.
PYTEST_WORKERS ?= 2
# worksteal: an idle worker takes half of the other's queue (test/conftest.py puts the long tests first).
PYTEST_DIST ?= worksteal
TESTS ?= test/ examples/
# What make test (CI) runs: every test but the further cases of the sweeps (marker extended,
# make test-extended; docs/testing.md).
TEST_MARKERS ?= not extended
# The quick tier: no ROS processes, no long CPU-bound test (markers: setup.cfg, docs/testing.md).
FAST_MARKERS ?= not ros and not slow and not extended
# The stress tier: the ROS tests with this many busy loops beside them.
STRESS_BUSY_LOOPS ?= 2

.PHONY: venv broker demo test test-fast test-extended test-stress bench faults figures clean

venv: $(STAMP)

$(STAMP): requirements.txt setup.py setup.cfg package.xml resource/agv_graph_control $(wildcard resource/lib/*) $(wildcard launch/*.py)
	@test -x $(VPY) || $(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 11) else \
		"make venv: $(PYTHON) is Python %d.%d; the ROS 2 Jazzy wheels (requirements.txt) need CPython 3.11: " \
		"install it and run make PYTHON=python3.11 (or put python3.11 on the PATH)" % sys.version_info[:2])'
	test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	$(VPY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation --use-pep517 -e .
	@# An editable install skips data_files: lay out what ros2 run / ros2 launch
	@# look for by hand (links, so that edits stay live).
	mkdir -p $(VENV)/share/ament_index/resource_index/packages $(VENV)/lib/agv_graph_control $(VENV)/share/agv_graph_control
	cp resource/agv_graph_control $(VENV)/share/ament_index/resource_index/packages/agv_graph_control
	for f in resource/lib/*; do ln -sfn "$(CURDIR)/$$f" $(VENV)/lib/agv_graph_control/; done
	for f in package.xml config; do ln -sfn "$(CURDIR)/$$f" $(VENV)/share/agv_graph_control/; done
	@# ros2 launch finds launch files with os.walk, which does not enter a linked folder:
	@# share/<pkg>/launch is a real folder of links to the files.
	rm -f $(VENV)/share/agv_graph_control/launch; mkdir -p $(VENV)/share/agv_graph_control/launch
	for f in launch/*.py; do ln -sfn "$(CURDIR)/$$f" $(VENV)/share/agv_graph_control/launch/; done
	$(VPY) -c "import rclpy, numpy, scipy, yaml, agv_graph_control"
	touch $@

demo: venv
	$(VENV)/bin/agv run --duration $(DEMO_DURATION)

# pytest exits 5 when it collects no test; anything else non-zero is a failure.
# One file: make test TESTS=test/test_packaging.py
# The MQTT broker of the VDA 5050 tests (docs/vda5050.md), from Debian when it is missing and
# this is root; otherwise those tests skip, naming the install command.
broker:
	@command -v mosquitto >/dev/null || test -x /usr/sbin/mosquitto || { \
	    if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	        { apt-get update -q && apt-get install -y -q mosquitto; } || \
	        echo "warning: could not install mosquitto: the VDA 5050 broker tests will skip"; \
	    else echo "note: no mosquitto (apt-get install -y mosquitto as root): the VDA 5050 broker tests will skip"; fi; }

test: venv broker
	$(VPY) -m pytest $(PYTEST_ARGS) -m "$(TEST_MARKERS)" -n $(PYTEST_WORKERS) $$(test "$(PYTEST_WORKERS)" = 0 || echo --dist $(PYTEST_DIST)) $(TESTS); rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 0; fi; exit $$rc

# The edit loop: the pure core only (docs/testing.md has the measured time).
test-fast: venv
	$(VPY) -m pytest $(PYTEST_ARGS) -m "$(FAST_MARKERS)" -n $(PYTEST_WORKERS) $(TESTS)

# The further cases of the sweeps (words, goals, late regions) that make test leaves out.
test-extended: venv
	$(VPY) -m pytest $(PYTEST_ARGS) -m extended -n $(PYTEST_WORKERS) $(TESTS)

# The ROS tests on a loaded machine: STRESS_BUSY_LOOPS busy processes beside them (the
# pytest plugin's --agv-busy-loops starts them and ends them by PID).
test-stress: venv
	$(VPY) -m pytest $(PYTEST_ARGS) -m ros --agv-busy-loops $(STRESS_BUSY_LOOPS) $(TESTS)

bench: venv
	@set -e; for script in benchmarks/bench_*.py; do \
	    echo "== $$script"; $(VPY) $$script; done

# The fault campaign (docs/reliability.md): one mode and one run of its cells per piece, each under
# the shared lock when there is one (at most ~6 min a piece), added to benchmarks/faults.json.
# FAULT_RUNS=2 runs every cell twice; FAULT_FRESH=1 first drops the stored runs of those modes.
FAULT_MODES ?= circulating pattern blocking_zones navigate single
FAULT_RUNS ?= 1
FAULT_FRESH ?=
LOCK := $(shell test -e /tmp/agv-heavy.lock && echo "flock /tmp/agv-heavy.lock")
faults: venv
	@set -e; for run in $$(seq 1 $(FAULT_RUNS)); do for mode in $(FAULT_MODES); do \
	    fresh=""; if [ -n "$(FAULT_FRESH)" ] && [ $$run -eq 1 ]; then fresh="--fresh"; fi; \
	    echo "== faults: $$mode (run $$run of $(FAULT_RUNS))"; $(LOCK) timeout 480 $(VENV)/bin/agv bench faults \
	        --modes $$mode $$fresh --results benchmarks/faults.json --doc docs/reliability.md; done; done

figures: venv
	$(VPY) -m agv_graph_control.plot.figures docs/figures

clean:
	rm -rf $(VENV) build *.egg-info
