"""Graph runner: profiles, ros2-run resolution, ordered shutdown with escalation, crash isolation, launch files."""

from __future__ import annotations

import ast
import json
import os
import signal
import subprocess
import sys
import threading
import time
from importlib import metadata
from pathlib import Path

import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from eye_bringup import graph_cli
from eye_bringup.bag import BagReader, BagWriter, make_qos
from eye_bringup.graph import GraphError, GraphRunner, load_profile, parse_profile, resolve_executable, shipped_profiles
from eye_bringup.launch_profile import (LAUNCH_ARGUMENTS, announced_defaults, launch_environment, launch_node_arguments,
                                        launch_profile, robot_state_publisher_arguments)

PACKAGE_DIR = Path(__file__).resolve().parents[1]


def declared(package: str) -> set[str]:
    try:
        return {ep.name for ep in metadata.distribution(package).entry_points if ep.group == "console_scripts"}
    except metadata.PackageNotFoundError:
        return set()


def test_announced_values_reach_later_nodes_and_are_checked():
    base = {"name": "bus", "package": "eye_dynamixel_driver", "executable": "eye-bus", "ros_args": False,
            "arguments": ["fake", "--pty"], "announces": "bus_port"}
    user = {"name": "driver", "package": "eye_dynamixel_driver", "executable": "dynamixel_driver",
            "parameters": {"port": "${bus_port}"}}
    profile = parse_profile({"profile": "p", "nodes": [base, user]})
    assert profile.node("driver").references() == {"bus_port"}
    with pytest.raises(GraphError, match=r"uses \['bus_port'\], not announced by an earlier node"):
        parse_profile({"profile": "p", "nodes": [user, base]})
    with pytest.raises(GraphError, match="cannot respawn"):
        parse_profile({"profile": "p", "nodes": [{**base, "respawn": True}]})
    with pytest.raises(GraphError, match="takes no parameters"):
        parse_profile({"profile": "p", "nodes": [{**base, "parameters": {"a": 1}}]})
    runner = GraphRunner(profile)
    assert runner.commands["bus"][1:] == ["fake", "--pty"]  # a plain program: no --ros-args
    runner.stop()


def test_profile_errors_name_the_field():
    good = {"profile": "p", "nodes": [{"name": "a", "package": "eye_bringup", "executable": "recorder"}]}
    assert parse_profile(good).nodes[0].respawn is False
    cases = [({"nodes": []}, "profile.profile: missing"),
             ({"profile": "p", "nodes": [{"name": "a", "executable": "x"}]}, r"nodes\[0\].package: missing"),
             ({"profile": "p", "nodes": [{"name": "a", "package": "b", "executable": "x", "respawn": "yes"}]},
              r"nodes\[0\].respawn: expected bool"),
             ({"profile": "p", "nodes": [{"name": "a", "package": "b", "executable": "x", "colour": 1}]},
              "unknown keys"),
             ({"profile": "p", "nodes": [good["nodes"][0], good["nodes"][0]]}, "duplicate node names"),
             ({**good, "shutdown_order": ["driver"]}, "shutdown_order: unknown nodes"),
             ({"profile": "p", "nodes": [{"name": "a", "package": "b", "executable": "x", "respawn_delay_s": -1}]},
              "respawn_delay_s: must be >= 0"),
             ({**good, "clock_node": "plant"}, "clock_node: unknown node 'plant'")]
    for document, message in cases:
        with pytest.raises(GraphError, match=message):
            parse_profile(document)
    with pytest.raises(GraphError, match="no shipped profile 'moon'"):
        load_profile("moon")


def test_sim_runs_in_lockstep_on_the_plants_clock_and_real_time_on_the_hosts():
    import dataclasses

    profile = load_profile("sim")
    assert profile.clock_node == "plant_sim" and profile.lockstep and profile.use_sim_time
    plant = profile.node_parameters(profile.node("plant_sim"))
    # The plant owns /clock (not on sim time itself) and its frames wait for the vision node's acknowledgements.
    assert plant["lockstep"] is True and plant["use_sim_time"] is False
    assert plant["lockstep_frame_consumers"] == ["eye/vision/frame_done"]
    others = [profile.node_parameters(n) for n in profile.nodes if n.name != "plant_sim"]
    assert all(p["use_sim_time"] is True and p["lockstep"] is True for p in others)
    # Without the vision node, nothing holds the frames.
    assert profile.select(exclude=["torsion_estimator"]).node_parameters(
        profile.node("plant_sim"))["lockstep_frame_consumers"] == []
    # Without the clock node there is no simulated time to run on.
    assert not profile.select(exclude=["plant_sim"]).lockstep
    real = profile.real_time()
    assert all(real.node_parameters(n) == {**n.parameters, "use_sim_time": False} for n in real.nodes)
    # A sim-time profile without lockstep (a replay): the clock node publishes /clock, the others follow it.
    replay = dataclasses.replace(real, use_sim_time=True)
    assert replay.node_parameters(replay.node("plant_sim"))["publish_clock"] is True
    assert all(replay.node_parameters(n)["use_sim_time"] for n in replay.nodes if n.name != "plant_sim")
    assert profile.select(only=["recorder"]).stop_sequence() == ["recorder"]
    with pytest.raises(GraphError, match="lockstep: needs a clock_node"):
        parse_profile({"profile": "x", "lockstep": True, "nodes": []})


