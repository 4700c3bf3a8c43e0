"""Cross-package: the sim graph split over two network namespaces, the way a lab puts vision on a second PC.

Namespace A ("the robot PC") runs the plant and the driver, namespace B ("the vision PC") the torsion
estimator and the planner; a veth pair joins them (10.231.x.1 and .2), and Fast DDS is held to UDP
(``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``) so that nothing crosses through shared memory, as nothing can
between two machines. With the profiles' default (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) the two
sides' nodes never meet (the planner never has the plant's eye state), though a host that opts in itself
and names the robot's address still reaches the robot's nodes; with the opt-in on both sides
(``eye-graph --discovery-range SUBNET --static-peer <other>``) a target sent from B is planned in B and
executed in A: the plant's eye ends at the target.

Needs root and ``ip netns`` (skipped otherwise).
"""

from __future__ import annotations

import json
import os
import random
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytestmark = [pytest.mark.dds, pytest.mark.slow]

PROBE = textwrap.dedent('''
    """Runs inside a namespace: which of the graph's nodes it sees, and (with --saccade) one saccade."""
    import json, math, sys, time
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from eye_bringup.demo import Conductor
    from eye_controller.targets import TorsionRule, direction_from_angles

    # The sim graph runs in lockstep: for a saccade the probe stamps its target on the plant's simulated time
    # (/clock), so that the planner finds the eye state at that stamp.
    rclpy.init(args=["--ros-args", "-p", "use_sim_time:=true"] if "--saccade" in sys.argv else None)
    conductor = Conductor()
    planner_status = []
    conductor.create_subscription(DiagnosticArray, "/diagnostics", lambda message: planner_status.extend(
        status.message for status in message.status if status.name == "saccade_planner: counts"), 10)
    mine, theirs, seconds = sys.argv[1].split(","), sys.argv[2].split(","), float(sys.argv[3])
    # Spun by its own executor only: rclpy.spin_once(conductor) would move it to the global executor.
    try:
        conductor.spin_until(lambda: set(mine) <= set(conductor.get_node_names()), 90.0, "this side's nodes")
    except TimeoutError:
        pass  # reported below as a missing node
    if "--saccade" in sys.argv:  # the other side must come: wait for it
        try:
            conductor.spin_until(lambda: set(theirs) <= set(conductor.get_node_names()), seconds, "the other side")
        except TimeoutError:
            pass  # reported below
    else:  # the other side must not come: give it the time it would need
        conductor.spin_for(seconds)
    names = set(conductor.get_node_names())
    result = {"mine": sorted(set(mine) & names), "theirs": sorted(set(theirs) & names),
              "planner_status": planner_status[-1] if planner_status else None}
    if "--saccade" in sys.argv:
        from scipy.spatial.transform import Rotation
        conductor.wait_for_graph(90.0)
        conductor.wait_for_planner(90.0)
        target = TorsionRule().target(direction_from_angles(math.radians(10.0), math.radians(5.0)))

        def error_deg():
            q = conductor.truth.quaternion
            return math.degrees((Rotation.from_quat([q.x, q.y, q.z, q.w]) * target.inv()).magnitude())
        result["start_error_deg"] = error_deg()
        status = conductor.plan(target)
        result["accepted"] = status.get("accepted")
        started = time.monotonic()
        try:  # generous: on a loaded machine the plant runs slower than real time
            conductor.spin_until(lambda: error_deg() < 0.5, 120.0, "the eye at the target")
        except TimeoutError:
            pass
        result["seconds_to_target"] = time.monotonic() - started
        result["final_error_deg"] = error_deg()
    print(json.dumps(result), flush=True)
    conductor.close()
    rclpy.try_shutdown()
''')

ROBOT_NODES = ["plant_sim", "dynamixel_driver"]
# Fast DDS announces a participant 5 times 100 ms apart when it starts, then every 3 s (its defaults:
# InitialAnnouncementConfig, leaseDuration_announcementperiod). Once a probe sees its own side's nodes, a node of
# the other side that could be reached has announced itself to it at least once within one period and a margin.
ANNOUNCEMENT_PERIOD_S = 3.0
UNSEEN_AFTER_S = ANNOUNCEMENT_PERIOD_S + 1.0
VISION_NODES = ["torsion_estimator", "saccade_planner"]


def run(*command: str) -> None:
    subprocess.run(command, check=True, capture_output=True, text=True)


