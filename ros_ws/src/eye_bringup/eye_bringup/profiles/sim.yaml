# The simulation graph (issue 7): planner -> driver (fake bus, loaded by the plant's cable tensions)
# -> plant sim -> eye camera -> torsion estimator, with the recorder. Run it with
#   eye-graph sim                 (this repository, no ros2 launch)
#   ros2 launch eye_bringup eye_sim.launch.py   (a ROS 2 Jazzy install; same YAML)
# Parameters here are only the profile's choices; every node documents its own defaults.
profile: sim
description: simulator and fake Dynamixel bus through the same node graph as the robot
# Lockstep: the plant owns /clock and steps only when the driver's motor report, the vision's frame
# acknowledgement and any experiment script's release have come (eye_plant_sim.lockstep), so a run is
# the same on any machine. eye-graph sim --real-time runs it on the host's clock instead.
lockstep: true
clock_node: plant_sim
frame_consumers:
  torsion_estimator: eye/vision/frame_done
# Stopped first, in this order (torque off before anything else); then the rest, last started first,
# so the recorder (started first) stops last and records the whole shutdown.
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
      metadata: [profile=sim]
      # The lockstep handshake is not recorded: /clock, the plant's step requests, the fake spindles'
      # motion within each step (eye/motor_states is the bus's reading of it), the frame
      # acknowledgements and the demo's releases. Each message and its stamp follow from the others.
      exclude: [/rosout, /parameter_events, /clock, /eye/motor_step, /eye/motor_motion,
                /eye/vision/frame_done, /eye_demo/sim_release]
  - name: plant_sim
    package: eye_plant_sim
    executable: plant_sim
    cpus: [0]   # the plant and the driver answer each other every tick: on two cores, not one (graph.py)
  - name: dynamixel_driver
    package: eye_dynamixel_driver
    executable: dynamixel_driver
    cpus: [1]
    parameters:
      port: fake
    # No respawn: the in-process fake motors end with the driver, and a new driver's would start at
    # 0 rad, a jump the plant would feel. Crash-recovery runs use sim_pty, whose bus outlives the driver.
    respawn: false
  - name: torsion_estimator
    package: eye_vision
    executable: torsion_estimator
  - name: saccade_planner
    package: eye_controller
    executable: saccade_planner
