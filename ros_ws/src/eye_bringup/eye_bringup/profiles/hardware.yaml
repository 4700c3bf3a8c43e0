# The hardware graph (issue 7): the same nodes with the driver on the real serial port and the
# estimator on the real camera's image topic. The plant sim runs beside them as a digital twin,
# fed the real motor states; its prediction is published under eye/twin/ and compared with the
# measured (vision) orientation by eye-analyze. The planner takes eye/fused/orientation (eye_vision
# orientation_fusion, issue 13): the eye IMU's gyro fused with vision once an IMU driver publishes
# sensor_msgs/Imu on eye/imu; until then (no IMU driver ships yet) the vision orientation itself, at its
# rate with its covariance, and orientation_fusion WARNs on /diagnostics that eye/imu is missing.
# Adjust port, camera and IMU topics to the lab's setup.
profile: hardware
description: real XM430 bus and camera, plant sim as digital twin
use_sim_time: false
shutdown_order: [dynamixel_driver, saccade_planner]
# DDS: this machine only, on the profile's domain (a ROS_DOMAIN_ID in the environment wins, and
# eye-graph --domain-id over both). Vision on a second PC is an explicit opt-in: discovery_range SUBNET
# (eye-graph --discovery-range SUBNET [--static-peer ADDRESS]) on both machines, on a trusted network:
# this DDS build has no security plugins (README, "The network").
network:
  domain_id: 0
  discovery_range: LOCALHOST
nodes:
  - name: recorder
    package: eye_bringup
    executable: recorder
    parameters:
      storage: mcap
      metadata: [profile=hardware]
  - name: dynamixel_driver
    package: eye_dynamixel_driver
    executable: dynamixel_driver
    parameters:
      port: /dev/ttyUSB0
      # The tension cap: current-based position mode, Current Limit and Position D Gain from the
      # description's safety_settings (the driver's defaults, spelled out). Firmware settings that
      # differ refuse the torque-on; write them once, deliberately, with write_firmware_settings: true.
      mode: current_based_position
      write_firmware_settings: false
      reboot_at_bring_up: false  # a motor in overload or overheating waits for an operator
    respawn: true              # after a crash only, never after a clean stop
    respawn_delay_s: 2.0
    respawn_max_per_minute: 3  # then eye-graph gives up, loudly
  - name: plant_twin
    package: eye_plant_sim
    executable: plant_sim
    parameters:
      camera_rate_hz: 0.0   # the real camera is the robot's; nothing reads a twin's rendered frames
    remappings:
      eye/orientation: eye/twin/orientation
      eye/angles: eye/twin/angles
      eye/cable_tensions: eye/twin/cable_tensions
  - name: torsion_estimator
    package: eye_vision
    executable: torsion_estimator
    remappings:
      eye_camera/image_raw: /camera/image_raw
      eye_camera/camera_info: /camera/camera_info
  - name: orientation_fusion
    package: eye_vision
    executable: orientation_fusion
  - name: saccade_planner
    package: eye_controller
    executable: saccade_planner
    remappings:
      eye/orientation: eye/fused/orientation   # on the robot the eye state is the gyro fused with vision