def test_executables_resolve_like_ros2_run():
    assert resolve_executable("eye_bringup", "recorder") == Path(sys.executable).parent / "recorder"
    with pytest.raises(GraphError, match=r"no executable 'pytest' \(it declares \["):
        resolve_executable("eye_bringup", "pytest")  # a script in the venv, but not this package's
    with pytest.raises(GraphError, match="not installed"):
        resolve_executable("no_such_package", "node")


@pytest.mark.parametrize("name", shipped_profiles())
def test_shipped_profiles_stop_the_driver_first_and_name_real_executables(name):
    profile = load_profile(name)
    assert profile.stop_sequence()[0] == "dynamixel_driver"
    programs = [n.name for n in profile.nodes if not n.ros_args]  # e.g. the pty fake bus, started first
    assert profile.stop_sequence()[-1 - len(programs):] == ["recorder", *programs]
    # Respawned only where the bus (real motors, or the pty fake) outlives the driver.
    driver = profile.node("dynamixel_driver")
    assert driver.respawn == (driver.parameters.get("port", "fake") != "fake")
    for spec in profile.nodes:   # every package declares what the profile starts, and it is installed
        assert spec.executable in declared(spec.package), f"{spec.package} does not declare {spec.executable}"
        resolve_executable(spec.package, spec.executable)


