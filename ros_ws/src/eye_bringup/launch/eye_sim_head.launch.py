"""``ros2 launch eye_bringup eye_sim_head.launch.py``: the sim_head profile (eye_bringup/profiles/sim_head.yaml), as ``eye-graph sim_head`` runs it."""

from eye_bringup.launch_profile import launch_description


def generate_launch_description():
    return launch_description("sim_head")
