# The two commands: `make demo` and `make test`. Everything the project needs is installed here.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
PACKAGES := eye_description eye_plant_sim eye_controller eye_vision eye_dynamixel_driver eye_calibration ros_ws/src/eye_bringup
STAMP := $(VENV)/.installed

.PHONY: venv bytecode demo test colcon clean

venv: $(STAMP)

# The venv is rebuilt when the pins or any package's setup.py change. pip installs uv (pinned here,
# a tool like pip itself), and uv installs the pins: the same versions as pip resolves, several
# times faster, compiled to bytecode once here (--compile-bytecode). Every node, CLI and test worker
# is a Python process of its own that imports numpy, scipy and rclpy; where PYTHONDONTWRITEBYTECODE is
# set (as in many CI containers), Python never caches what an import compiles, and each of those
# processes would compile the same modules from source again.
UV := uv==0.13.8
$(STAMP): requirements.txt $(foreach p,$(PACKAGES),$(p)/setup.py)
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-compile $(UV)
	$(BIN)/uv pip install --quiet --python $(BIN)/python --compile-bytecode -r requirements.txt
	$(BIN)/uv pip install --quiet --python $(BIN)/python --no-deps --no-build-isolation $(foreach p,$(PACKAGES),-e $(p))
	touch $(STAMP)

# The project's own modules (installed editable, so they change between runs), compiled as the pins are:
# only what changed since the last run (compileall skips up-to-date bytecode). The tests are left to pytest,
# which compiles them with its assertion rewriting.
bytecode: venv
	$(BIN)/python -m compileall -q -j 0 -x '/test/' $(PACKAGES)

demo: bytecode
	$(BIN)/eye-demo


test: bytecode
	$(BIN)/python -m pytest

# Build the colcon workspace as a real ROS 2 install would (ament_python, symlink install).
colcon: venv
	cd ros_ws && . ../$(BIN)/activate && colcon build --symlink-install

clean:
	rm -rf $(VENV) ros_ws/build ros_ws/install ros_ws/log
