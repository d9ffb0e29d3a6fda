# delay_comp_ros: two commands on a fresh clone with Python 3.11 and make:
#   make demo   the paper scenario through the ROS stack (lockstep), then its summary
#   make demo-track   a figure-eight through the ROS stack with the shipped FNO, bag and report
#   make test   ruff (check, format) + mypy (strict, the whole package) + pytest with the ROS environment set
#   make test-fast / test-loaded / test-cpu   the edit loop; the timing tests beside load; the neural
#               tests on each CPU kernel set and thread count (docs/development.md)
# Everything runs from .venv, created or updated from requirements/*.txt (idempotent: a stamp file
# depends on the requirements files, so an unchanged venv costs nothing).

PYTHON      ?= python3.11
VENV        ?= .venv
VPY         := $(VENV)/bin/python
PIP_LOG     := $(VENV)/pip-install.log
REQS        := requirements/base.txt requirements/ros.txt requirements/dev.txt
STAMP_REQS  := $(VENV)/.stamp-requirements
STAMP_PKG   := $(VENV)/.stamp-package
PKG         := delay_comp_ros
EXES        := simulator_node predictor_node logger_node bag_player_node command_buffer_node \
               fleet_predictor_node fleet_simulator_node
# two pytest-xdist workers (CI has 2 cores), a test file per worker at a time (module- and
# class-scoped ROS stacks stay shared), files in collection order (the conftest puts the longest
# first); the 15 slowest tests listed at the end
PYTEST_ARGS ?= -n 2 --dist loadfile --no-loadscope-reorder --durations=15
DEMO_ARGS   ?=

# The environment every rclpy process needs (see README, "Installing"). ROS_DOMAIN_ID and
# ROS_LOG_DIR are chosen per run inside the recipes (shell $$ = the recipe's shell pid).
ROS_ENV := AMENT_PREFIX_PATH=$(CURDIR)/$(VENV) ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \
           RCUTILS_COLORIZED_OUTPUT=0 PYTHONUNBUFFERED=1
define with_ros_env
logdir=$$(mktemp -d -t delay_comp_ros_log.XXXXXX); \
domain=$${ROS_DOMAIN_ID:-$$(( $$$$ % 100 + 1 ))}; \
echo "ROS_DOMAIN_ID=$$domain ROS_LOG_DIR=$$logdir"; \
env $(ROS_ENV) ROS_DOMAIN_ID=$$domain ROS_LOG_DIR=$$logdir $(1); rc=$$?; \
rm -rf "$$logdir"; exit $$rc
endef

.PHONY: venv test test-fast test-loaded test-cpu test-neural lint demo demo-track demo-physics bench clean distclean

venv: $(STAMP_PKG)

$(STAMP_REQS): $(REQS)
	@test -x $(VPY) || { echo "venv: creating $(VENV) with $(PYTHON)"; $(PYTHON) -m venv $(VENV); }
	@echo "venv: installing $(REQS) (log: $(PIP_LOG))"
	@$(VPY) -m pip install $(addprefix -r ,$(REQS)) >$(PIP_LOG) 2>&1 \
	  || { tail -n 25 $(PIP_LOG); echo "venv: pip failed, full log in $(PIP_LOG)"; exit 1; }
	@touch $@

# The package goes into the venv twice over: an editable install (imports and console scripts in
# $(VENV)/bin, live with the source tree), plus the layout `ros2 run` and ament_index_python look
# for under the prefix $(VENV): lib/$(PKG)/<exe> (links to the console scripts), the ament index
# marker, and share/$(PKG)/{package.xml,config,launch} (links into the source tree).
$(STAMP_PKG): $(STAMP_REQS) setup.py setup.cfg package.xml
	@echo "venv: installing $(PKG) (editable) into $(VENV)"
	@$(VPY) -m pip install --no-deps --no-build-isolation -e . >>$(PIP_LOG) 2>&1 \
	  || { tail -n 25 $(PIP_LOG); echo "venv: pip failed, full log in $(PIP_LOG)"; exit 1; }
	@mkdir -p $(VENV)/lib/$(PKG) $(VENV)/share/ament_index/resource_index/packages $(VENV)/share/$(PKG)
	@for exe in $(EXES); do ln -sfn ../../bin/$$exe $(VENV)/lib/$(PKG)/$$exe; done
	@cp resource/$(PKG) $(VENV)/share/ament_index/resource_index/packages/$(PKG)
	@for item in package.xml config launch; do \
	  rm -rf $(VENV)/share/$(PKG)/$$item; ln -sfn $(CURDIR)/$$item $(VENV)/share/$(PKG)/$$item; done
	@touch $@

# ruff (with flake8-self: no private access from outside a class), mypy strict, and a copy
# detector: no block of 6 or more lines repeated inside the package (pylint's duplicate-code)
lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy $(PKG)
	$(VENV)/bin/pylint --disable=all --enable=duplicate-code --min-similarity-lines=6 \
	  --score=n $(PKG)

