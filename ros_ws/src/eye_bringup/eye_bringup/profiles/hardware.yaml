# The hardware graph (issue 7): the same nodes with the driver on the real serial port and the
# estimator on the real camera's image topic. The plant sim runs beside them as a digital twin,
# fed the real motor states; its prediction is published under eye/twin/ and compared with the
# measured (vision) orientation by eye-analyze. The planner takes the eye's orientation fused from the
# eye IMU's gyro and vision (eye_vision orientation_fusion, issue 13): the IMU's driver publishes
# sensor_msgs/Imu on eye/imu. Adjust port, camera and IMU topics to the lab's setup.
profile: hardware
description: real XM430 bus and camera, plant sim as digital twin
use_sim_time: false
shutdown_order: [dynamixel_driver, saccade_planner]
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
    respawn: true
    respawn_delay_s: 2.0
  - name: plant_twin
    package: eye_plant_sim
    executable: plant_sim
    remappings:
      eye/orientation: eye/twin/orientation
      eye/angles: eye/twin/angles
      eye/cable_tensions: eye/twin/cable_tensions
      eye_camera/image_raw: eye/twin/image_raw
      eye_camera/camera_info: eye/twin/camera_info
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
