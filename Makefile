# Two commands: `make demo` and `make test`. Both build the environment from nothing when needed:
# a virtual environment in .venv, the pinned packages of requirements.lock (installed with uv),
# this project in editable mode, and the interface packages (wipe_msgs; tf2_msgs, which has no wheel)
# built with ament_cmake into .venv.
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
                wipe_msgs/CMakeLists.txt wipe_msgs/package.xml interfaces/cmake/wheel_python_targets.cmake
TF2_MSGS_STAMP := $(VENV)/.stamp-tf2_msgs
TF2_MSGS_SOURCES := $(wildcard interfaces/tf2_msgs/msg/*.msg) interfaces/tf2_msgs/CMakeLists.txt \
                    interfaces/tf2_msgs/package.xml interfaces/cmake/wheel_python_targets.cmake
ROS_ENV := AMENT_PREFIX_PATH=$(CURDIR)/$(VENV) CMAKE_PREFIX_PATH=$(CURDIR)/$(VENV) PATH=$(CURDIR)/$(VENV)/bin:$$PATH

.PHONY: setup demo test lint lock clean

setup: $(MSGS_STAMP) $(TF2_MSGS_STAMP) $(PROJECT_STAMP)

$(PY):
	@echo "==> creating the virtual environment in $(VENV)"
	$(PYTHON) -m venv $(VENV)

$(DEPS_STAMP): requirements.lock | $(PY)
	@echo "==> installing the pinned packages of requirements.lock (first time: ~4 GB, torch included)"
	$(PY) -m pip install --quiet --disable-pip-version-check uv==$(UV_VERSION)
	@# `pip install -r`, not `pip sync`: the ROS wheels ship colcon egg-info folders that uv would
	@# take for unlisted distributions and uninstall, deleting modules such as rosidl_adapter.
	$(UV) pip install --python $(PY) -r requirements.lock
	@rm -f $(PROJECT_STAMP) $(MSGS_STAMP) $(TF2_MSGS_STAMP)
	touch $@

$(PROJECT_STAMP): $(DEPS_STAMP) pyproject.toml bringup/patch_activate.sh
	@echo "==> installing this project in editable mode (packages and the ros2 command)"
	$(UV) pip install --quiet --python $(PY) --no-deps -e .
	bash bringup/patch_activate.sh $(VENV)
	touch $@

# $(call build_interfaces,<package>,<source folder>): configure, build and install an ament_cmake
# interface package into $(VENV), the ament prefix of this environment.
define build_interfaces
	@echo "==> building $(1) with ament_cmake into $(VENV)"
	$(ROS_ENV) cmake -S $(2) -B build/$(1) -G Ninja -DCMAKE_INSTALL_PREFIX=$(CURDIR)/$(VENV) \
	    -DPython3_EXECUTABLE=$(CURDIR)/$(PY) -DBUILD_TESTING=OFF --log-level=WARNING
	$(ROS_ENV) cmake --build build/$(1)
	$(ROS_ENV) cmake --install build/$(1) > build/$(1)/install.log
	touch $@
endef

$(MSGS_STAMP): $(DEPS_STAMP) $(MSGS_SOURCES)
	$(call build_interfaces,wipe_msgs,wipe_msgs)

# tf2_msgs (TFMessage of /tf and /tf_static) has no wheel: built from its upstream definition.
$(TF2_MSGS_STAMP): $(DEPS_STAMP) $(TF2_MSGS_SOURCES)
	$(call build_interfaces,tf2_msgs,interfaces/tf2_msgs)

# The demo records every topic to out/<task>/run.mcap (`python -m bringup.replay FILE` reads one)
# and serves a Foxglove live view on ws://localhost:8765 (bringup/foxglove_layout.json).
demo: setup
	$(PY) -m bringup.demo --record --view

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
