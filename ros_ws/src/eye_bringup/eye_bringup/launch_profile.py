"""Python launch support for real ROS installs: the same profile YAML as ``eye-graph``, as launch_ros Nodes.

``launch/eye_<profile>.launch.py`` calls :func:`launch_description`. The node
list, names, parameters (with ``use_sim_time``), remappings and respawn settings
come from :func:`eye_bringup.graph.load_profile`, so the launch files and the
graph runner cannot drift apart. ``launch`` and ``launch_ros`` are imported only
when a description is built (they exist on a ROS install, not in this venv).
Difference from ``eye-graph``: ``ros2 launch`` signals every node at once on
shutdown; the driver's own SIGINT path still switches torque off.

Respawn: launch_ros's own ``respawn=True`` restarts a node after any exit, a clean
operator stop (exit 0) included, and without a limit. So the nodes are given
``respawn=False`` and an ``OnProcessExit`` handler that applies the graph runner's
policy (:func:`eye_bringup.graph.respawn_decision`): only after a crash, at most
``respawn_max_per_minute`` times a minute, then a loud message and no more.
"""

from __future__ import annotations

from eye_bringup.graph import Profile, load_profile, respawn_decision


def launch_node_arguments(profile: Profile) -> list[dict]:
    """Keyword arguments of ``launch_ros.actions.Node`` for each node of ``profile``, in start order.

    ``respawn`` is always False here: :func:`launch_description` adds the runner's respawn policy instead.
    """
    return [{"package": spec.package, "executable": spec.executable, "name": spec.name,
             "namespace": spec.namespace, "parameters": [profile.node_parameters(spec)],
             "remappings": list(spec.remappings.items()), "respawn": False, "output": "screen"}
            for spec in profile.nodes]


def launch_description(profile_name: str):
    """A ``launch.LaunchDescription`` running the named profile (needs a ROS install)."""
    import time

    from launch import LaunchDescription
    from launch.actions import LogInfo, RegisterEventHandler, SetEnvironmentVariable, TimerAction
    from launch.event_handlers import OnProcessExit
    from launch_ros.actions import Node

    profile = load_profile(profile_name)
    actions = [SetEnvironmentVariable(name, value) for name, value in profile.network.environment().items()]

    def start(spec, arguments, respawns_s):
        node = Node(**arguments)

        def on_exit(event, context):
            if context.is_shutdown:
                return None
            again, why = respawn_decision(spec.name, event.returncode, respawns_s, time.monotonic(),
                                          spec.respawn_max_per_minute)
            if not again:
                return [LogInfo(msg=f"[eye launch] {why}")]
            respawns_s.append(time.monotonic())
            return [LogInfo(msg=f"[eye launch] {why}"),
                    TimerAction(period=spec.respawn_delay_s, actions=start(spec, arguments, respawns_s))]

        handlers = [RegisterEventHandler(OnProcessExit(target_action=node, on_exit=on_exit))] \
            if spec.respawn else []
        return [node, *handlers]

    for spec, arguments in zip(profile.nodes, launch_node_arguments(profile)):
        actions += start(spec, arguments, [])
    return LaunchDescription(actions)
