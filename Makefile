# flma_ros: two commands.
#   make demo   create .venv (if missing), install, run the main job
#   make test   create .venv (if missing), install, run every test
#   make check  the fast part of the tests: the core and in-process ones (no DDS, no
#               network namespaces, no colcon build or reproduction re-run, no linters)
#   make lint   the linters (flake8, pep257) alone
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.flma_ros-installed

.PHONY: demo test check lint bench soak reproduce clean

$(STAMP): requirements.txt requirements-test.txt constraints.txt setup.py setup.cfg \
		flma_ros/executables.py
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check \
		-r requirements.txt -r requirements-test.txt -c constraints.txt
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps -e .
	touch $(STAMP)

# The main job: the paper's Fig. 2 scenario, plant + controller + monitor in lockstep over
# DDS (one process), 10 s of simulation time, recorded to runs/<UTC time>/bag.
# Then the analysis of that bag: the metrics table, and figures under the run's folder.
RUN := runs/$(shell date -u +%Y%m%dT%H%M%SZ)
demo: $(STAMP)
	ROS_AUTOMATIC_DISCOVERY_RANGE=$${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST} \
		$(BIN)/python -m flma_ros bringup --ros-args \
		--params-file config/flma.yaml --params-file config/demo.yaml -p bag_path:=$(RUN)/bag
	$(BIN)/python -m flma_ros analyze $(RUN)/bag --plots $(RUN)/plots --csv $(RUN)/csv
	@echo "figures: $(RUN)/plots"

# make test runs the tests in one process; TEST_WORKERS=2 spreads them over two (pytest-xdist;
# the tests that share one module's run stay on one worker: conftest.py, SHARED_RUN_MODULES),
# in half the time, not yet as reliably. See docs/development.md, Tests.
TEST_WORKERS ?= 0
test: $(STAMP)
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadgroup

check: $(STAMP)
	$(BIN)/python -m pytest -m 'not dds and not slow'

lint: $(STAMP)
	$(BIN)/python -m pytest -m linter

bench: $(STAMP)
	$(BIN)/python bench/bench_model.py
	$(BIN)/python bench/bench_arms.py
	$(BIN)/python bench/bench_simulation.py
	$(BIN)/python bench/bench_nodes.py
	$(BIN)/python bench/bench_control_node.py
	$(BIN)/python bench/bench_analysis.py
	$(BIN)/python bench/bench_design.py

soak: $(STAMP)
	$(BIN)/python bench/soak.py --minutes 10

reproduce: $(STAMP)
	$(BIN)/python -m flma_ros reproduce --out docs/results --readme README.md

clean:
	rm -rf $(VENV) build install log .pytest_cache