@pytest.mark.parametrize("launch_file", sorted((PACKAGE_DIR / "launch").glob("*.launch.py")), ids=lambda p: p.name)
def test_launch_files_parse_and_mirror_a_shipped_profile(launch_file):
    tree = ast.parse(launch_file.read_text(), str(launch_file))
    functions = {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert "generate_launch_description" in functions
    calls = [n for n in ast.walk(functions["generate_launch_description"]) if isinstance(n, ast.Call)
             and getattr(n.func, "id", None) == "launch_description"]
    (call,) = calls
    profile_name = call.args[0].value
    assert profile_name in shipped_profiles()
    assert launch_file.name == f"eye_{profile_name}.launch.py"
    profile = load_profile(profile_name)
    variables = announced_defaults(profile)
    arguments = launch_node_arguments(profile, variables)
    assert [(a["package"], a["executable"], a["name"]) for a in arguments] == \
        [(n.package, n.executable, n.name) for n in profile.nodes]
    for spec, started in zip(profile.nodes, arguments):
        assert ("parameters" in started) == spec.ros_args
        if spec.ros_args:
            assert started["remappings"] == list(spec.remappings.items()) and started["respawn"] is False
            assert "${" not in yaml.safe_dump(started["parameters"])
            if not variables:
                assert started["parameters"] == [profile.node_parameters(spec)]


def test_every_shipped_profile_has_its_launch_file():
    assert sorted(p.name for p in (PACKAGE_DIR / "launch").glob("*.launch.py")) == \
        sorted(f"eye_{name}.launch.py" for name in shipped_profiles())


def test_launch_arguments_set_the_port_the_clock_the_domain_and_parameters():
    hardware = load_profile("hardware")
    changed = launch_profile(hardware, {"port": "/dev/ttyUSB1", "set": "saccade_planner.max_tension_n=15.0 "
                                                                        "recorder.storage=sqlite3"})
    assert changed.node("dynamixel_driver").parameters["port"] == "/dev/ttyUSB1"
    assert changed.node("saccade_planner").parameters["max_tension_n"] == 15.0
    assert changed.node("recorder").parameters["storage"] == "sqlite3"
    assert launch_profile(hardware, {name: "" for name in LAUNCH_ARGUMENTS}) == hardware  # empty: the profile's
    sim = load_profile("sim")
    assert sim.lockstep
    real = launch_profile(sim, {"use_sim_time": "false"})
    assert not real.lockstep and not any(real.node_parameters(n).get("use_sim_time") for n in real.nodes)
    assert all(launch_profile(hardware, {"use_sim_time": "true"}).node_parameters(n)["use_sim_time"]
               for n in hardware.nodes)
    assert launch_environment(hardware, {"domain_id": "7"}, {"ROS_DOMAIN_ID": "3"})["ROS_DOMAIN_ID"] == "7"
    assert launch_environment(hardware, {}, {"ROS_DOMAIN_ID": "3"})["ROS_DOMAIN_ID"] == "3"
    assert launch_environment(hardware, {}, {})["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    for values, named in (({"port": "/dev/ttyUSB1"}, "no dynamixel_driver"), ({"use_sim_time": "maybe"}, "true or false"),
                          ({"set": "recorder.storage"}, "NODE.PARAM=VALUE"), ({"set": "nobody.x=1"}, "no node named")):
        with pytest.raises(GraphError, match=named):
            launch_profile(hardware.select(exclude=["dynamixel_driver"]) if "port" in values else hardware, values)
    with pytest.raises(GraphError, match="domain_id"):
        launch_environment(hardware, {"domain_id": "seven"}, {})


def test_sim_pty_launches_eye_bus_behind_a_link_the_driver_opens():
    profile = load_profile("sim_pty")
    variables = announced_defaults(profile)
    assert list(variables) == ["bus_port"]
    started = {a["name"]: a for a in launch_node_arguments(profile, {"bus_port": "/tmp/lab_bus"})}
    bus = started["fake_bus"]
    assert "parameters" not in bus and bus["arguments"][-2:] == ["--link", "/tmp/lab_bus"]
    assert bus["arguments"][:2] == ["fake", "--pty"]
    assert started["dynamixel_driver"]["parameters"][0]["port"] == "/tmp/lab_bus"
    document = yaml.safe_load((PACKAGE_DIR / "eye_bringup" / "profiles" / "sim_pty.yaml").read_text())
    del document["nodes"][0]["announce_option"]
    with pytest.raises(GraphError, match="announce_option"):
        announced_defaults(parse_profile(document))


def test_robot_state_publisher_follows_the_plants_angles_with_the_generated_urdf():
    from eye_description.robot_urdf import URDF_PATH

    sim = robot_state_publisher_arguments(load_profile("sim"))
    assert sim["remappings"] == [("joint_states", "eye/angles")] and sim["parameters"][0]["use_sim_time"] is True
    assert sim["parameters"][0]["robot_description"] == URDF_PATH.read_text()
    twin = robot_state_publisher_arguments(load_profile("hardware"))
    assert twin["remappings"] == [("joint_states", "eye/twin/angles")] and twin["parameters"][0]["use_sim_time"] is False
    assert robot_state_publisher_arguments(load_profile("hardware").select(exclude=["plant_twin"])) is None


def write_source_bag(path: Path, count: int = 100) -> None:
    with BagWriter(path) as bag:
        bag.add_topic("/eye/motor_states", "sensor_msgs/msg/JointState", [make_qos()])
        for k in range(count):
            bag.write("/eye/motor_states", 1_000_000_000 + k * 20_000_000,
                      serialize_message(JointState(name=["MR"], position=[float(k)])))


def record_play_profile(tmp_path: Path, respawn_player: bool = False) -> Path:
    source = tmp_path / "source"
    write_source_bag(source)
    path = tmp_path / "graph.yaml"
    path.write_text(yaml.safe_dump({
        "profile": "record_play",
        "shutdown_order": ["player"],
        "nodes": [
            {"name": "recorder", "package": "eye_bringup", "executable": "recorder",
             "parameters": {"output": str(tmp_path / "copy"), "topics": ["/eye/motor_states"]}},
            {"name": "player", "package": "eye_bringup", "executable": "player", "respawn": respawn_player,
             "respawn_delay_s": 0.5,
             "parameters": {"bag": str(source), "loop": True, "wait_for_subscribers_s": 60.0}},
        ]}))
    return path


def recorded_counts(node) -> list[int]:
    """The recorder's count of /eye/motor_states messages, from its /diagnostics, as they arrive."""
    counts: list[int] = []
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda msg: counts.extend(
        int(kv.value) for st in msg.status for kv in st.values if kv.key == "count /eye/motor_states"), 10)
    return counts


