<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>eye_dynamixel_driver</name>
  <version>0.1.0</version>
  <description>XM430-W210-R position and current control over Dynamixel Protocol 2.0 via dynamixel-sdk, with a byte-level fake bus.</description>
  <maintainer email="eye-robot@users.noreply.github.com">Robotic eye maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>eye_description</exec_depend>
  <exec_depend>eye_plant_sim</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>dynamixel_sdk</exec_depend>


  <test_depend>python3-pytest</test_depend>
  <test_depend>builtin_interfaces</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
