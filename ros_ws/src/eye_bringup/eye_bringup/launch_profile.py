"""Python launch support for real ROS installs: the same profile YAML as ``eye-graph``, as launch actions.

``launch/eye_<profile>.launch.py`` calls :func:`launch_description`. The node
list, names, parameters (with ``use_sim_time``), remappings, program arguments
and respawn settings come from :func:`eye_bringup.graph.load_profile`, so the
launch files and the graph runner cannot drift apart. ``launch`` and
``launch_ros`` are imported only when a description is built (they exist on a
ROS install, not in this venv); everything else here is plain Python and tested.

Launch arguments (:data:`LAUNCH_ARGUMENTS`), e.g.
``ros2 launch eye_bringup eye_hardware.launch.py port:=/dev/ttyUSB1 domain_id:=7
set:="saccade_planner.max_tension_n=15.0 recorder.storage=sqlite3"``:
``port`` (the driver's serial port), ``use_sim_time`` (``true``/``false`` over the
profile's clock: ``false`` runs a lockstep profile on the host's clock),
``domain_id`` (``ROS_DOMAIN_ID`` of every node), ``set`` (``NODE.PARAM=VALUE``
overrides, as ``eye-graph --set``). A value a node announces on its output in
``eye-graph`` (sim_pty's ``bus_port``) is a launch argument of its own here: the
program is told where to put it (its ``announce_option``), by default under
``/tmp``.

A program without ROS arguments (``ros_args: false``, e.g. ``eye-bus``) runs as
an ``ExecuteProcess`` found as ``ros2 run`` finds it. Where
``robot_state_publisher`` is installed (an apt ROS install), it runs beside the
profile on the plant's ``eye/angles`` with the generated URDF, so RViz shows the eye.

Difference from ``eye-graph``: ``ros2 launch`` signals every node at once on
shutdown; the driver's own SIGINT path still switches torque off.

Respawn: launch_ros's own ``respawn=True`` restarts a node after any exit, a clean
operator stop (exit 0) included, and without a limit. So the nodes are given
``respawn=False`` and an ``OnProcessExit`` handler that applies the graph runner's
policy (:func:`eye_bringup.graph.respawn_decision`): only after a crash, at most
``respawn_max_per_minute`` times a minute, then a loud message and no more.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

from eye_bringup.graph import GraphError, Profile, load_profile, respawn_decision, substitute

#: The launch files' arguments: name -> description. Empty (the default) leaves the profile's value.
LAUNCH_ARGUMENTS: dict[str, str] = {
    "port": "the driver's serial port, e.g. /dev/ttyUSB0 (empty: the profile's)",
    "use_sim_time": "true: every node on /clock; false: every node on the host's clock, a lockstep profile "
                    "in real time (empty: the profile's)",
    "domain_id": "ROS_DOMAIN_ID of every node (empty: the environment's, else the profile's)",
    "set": "parameter overrides NODE.PARAM=VALUE (VALUE read as YAML), separated by spaces",
}

DRIVER = ("eye_dynamixel_driver", "dynamixel_driver")
PLANT = ("eye_plant_sim", "plant_sim")


def announced_defaults(profile: Profile) -> dict[str, str]:
    """Each announced variable of ``profile`` and the path its launch argument defaults to."""
    values = {}
    for spec in profile.nodes:
        if spec.announces:
            if not spec.announce_option:
                raise GraphError(f"{profile.name}: node {spec.name} announces {spec.announces!r} on its output, "
                                 f"which ros2 launch cannot read; give it an announce_option")
            values[spec.announces] = f"/tmp/eye_bringup_{profile.name}_{spec.announces}"
    return values


def launch_profile(profile: Profile, values: Mapping[str, str]) -> Profile:
    """``profile`` with the launch arguments ``values`` (:data:`LAUNCH_ARGUMENTS`; empty or absent: unchanged)
    applied; GraphError names a bad one."""
    for item in values.get("set", "").split():
        profile = profile.with_override(item)
    if port := values.get("port", ""):
        drivers = [n.name for n in profile.nodes if (n.package, n.executable) == DRIVER]
        if not drivers:
            raise GraphError(f"port:={port}: profile {profile.name} has no {DRIVER[1]} node")
        for name in drivers:
            profile = profile.with_parameter(name, "port", port)
    sim_time = values.get("use_sim_time", "").strip().lower()
    if sim_time in ("true", "1"):
        profile = dataclasses.replace(profile, use_sim_time=True)
    elif sim_time in ("false", "0"):
        profile = profile.real_time()
    elif sim_time:
        raise GraphError(f"use_sim_time:={values['use_sim_time']}: expected true or false")
    return profile


def launch_environment(profile: Profile, values: Mapping[str, str], base: Mapping[str, str]) -> dict[str, str]:
    """The DDS variables every launched process gets (:meth:`NetworkSpec.environment`, with ``domain_id``)."""
    domain = values.get("domain_id", "").strip()
    try:
        domain_id = int(domain) if domain else None
    except ValueError:
        raise GraphError(f"domain_id:={domain}: expected an integer in 0..232") from None
    return profile.network.environment(dict(base), domain_id=domain_id)


def launch_node_arguments(profile: Profile, variables: Mapping[str, str] | None = None) -> list[dict]:
    """How to start each node of ``profile``, in start order: keyword arguments of ``launch_ros.actions.Node``
    for a ROS node; for a program without ROS arguments, ``{"package", "executable", "name", "arguments"}``
    (an ``ExecuteProcess``). ``variables``: the announced values (:func:`announced_defaults`), substituted.

    ``respawn`` is always False here: :func:`launch_description` adds the runner's respawn policy instead.
    """
    variables = dict(variables or {})
    started = []
    for spec in profile.nodes:
        arguments = substitute(list(spec.arguments), variables, f"node {spec.name}")
        if spec.announces:
            arguments += [spec.announce_option, variables[spec.announces]]
        if not spec.ros_args:
            started.append({"package": spec.package, "executable": spec.executable, "name": spec.name,
                            "arguments": arguments})
            continue
        started.append({"package": spec.package, "executable": spec.executable, "name": spec.name,
                        "namespace": spec.namespace, "arguments": arguments,
                        "parameters": [substitute(profile.node_parameters(spec), variables, f"node {spec.name}")],
                        "remappings": list(spec.remappings.items()), "respawn": False, "output": "screen"})
    return started


def robot_state_publisher_arguments(profile: Profile) -> dict | None:
    """``launch_ros.actions.Node`` arguments of a robot_state_publisher on the profile's plant's ``eye/angles``
    (the URDF's joints have the same names) with the URDF generated from the description; None without a plant."""
    from eye_description.description import load_description
    from eye_description.robot_urdf import generate_urdf

    plant = next((n for n in profile.nodes if (n.package, n.executable) == PLANT), None)
    if plant is None:
        return None
    angles = plant.remappings.get("eye/angles", "eye/angles")
    return {"package": "robot_state_publisher", "executable": "robot_state_publisher",
            "name": "robot_state_publisher", "namespace": plant.namespace,
            "parameters": [{"robot_description": generate_urdf(load_description()),
                            "use_sim_time": profile.use_sim_time}],
            "remappings": [("joint_states", angles)], "output": "screen"}


def _installed(package: str) -> bool:
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        get_package_share_directory(package)
    except PackageNotFoundError:
        return False
    return True


def launch_description(profile_name: str):
    """A ``launch.LaunchDescription`` running the named profile with :data:`LAUNCH_ARGUMENTS` (needs a ROS install)."""
    import os
    import time

    from launch import LaunchDescription
    from launch.actions import (DeclareLaunchArgument, ExecuteProcess, LogInfo, OpaqueFunction, RegisterEventHandler,
                                SetEnvironmentVariable, TimerAction)
    from launch.event_handlers import OnProcessExit
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node
    from launch_ros.substitutions import ExecutableInPackage

    shipped = load_profile(profile_name)
    defaults = {**{name: "" for name in LAUNCH_ARGUMENTS}, **announced_defaults(shipped)}
    declared = [DeclareLaunchArgument(name, default_value=default,
                                      description=LAUNCH_ARGUMENTS.get(name, f"where {name} is put (announced)"))
                for name, default in defaults.items()]

    def start(spec, arguments, respawns_s):
        if spec.ros_args:
            process = Node(**arguments)
        else:
            process = ExecuteProcess(cmd=[ExecutableInPackage(arguments["executable"], arguments["package"]),
                                          *arguments["arguments"]], name=arguments["name"], output="screen")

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

        handlers = [RegisterEventHandler(OnProcessExit(target_action=process, on_exit=on_exit))] \
            if spec.respawn else []
        return [process, *handlers]

    def setup(context):
        values = {name: LaunchConfiguration(name).perform(context) for name in defaults}
        profile = launch_profile(shipped, values)
        variables = {name: values[name] for name in announced_defaults(shipped)}
        actions = [SetEnvironmentVariable(name, value)
                   for name, value in launch_environment(profile, values, os.environ).items()]
        for spec, arguments in zip(profile.nodes, launch_node_arguments(profile, variables)):
            actions += start(spec, arguments, [])
        if _installed("robot_state_publisher") and (publisher := robot_state_publisher_arguments(profile)):
            actions.append(Node(**publisher))
        return actions

    return LaunchDescription([*declared, OpaqueFunction(function=setup)])
