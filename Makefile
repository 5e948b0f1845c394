# Two commands: `make demo` and `make test`. Both build the environment from nothing when needed:
# a virtual environment in .venv, the pinned packages of requirements.lock (installed with uv),
# this project in editable mode, and the wipe_msgs interfaces built with ament_cmake into .venv.
# Re-running is incremental: each step is redone only when its inputs changed.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
UV := $(VENV)/bin/uv
UV_VERSION := 0.13.13
DEPS_STAMP := $(VENV)/.stamp-deps
PROJECT_STAMP := $(VENV)/.stamp-project
MSGS_STAMP := $(VENV)/.stamp-wipe_msgs
MSGS_SOURCES := $(wildcard wipe_msgs/msg/*.msg wipe_msgs/srv/*.srv wipe_msgs/action/*.action) \
                wipe_msgs/CMakeLists.txt wipe_msgs/package.xml
ROS_ENV := AMENT_PREFIX_PATH=$(CURDIR)/$(VENV) CMAKE_PREFIX_PATH=$(CURDIR)/$(VENV) PATH=$(CURDIR)/$(VENV)/bin:$$PATH

.PHONY: setup demo test lint lock clean

setup: $(MSGS_STAMP) $(PROJECT_STAMP)

$(PY):
	@echo "==> creating the virtual environment in $(VENV)"
	$(PYTHON) -m venv $(VENV)

$(DEPS_STAMP): requirements.lock | $(PY)
	@echo "==> installing the pinned packages of requirements.lock (first time: ~4 GB, torch included)"
	$(PY) -m pip install --quiet --disable-pip-version-check uv==$(UV_VERSION)
	@# `pip install -r`, not `pip sync`: the ROS wheels ship colcon egg-info folders that uv would
	@# take for unlisted distributions and uninstall, deleting modules such as rosidl_adapter.
	$(UV) pip install --python $(PY) -r requirements.lock
	@rm -f $(PROJECT_STAMP) $(MSGS_STAMP)
	touch $@

$(PROJECT_STAMP): $(DEPS_STAMP) pyproject.toml bringup/patch_activate.sh
	@echo "==> installing this project in editable mode (packages and the ros2 command)"
	$(UV) pip install --quiet --python $(PY) --no-deps -e .
	bash bringup/patch_activate.sh $(VENV)
	touch $@

$(MSGS_STAMP): $(DEPS_STAMP) $(MSGS_SOURCES)
	@echo "==> building wipe_msgs with ament_cmake into $(VENV)"
	$(ROS_ENV) cmake -S wipe_msgs -B build/wipe_msgs -G Ninja -DCMAKE_INSTALL_PREFIX=$(CURDIR)/$(VENV) \
	    -DPython3_EXECUTABLE=$(CURDIR)/$(PY) -DBUILD_TESTING=OFF --log-level=WARNING
	$(ROS_ENV) cmake --build build/wipe_msgs
	$(ROS_ENV) cmake --install build/wipe_msgs > build/wipe_msgs/install.log
	touch $@

# The demo records every topic to out/<task>/run.mcap (`python -m bringup.replay FILE` reads one).
demo: setup
	$(PY) -m bringup.demo --record

test: lint
	$(PY) -m pytest

# ruff's rules and format ([tool.ruff] in pyproject.toml): `$(VENV)/bin/ruff format .` fixes the format.
lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

# Recompile requirements.lock after editing requirements.in.
lock: | $(PY)
	$(PY) -m pip install --quiet --disable-pip-version-check uv==$(UV_VERSION)
	$(UV) pip compile --python-version 3.11 requirements.in -o requirements.lock

clean:
	rm -rf $(VENV) build
