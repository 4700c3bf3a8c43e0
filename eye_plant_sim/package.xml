<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>eye_plant_sim</name>
  <version>0.1.0</version>
  <description>Six-cable pull-only eye dynamics on SO(3), inverse statics, linearization, Nori's two-tendon model and the synthetic eye camera.</description>
  <maintainer email="eye-robot@users.noreply.github.com">Robotic eye maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>eye_description</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-clarabel-pip</exec_depend>
  <exec_depend>python3-daqp-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>builtin_interfaces</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
