<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>eye_vision</name>
  <version>0.1.0</version>
  <description>Torsion and orientation of the eye from the eye camera's images (Hough line slope, fiducial markers).</description>
  <maintainer email="eye-robot@users.noreply.github.com">Robotic eye maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>eye_description</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <!-- eye-torsion bench and the closed-loop tests render frames with the synthetic eye camera. -->
  <exec_depend>eye_plant_sim</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- The real photograph of the photograph test: matplotlib's sample grace_hopper.jpg. -->
  <test_depend>python3-matplotlib</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
