<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>eye_calibration</name>
  <version>0.1.0</version>
  <description>Calibration of the robotic eye from recorded data: posture set, sensor models, prior-weighted nonlinear least squares, identifiability.</description>
  <maintainer email="eye-robot@users.noreply.github.com">Robotic eye maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>eye_description</exec_depend>
  <exec_depend>eye_plant_sim</exec_depend>
  <exec_depend>eye_controller</exec_depend>
  <exec_depend>eye_vision</exec_depend>
  <!-- the register units and the current register's 2.69 mA of the XM430 (eye_dynamixel_driver.units) -->
  <exec_depend>eye_dynamixel_driver</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- eye-calibrate fit BAG reads rosbag2 bags with the rosbags library (pip; pinned in requirements.txt). -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
