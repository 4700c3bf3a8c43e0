# The sim graph with the fake Dynamixel bus in a process of its own (eye-bus fake --pty), reached by
# the driver through a pseudo-terminal exactly like a real serial port. The bus, like real motors,
# outlives a driver crash, so a respawned driver takes torque at the motors' present position: this
# is the profile for crash-recovery runs. With --cable-tensions the bus loads its motors with the
# plant's eye/cable_tensions, as the in-process fake bus of the sim profile does.
# ros2 launch cannot read the path eye-bus prints: there it passes --link PATH (announce_option), the
# launch argument bus_port (default /tmp/eye_bringup_sim_pty_bus_port).
# Real time, not lockstep: the bus process runs its motors on the host's clock, as real motors do.
profile: sim_pty
description: simulator with the fake bus on a pty, so the bus survives a driver crash
use_sim_time: false
clock_node: plant_sim
shutdown_order: [dynamixel_driver, saccade_planner]
# DDS: this machine only, on the profile's domain (a ROS_DOMAIN_ID in the environment wins, and
# eye-graph --domain-id over both). Vision on a second PC is an explicit opt-in: discovery_range SUBNET
# (eye-graph --discovery-range SUBNET [--static-peer ADDRESS]) on both machines, on a trusted network:
# this DDS build has no security plugins (README, "The network").
network:
  domain_id: 0
  discovery_range: LOCALHOST
nodes:
  - name: fake_bus
    package: eye_dynamixel_driver
    executable: eye-bus
    arguments: [fake, --pty, --baud, "1000000", --cable-tensions]
    ros_args: false
    announces: bus_port    # eye-bus prints the pty path as its first line
    announce_option: --link
  - name: recorder
    package: eye_bringup
    executable: recorder
    parameters:
      storage: mcap
      metadata: [profile=sim_pty]
  - name: plant_sim
    package: eye_plant_sim
    executable: plant_sim
  - name: dynamixel_driver
    package: eye_dynamixel_driver
    executable: dynamixel_driver
    parameters:
      port: ${bus_port}
      baud: 1000000
      write_firmware_settings: true  # eye-bus's emulated motors start at factory settings
      # eye-bus's motors fall behind the wall clock the readings are stamped with on a loaded machine,
      # which the tension monitor's torque balance cannot know.
      tension_monitor: false
    respawn: true              # after a crash only, never after a clean stop
    respawn_delay_s: 1.0
    respawn_max_per_minute: 3
  - name: torsion_estimator
    package: eye_vision
    executable: torsion_estimator
  - name: saccade_planner
    package: eye_controller
    executable: saccade_planner
