# The README's two commands: `make demo` (the main job) and `make test`. Both set up .venv first.
# The interpreter the venv is made from (override: make PY=python3). Debian's python3.11, where the machine has
# it, is built with PGO and LTO: the controllers' per-step Python runs 14 % faster on it than on the pyenv build
# that `python3` finds here, at identical numbers (README, "Campaigns").
PY ?= $(shell /usr/bin/python3.11 -c "import ensurepip, venv" 2>/dev/null && echo /usr/bin/python3.11 || echo python3)
VENV ?= .venv
BIN := $(VENV)/bin
SOURCES := $(shell find absorber_ros plant_node controller_node launch scenarios resource msgs_doc -type f -not -path '*/__pycache__/*' 2>/dev/null) pyproject.toml setup.py setup.cfg package.xml
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

.PHONY: setup demo test test-all bench lint clean

ROS2_TOOLS ?= ../shared/ros2-tools
# The upstream ROS 2 CLI and launch tools (ros2, launch_ros, launch_testing) as wheels, installed offline when the
# folder is there; without it the tests that need them skip, naming the folder (tests/ros2_tools.py).

$(VENV)/.installed: $(SOURCES)
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q ".[ros,test,fast,campaign,nmpc,live,browser,docs]"
	if [ -f $(ROS2_TOOLS)/install.sh ]; then sh $(ROS2_TOOLS)/install.sh $(BIN)/python; \
	else echo "make setup: no $(ROS2_TOOLS): the ros2/launch tests will skip"; fi
	touch $@

setup: $(VENV)/.installed

demo: setup
	$(BIN)/absorber run --scenario default --out runs/default --overwrite

# The tests in TEST_WORKERS parallel processes (pytest-xdist; 0: in this one); each worker takes its own slice of the
# ROS domains (absorber_ros/ros/graph.py: worker_share). The tests marked `timing` (they assert wall-clock behaviour:
# deadlines, response and acknowledgement times) run after them, alone, on a machine the suite no longer loads.
# Measured on this 2-core machine (benchmarks/results/make.json, `python benchmarks/bench_make.py --with-test`).
TEST_WORKERS ?= 4

# First, beside the linters, numba's cache is filled once for each copy of the code (the checkout's, which the tests
# and `python -m` import; the installed one, which `ros2 launch` and the console scripts run: `-P`): on a fresh clone
# the workers' first tests otherwise compiled the kernels side by side, each process on its own (~30 CPU-s each).
test: setup
	$(BIN)/python -m absorber_ros.campaign.preload & c=$$!; $(BIN)/python -P -m absorber_ros.campaign.preload & i=$$!; \
	$(BIN)/ruff check . && $(BIN)/mypy && NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet --site-dir site; \
	r=$$?; wait $$c && wait $$i && exit $$r
	$(BIN)/python -m pytest -m "not slow and not timing" -n $(TEST_WORKERS)
	$(BIN)/python -m pytest -m "timing and not slow"

test-all: setup
	$(BIN)/python -m pytest

# every benchmark at its defaults into benchmarks/results/local/ (git-ignored); BENCH_ARGS=--quick for a smoke run,
# BENCH_ARGS=--update-results to rewrite the committed results the docs are rendered from
bench: setup
	$(BIN)/python benchmarks/run_all.py $(BENCH_ARGS)

lint: setup
	$(BIN)/ruff check .
	$(BIN)/mypy

clean:
	rm -rf $(VENV) build *.egg-info runs