class Lines:
    """A thread-safe log sink that can wait for a line."""

    def __init__(self):
        self.lines: list[str] = []
        self._changed = threading.Condition()

    def __call__(self, line: str) -> None:
        with self._changed:
            self.lines.append(line)
            self._changed.notify_all()

    def wait(self, predicate, timeout: float, what: str) -> str:
        with self._changed:
            if not self._changed.wait_for(lambda: any(predicate(line) for line in self.lines), timeout):
                pytest.fail(f"timed out after {timeout} s waiting for {what}; log:\n" + "\n".join(self.lines))
            return next(line for line in self.lines if predicate(line))


@pytest.mark.dds
def test_runner_prefixes_logs_isolates_a_crash_respawns_and_stops_in_order(tmp_path, wait_for, ros_node):
    recorded = recorded_counts(ros_node)
    sink = Lines()
    runner = GraphRunner(load_profile(record_play_profile(tmp_path, respawn_player=True)), sink=sink,
                         log_dir=tmp_path / "logs")
    runner.start()
    try:
        sink.wait(lambda l: l.startswith("[recorder] ") and "recording /eye/motor_states" in l, 60, "recorder log")
        player_pid = runner.running["player"].process.pid
        os.kill(player_pid, signal.SIGKILL)  # the crash: no clean-up at all
        wait_for(lambda: (runner.poll(), runner.outcomes["player"].restarts == 1)[1], 60, "the player respawned")
        assert "[eye-graph] player exited (signal SIGKILL); the other nodes keep running; respawning in 0.5 s" in sink.lines
        assert runner.running["player"].process.pid != player_pid
        assert sorted(runner.alive()) == ["player", "recorder"]
        wait_for(lambda: any(recorded), 90, "the recorder to record what the respawned player plays")
    finally:
        outcomes = runner.stop()
    stops = [l for l in sink.lines if l.startswith("[eye-graph] stopped ")]
    assert [s.split()[2] for s in stops] == ["player", "recorder"]
    assert outcomes["recorder"].returncode == 0 and outcomes["recorder"].stopped_by == "SIGINT"
    assert outcomes["player"].crashes == [-signal.SIGKILL]
    assert "recording /eye/motor_states" in (tmp_path / "logs" / "recorder.log").read_text()
    with BagReader(tmp_path / "copy") as bag:
        assert bag.topics["/eye/motor_states"].count > 0


@pytest.mark.parametrize("ignored, expected", [(["SIGINT"], "SIGTERM"), (["SIGINT", "SIGTERM"], "SIGKILL")])
def test_a_node_that_ignores_signals_is_escalated(tmp_path, ignored, expected):
    profile = parse_profile({"profile": "stubborn",
                             "nodes": [{"name": "stubborn", "package": "eye_bringup", "executable": "recorder"}]})
    sink = Lines()
    runner = GraphRunner(profile, sink=sink, sigint_timeout_s=1.0, sigterm_timeout_s=1.0)
    handlers = "; ".join(f"signal.signal(signal.{name}, signal.SIG_IGN)" for name in ignored)
    runner.commands["stubborn"] = [sys.executable, "-c",
                                   f"import signal, time; {handlers}; print('ready', flush=True); time.sleep(120)"]
    with runner:
        sink.wait(lambda l: l == "[stubborn] ready", 60, "the process to start")
    outcome = runner.outcomes["stubborn"]
    assert outcome.stopped_by == expected
    assert outcome.returncode == -getattr(signal, expected)


def test_cli_dry_run_prints_the_commands_as_json(tmp_path, capsys):
    profile = record_play_profile(tmp_path)
    assert graph_cli.main([str(profile), "--dry-run", "--json", "--set", "player.rate=2.5", "--sim-time"]) == 0
    printed = json.loads(capsys.readouterr().out)
    command = printed["commands"]["player"]
    assert command[0] == str(Path(sys.executable).parent / "player")
    assert command[1:4] == ["--ros-args", "-r", "__node:=player"]
    assert "--params-file" in command
    assert printed["parameters"]["player"]["rate"] == 2.5 and printed["parameters"]["player"]["use_sim_time"]
    assert printed["stop_sequence"] == ["player", "recorder"]
    assert graph_cli.main([str(profile), "--only", "ghost"]) == 2
    assert "no node named 'ghost'" in capsys.readouterr().err


