# The two commands: `make demo` and `make test`. Everything the project needs is installed here.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
PACKAGES := eye_description eye_plant_sim eye_controller eye_vision eye_dynamixel_driver eye_calibration ros_ws/src/eye_bringup
STAMP := $(VENV)/.installed

.PHONY: venv demo demo-calibrated test colcon clean

venv: $(STAMP)

# The venv is rebuilt when the pins or any package's setup.py change. pip installs uv (pinned here,
# a tool like pip itself), and uv installs the pins: the same versions as pip resolves, several
# times faster. Like pip with --no-compile, uv leaves modules to be compiled on their first import.
UV := uv==0.13.8
$(STAMP): requirements.txt $(foreach p,$(PACKAGES),$(p)/setup.py)
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-compile $(UV)
	$(BIN)/uv pip install --quiet --python $(BIN)/python -r requirements.txt
	$(BIN)/uv pip install --quiet --python $(BIN)/python --no-deps --no-build-isolation $(foreach p,$(PACKAGES),-e $(p))
	touch $(STAMP)

demo: venv
	$(BIN)/eye-demo

# The demo with its mismatched robot calibrated through DDS before the after-calibration round (longer:
# eye_bringup README, "make demo").
demo-calibrated: venv
	$(BIN)/eye-demo --mismatch-calibrate

test: venv
	$(BIN)/python -m pytest

# Build the colcon workspace as a real ROS 2 install would (ament_python, symlink install).
colcon: venv
	cd ros_ws && . ../$(BIN)/activate && colcon build --symlink-install

clean:
	rm -rf $(VENV) ros_ws/build ros_ws/install ros_ws/log