# The kernels most tests use are compiled beside the lint (scripts/warm_kernels.py, on the core
# the lint leaves idle), so that the pytest workers and the processes they start load them from
# the kernel cache instead of each compiling them; a failed warm-up only costs that time.
test: venv
	@$(VPY) scripts/warm_kernels.py >$(VENV)/warm-kernels.log 2>&1 & warm=$$!; \
	$(MAKE) --no-print-directory lint; rc=$$?; \
	wait $$warm && tail -n 1 $(VENV)/warm-kernels.log \
	  || { tail -n 5 $(VENV)/warm-kernels.log; echo "test: kernel warm-up failed (carrying on)"; }; \
	exit $$rc
	@$(call with_ros_env,$(VPY) -m pytest $(PYTEST_ARGS))

# The edit loop: every test not marked slow (core, conventions, parameters, the fast node
# tests), no lint; under a minute on 2 cores.
test-fast: venv
	@$(call with_ros_env,$(VPY) -m pytest -n 2 -m "not slow" --durations=5 $(FAST_ARGS))

# The tests marked timing (real processes on the wall clock) beside two busy processes, one per
# core: what the suite meets on a loaded machine. LOADED_RUNS=3 runs them three times in a row.
LOADED_RUNS ?= 1
test-loaded: venv
	@$(call with_ros_env,bash scripts/beside_load.sh $(LOADED_RUNS) $(VPY) -m pytest -n 2 \
	  --dist loadfile -m timing $(LOADED_ARGS))

# The neural tests (marked neural) once for each CPU kernel set torch can pick here
# (ATEN_CPU_CAPABILITY default, avx2 and the machine's own) and for 1 and 2 torch threads: two
# float32 paths that differ on another CPU fail here too.
test-cpu: venv
	@for cap in default avx2 native; do for threads in 1 2; do \
	  echo "test-cpu: ATEN_CPU_CAPABILITY=$$cap OMP_NUM_THREADS=$$threads"; \
	  if [ $$cap = native ]; then unset ATEN_CPU_CAPABILITY; else export ATEN_CPU_CAPABILITY=$$cap; fi; \
	  OMP_NUM_THREADS=$$threads $(MAKE) --no-print-directory test-neural || exit 1; \
	done; done

test-neural: venv
	@$(call with_ros_env,$(VPY) -m pytest -n 2 --dist loadfile -m neural -q $(NEURAL_ARGS))

# The paper scenario through the ROS stack: logger, predictor and simulator as three processes,
# lockstep, from (1, 1, 1), 10 s at dt = 1 ms, exact predictor, no noise; bag under runs/bags.
demo: venv
	@$(call with_ros_env,$(VENV)/bin/delay-comp run --config config/paper_scenario.yaml \
	  --mode lockstep --T 10 --bag-dir runs/bags $(DEMO_ARGS))

# A figure-eight (size 1 m, mean speed 0.5 m/s, one lap 12.2 s) through the ROS stack with the
# shipped FNO in the measured state's frame (fno_frame, docs/goals.md), supervised by the exact
# predictor; bag and report with plan view. TRACK_PREDICTOR=fno: the FNO in the odometry frame.
# (Values with commas are variables: $(call) splits its arguments at literal commas.) Each run
# replaces the previous demo's bag runs/bags/$(TRACK_BAG).
TRACK_PREDICTOR ?= fno_frame
TRACK_BAG ?= track_$(TRACK_PREDICTOR)
TRACK_REFERENCE ?= figure8,1,0.5
TRACK_X0 ?= 0,0,0.7853981633974483
demo-track: venv
	@rm -rf runs/bags/$(TRACK_BAG)
	@$(call with_ros_env,$(VENV)/bin/delay-comp run --config config/paper_scenario.yaml \
	  --mode lockstep --T 16 --bag-dir runs/bags --bag-name $(TRACK_BAG) --predictor $(TRACK_PREDICTOR) \
	  --reference $(TRACK_REFERENCE) --x0 $(TRACK_X0) --timeout 1800 \
	  --param predictor_node:supervise:=true --param predictor_node:odom_timeout:=5.0 \
	  $(DEMO_ARGS))
	@$(VENV)/bin/delay-comp report runs/bags/$(TRACK_BAG)

# The same on the physics plant (the Clearpath Husky in PyBullet behind the delay queues,
# docs/physics.md): exact, then fno; one bag each under runs/bags.
demo-physics: venv
	@$(call with_ros_env,$(VENV)/bin/delay-comp run --config config/paper_scenario.yaml \
	  --mode lockstep --T 10 --bag-dir runs/bags --predictor exact --timeout 900 \
	  --param simulator_node:plant:=husky $(DEMO_ARGS))
	@$(call with_ros_env,$(VENV)/bin/delay-comp run --config config/paper_scenario.yaml \
	  --mode lockstep --T 10 --bag-dir runs/bags --predictor fno --timeout 900 \
	  --param simulator_node:plant:=husky $(DEMO_ARGS))

bench: venv
	@$(call with_ros_env,$(VENV)/bin/delay-comp bench predictors)
	@$(call with_ros_env,$(VPY) bench/ros_lockstep.py)

clean:
	rm -rf build install log .pytest_cache .ruff_cache .mypy_cache *.egg-info
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