@pytest.mark.dds
def test_cli_stops_the_graph_on_sigint_with_exit_code_zero(tmp_path, wait_for, ros_node):
    recorded = recorded_counts(ros_node)
    log = tmp_path / "eye-graph.log"
    with open(log, "wb") as out:
        process = subprocess.Popen([str(Path(sys.executable).parent / "eye-graph"), str(record_play_profile(tmp_path)),
                                    "--set", "player.rate=2.5"], stdout=out, stderr=subprocess.STDOUT)
        try:
            wait_for(lambda: any(recorded), 90, "the recorder to record played messages")
            process.send_signal(signal.SIGINT)
            assert process.wait(timeout=90) == 0, log.read_text()
        finally:
            if process.poll() is None:
                process.kill()
    text = log.read_text()
    assert "[eye-graph] SIGINT received" in text
    assert text.index("[eye-graph] stopped player") < text.index("[eye-graph] stopped recorder")
    assert "playing " in text and "[player] " in text
    with BagReader(tmp_path / "copy") as bag:
        assert bag.topics["/eye/motor_states"].count > 0


def test_respawn_follows_a_crash_never_a_clean_exit_and_gives_up_after_n_a_minute(tmp_path, monkeypatch):
    from eye_bringup.graph import respawn_decision

    assert respawn_decision("driver", 0, [], 100.0, 3) == (False, "driver exited cleanly (code 0): not respawned")
    assert respawn_decision("driver", -signal.SIGKILL, [], 100.0, 3)[0]
    assert respawn_decision("driver", 1, [50.0, 60.0], 100.0, 3)[0]
    again, why = respawn_decision("driver", 1, [50.0, 60.0, 70.0], 100.0, 3)
    assert not again and why.startswith("GIVING UP on driver: it crashed (code 1) after 3 respawns within 60 s")
    assert respawn_decision("driver", 1, [10.0, 60.0, 70.0], 100.0, 3)[0]  # the first one is a minute old

    # Two programs that end at once, installed the way ros2 run finds them (AMENT_PREFIX_PATH/lib/<package>):
    # one exits 0, the other 1.
    programs = tmp_path / "lib" / "respawn_test"
    programs.mkdir(parents=True)
    for executable, code in (("exits_cleanly", 0), ("crashes", 1)):
        (programs / executable).write_text(f"#!/bin/sh\nexit {code}\n")
        (programs / executable).chmod(0o755)
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path))

    def program(name, executable):
        return {"name": name, "package": "respawn_test", "executable": executable, "ros_args": False,
                "respawn": True, "respawn_delay_s": 0.0, "respawn_max_per_minute": 2}

    profile = parse_profile({"profile": "respawn", "nodes": [program("clean", "exits_cleanly"),
                                                             program("crashing", "crashes")]})
    sink = Lines()
    runner = GraphRunner(profile, sink=sink)
    runner.start()
    try:
        deadline = time.monotonic() + 60
        while runner.running and time.monotonic() < deadline:
            runner.poll()
            time.sleep(0.02)
    finally:
        outcomes = runner.stop()
    assert outcomes["clean"].restarts == 0 and not outcomes["clean"].gave_up
    assert outcomes["crashing"].restarts == 2 and outcomes["crashing"].crashes == [1, 1, 1]
    assert outcomes["crashing"].gave_up
    assert any("GIVING UP on crashing" in line for line in sink.lines)
    assert "[eye-graph] clean exited (code 0); the other nodes keep running; clean exited cleanly (code 0): not " \
           "respawned" in sink.lines


def test_the_graph_runs_on_localhost_and_the_profile_domain_unless_told_otherwise(capsys):
    from eye_bringup import graph_cli
    from eye_bringup.graph import NetworkSpec

    for name in shipped_profiles():
        assert load_profile(name).network.discovery_range == "LOCALHOST", name
    network = NetworkSpec(domain_id=17)
    assert network.environment({}) == {"ROS_DOMAIN_ID": "17", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                                       "ROS_STATIC_PEERS": ""}
    assert network.environment({"ROS_DOMAIN_ID": "5"})["ROS_DOMAIN_ID"] == "5"
    assert network.environment({"ROS_DOMAIN_ID": "5"}, domain_id=9)["ROS_DOMAIN_ID"] == "9"
    with pytest.raises(GraphError, match="outside 0..232"):
        network.environment({}, domain_id=300)
    with pytest.raises(GraphError, match="discovery_range"):
        parse_profile({"profile": "p", "nodes": [], "network": {"discovery_range": "EVERYWHERE"}})
    assert graph_cli.main(["sim", "--dry-run", "--json", "--domain-id", "42", "--discovery-range", "SUBNET",
                           "--static-peer", "10.0.0.2"]) == 0
    assert json.loads(capsys.readouterr().out)["environment"] == {
        "ROS_DOMAIN_ID": "42", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "ROS_STATIC_PEERS": "10.0.0.2"}