@pytest.fixture
def two_machines():
    """Two network namespaces joined by a veth pair: {name: (namespace, address)}; removed afterwards."""
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("needs root and iproute2 (ip netns)")
    tag = f"{os.getpid() % 10000}{random.randint(0, 99)}"
    subnet = f"10.231.{random.randint(1, 250)}"
    machines = {"robot": (f"eye_robot_{tag}", f"{subnet}.1"), "vision": (f"eye_vision_{tag}", f"{subnet}.2")}
    veth = {"robot": f"eyer{tag}", "vision": f"eyev{tag}"}
    try:
        for side, (namespace, _) in machines.items():
            run("ip", "netns", "add", namespace)
        run("ip", "link", "add", veth["robot"], "type", "veth", "peer", "name", veth["vision"])
        for side, (namespace, address) in machines.items():
            run("ip", "link", "set", veth[side], "netns", namespace)
            run("ip", "-n", namespace, "addr", "add", f"{address}/24", "dev", veth[side])
            run("ip", "-n", namespace, "link", "set", "lo", "up")
            run("ip", "-n", namespace, "link", "set", veth[side], "up", "multicast", "on")
            run("ip", "-n", namespace, "route", "add", "224.0.0.0/4", "dev", veth[side])
    except subprocess.CalledProcessError as error:
        for namespace, _ in machines.values():
            subprocess.run(["ip", "netns", "del", namespace], capture_output=True)
        pytest.skip(f"cannot make network namespaces here: {error.stderr.strip()}")
    yield machines
    for namespace, _ in machines.values():
        subprocess.run(["ip", "netns", "del", namespace], capture_output=True)


def start(namespace: str, arguments: list[str], log: Path, env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen(["ip", "netns", "exec", namespace, *arguments], stdout=open(log, "w"),
                            stderr=subprocess.STDOUT, env=env)


def start_probe(namespace: str, script: Path, env: dict[str, str], mine, theirs, seconds: float,
                *extra: str) -> subprocess.Popen:
    return subprocess.Popen(["ip", "netns", "exec", namespace, sys.executable, str(script), ",".join(mine),
                             ",".join(theirs), str(seconds), *extra], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def probe_result(process: subprocess.Popen) -> dict:
    out, err = process.communicate(timeout=300)
    assert process.returncode == 0, out + err
    return json.loads(out.strip().splitlines()[-1])


def stop(process: subprocess.Popen) -> int:
    process.send_signal(2)
    try:
        return process.wait(timeout=60)
    except subprocess.TimeoutExpired:
        process.kill()
        return process.wait()


@pytest.mark.parametrize("opt_in", [False, True], ids=["localhost_default", "subnet_opt_in"])
def test_vision_on_a_second_machine_only_with_the_explicit_opt_in(two_machines, tmp_path, opt_in):
    script = tmp_path / "probe.py"
    script.write_text(PROBE)
    env = {**os.environ, "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
    graphs = {}
    for side, nodes in (("robot", ROBOT_NODES), ("vision", VISION_NODES)):
        other = two_machines["vision" if side == "robot" else "robot"][1]
        network = ["--discovery-range", "SUBNET", "--static-peer", other] if opt_in else []
        graphs[side] = start(two_machines[side][0], [str(Path(sys.executable).parent / "eye-graph"), "sim", "--only",
                                                     *nodes, *network], tmp_path / f"{side}.log", env)
    try:
        if opt_in:
            probe_env = {**env, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "ROS_STATIC_PEERS": two_machines["robot"][1]}
            seen = probe_result(start_probe(two_machines["vision"][0], script, probe_env, VISION_NODES, ROBOT_NODES,
                                            90.0, "--saccade"))
            print(f"vision side: {seen}")
            assert seen["theirs"] == sorted(ROBOT_NODES) and seen["accepted"] == "true"
            assert seen["final_error_deg"] < 1.0
        else:
            # The probe opts in (SUBNET, the robot's address as a static peer), and so reaches the robot's nodes:
            # LOCALHOST only stops a node from looking for other machines, it still answers one that names its host
            # (ROS 2's discovery table). What is checked is that the graphs' own nodes never met: the planner, still
            # heard by the probe, never had the plant's eye state (discovery works both ways: had either of the two
            # found the other, they would have matched).
            probe_env = {**env, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "ROS_STATIC_PEERS": two_machines["robot"][1]}
            seen = probe_result(start_probe(two_machines["vision"][0], script, probe_env, VISION_NODES, ROBOT_NODES,
                                            UNSEEN_AFTER_S))
            print(f"vision side, the probe opted in: {seen}")
            assert seen["mine"] == sorted(VISION_NODES) and seen["theirs"] == sorted(ROBOT_NODES)
            assert seen["planner_status"] == "waiting for the eye state on eye/orientation"
    finally:
        codes = {side: stop(process) for side, process in graphs.items()}
    logs = {side: (tmp_path / f"{side}.log").read_text() for side in graphs}
    assert codes == {"robot": 0, "vision": 0}, logs
    assert f"discovery {'SUBNET' if opt_in else 'LOCALHOST'}" in logs["robot"]
