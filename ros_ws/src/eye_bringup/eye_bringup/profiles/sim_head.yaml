# The simulation graph on a moving head (issue 13): the sim profile's plant with a free head on its neck
# and the two IMUs, driven by the head_motion source (a 1 Hz, 5 deg yaw sinusoid from 1 s on); the eye
# orientation fused from the eye gyro and vision; the VOR holding the gaze in the world from the head gyro.
# The planner is left out: the VOR streams eye/motor_commands, which would cancel its plans.
#   eye-graph sim_head
profile: sim_head
description: simulator on a moving head with IMUs, orientation fusion and the VOR (no planner)
lockstep: true
clock_node: plant_sim
frame_consumers:
  torsion_estimator: eye/vision/frame_done
shutdown_order: [dynamixel_driver, gaze_stabilizer]
# DDS: this machine only, as the sim profile.
network:
  domain_id: 0
  discovery_range: LOCALHOST
nodes:
  - name: recorder
    package: eye_bringup
    executable: recorder
    parameters:
      storage: mcap
      metadata: [profile=sim_head]
      exclude: [/rosout, /parameter_events, /clock, /eye/motor_step, /eye/motor_motion,
                /eye/vision/frame_done, /eye_demo/sim_release]
  - name: plant_sim
    package: eye_plant_sim
    executable: plant_sim
    cpus: [0]
    parameters:
      head: free
      imus: true
      head_torque_gate: true
  - name: dynamixel_driver
    package: eye_dynamixel_driver
    executable: dynamixel_driver
    cpus: [1]
    parameters:
      port: fake
    respawn: false
  - name: head_motion
    package: eye_plant_sim
    executable: head_motion
    parameters:
      lockstep: true
      profile: sine
      amplitude_deg: 5.0
      frequency_hz: 1.0
      start_s: 1.0
  - name: torsion_estimator
    package: eye_vision
    executable: torsion_estimator
  - name: orientation_fusion
    package: eye_vision
    executable: orientation_fusion
    parameters:
      head_gyro: true
  - name: gaze_stabilizer
    package: eye_controller
    executable: gaze_stabilizer
    parameters:
      calibration_s: 0.9
    remappings:
      eye/orientation: eye/fused/orientation
