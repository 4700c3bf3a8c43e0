"""``ros2 launch eye_bringup eye_sim_pty.launch.py``: the sim_pty profile (eye_bringup/profiles/sim_pty.yaml), as ``eye-graph sim_pty`` runs it."""

from eye_bringup.launch_profile import launch_description


def generate_launch_description():
    return launch_description("sim_pty")
