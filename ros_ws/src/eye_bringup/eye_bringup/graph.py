"""Graph runner core (no rclpy): run a profile's nodes, each as its own process, and stop them in order.

A **profile** (YAML, shipped ones in ``eye_bringup/profiles/``) lists nodes::

    profile: sim
    description: ...
    use_sim_time: false            # given to every node as the use_sim_time parameter
    clock_node: plant_sim          # optional: under use_sim_time, this node publishes /clock
    lockstep: true                 # optional: the graph runs on the clock node's lockstep time
    frame_consumers:               # optional, with lockstep: nodes the clock node's camera frames wait for
      torsion_estimator: eye/vision/frame_done
    shutdown_order: [dynamixel_driver]   # stopped first, in this order; then the rest, last started first
    nodes:
      - name: dynamixel_driver     # ROS node name (-r __node:=...)
        package: eye_dynamixel_driver
        executable: dynamixel_driver
        namespace: ""              # optional
        parameters: {port: fake}   # written to a --params-file under /** (any node name)
        remappings: {eye_camera/image_raw: /camera/image_raw}   # optional
        respawn: true              # restart after a crash (optional): never after a clean exit (code 0)
        respawn_delay_s: 1.0
        respawn_max_per_minute: 3  # then give up, loudly
        cpus: [1]                  # optional: pin the process to these CPUs (those the machine has)
      - name: fake_bus             # a plain program (not a ROS node): no --ros-args
        package: eye_dynamixel_driver
        executable: eye-bus
        arguments: [fake, --pty]   # command-line arguments (before --ros-args for nodes)
        ros_args: false
        announces: bus_port        # its first output line becomes ${bus_port} for later nodes

A node's string parameters and arguments may use ``${name}`` for a value announced
by a node started before it (e.g. the pty path the fake bus prints); the runner
waits up to ``ready_timeout_s`` for that first line. An announcing node cannot
respawn (the nodes that use its value would not follow a new one).

Executables are resolved like ``ros2 run``: the package must declare the
executable (a console script of the installed Python distribution, in the
interpreter's script directory), or, on a ROS install, ``<prefix>/lib/<package>/<executable>``
under ``AMENT_PREFIX_PATH``.

**Why a process per node** (and not one process with a multi-threaded executor):
crash isolation. A node that dies (the crash-recovery test kills the driver with
SIGKILL) takes only itself down; the others keep running, report the loss, and
the runner can respawn it. Each node keeps its own GIL, so the 1 kHz driver and
plant loops do not compete with image processing for one interpreter; each can
be stopped individually, which is what makes an ordered shutdown possible
(driver first, so torque goes off while the rest of the graph still runs); and
the graph is exactly what ``ros2 launch`` would start, with the same
executables and parameters. The cost is a few extra interpreters' memory and
DDS participants, negligible here.

**CPU affinity** (``cpus``): a node's process is pinned to the listed CPUs that the runner may use
(on a machine with one, nothing is pinned). The sim profile puts the plant and the driver on CPUs
0 and 1: in lockstep they answer each other on every tick, and the kernel, waking each on the
other's core, would run them one after the other (the eye_bringup README gives the measurement).

**Lockstep** (``lockstep: true``; the sim profile): every node gets ``lockstep: true`` and
``use_sim_time: true``, except the clock node, which gets ``lockstep: true`` and owns ``/clock``
(``plant_sim``: it then steps only when its inputs have arrived, :mod:`eye_plant_sim.lockstep`),
with ``lockstep_frame_consumers`` listing the ``frame_consumers`` topics of the nodes present.
``eye-graph sim --real-time`` (:meth:`Profile.real_time`) turns it off for timing experiments.

**Shutdown** of each node, one after another in the shutdown order: SIGINT
(as Ctrl-C; the node's clean path), then SIGTERM after ``sigint_timeout_s``,
then SIGKILL after ``sigterm_timeout_s``. Nodes run in their own sessions so a
terminal's Ctrl-C reaches only the runner, which then applies this order.
"""

from __future__ import annotations

import dataclasses
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from importlib import metadata, resources
from pathlib import Path
from typing import TextIO

import yaml


class GraphError(ValueError):
    """A profile or node specification is invalid; the message names the field."""


@dataclasses.dataclass(frozen=True)
class NodeSpec:
    name: str
    package: str
    executable: str
    namespace: str = ""
    parameters: dict = dataclasses.field(default_factory=dict)
    remappings: dict = dataclasses.field(default_factory=dict)
    respawn: bool = False
    respawn_delay_s: float = 1.0
    respawn_max_per_minute: int = 3
    arguments: tuple = ()
    ros_args: bool = True
    announces: str = ""
    #: How ``ros2 launch``, which cannot read a program's output, tells it where to put what it announces:
    #: the option is passed with the value the launch chose (e.g. ``--link PATH``).
    announce_option: str = ""
    ready_timeout_s: float = 30.0
    cpus: tuple[int, ...] = ()

    def references(self) -> set[str]:
        """The ``${name}`` variables this node's parameters and arguments use."""
        return set(_VARIABLE.findall(yaml.safe_dump([self.parameters, list(self.arguments)])))


_VARIABLE = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}")

RESPAWN_WINDOW_S = 60.0


def respawn_decision(name: str, returncode: int, respawns_s: Sequence[float], now_s: float,
                     max_per_minute: int) -> tuple[bool, str]:
    """Whether a node with ``respawn`` set is started again after it exited with ``returncode``, and why.

    The one respawn policy of the graph runner and the launch files: only after a crash (a non-zero exit
    code or a signal, e.g. a segfault or the OOM killer's SIGKILL), never after a clean stop (exit 0: the
    nodes exit 0 on SIGINT and SIGTERM, so an operator's stop is final); at most ``max_per_minute``
    respawns within any :data:`RESPAWN_WINDOW_S` (``respawns_s``: the times of the earlier ones), then give up.
    """
    how = f"signal {signal.Signals(-returncode).name}" if returncode < 0 else f"code {returncode}"
    if returncode == 0:
        return False, f"{name} exited cleanly (code 0): not respawned"
    recent = [t for t in respawns_s if now_s - t < RESPAWN_WINDOW_S]
    if len(recent) >= max_per_minute:
        return False, (f"GIVING UP on {name}: it crashed ({how}) after {len(recent)} respawns within "
                       f"{RESPAWN_WINDOW_S:g} s; not respawning it again (fix the cause, then restart the graph)")
    return True, f"{name} crashed ({how}); respawn {len(recent) + 1} of at most {max_per_minute} a minute"


def substitute(value, variables: dict[str, str], where: str):
    """``value`` with ``${name}`` replaced in every string (recursively); GraphError for an unknown name."""
    if isinstance(value, str):
        def replace(match):
            if match.group(1) not in variables:
                raise GraphError(f"{where}: ${{{match.group(1)}}} has not been announced")
            return variables[match.group(1)]
        return _VARIABLE.sub(replace, value)
    if isinstance(value, dict):
        return {k: substitute(v, variables, where) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [substitute(v, variables, where) for v in value]
    return value


DISCOVERY_RANGES = ("LOCALHOST", "SUBNET", "OFF", "SYSTEM_DEFAULT")


@dataclasses.dataclass(frozen=True)
class NetworkSpec:
    """Who the graph's DDS participants may find: the ``network`` section of a profile.

    ``domain_id`` (``ROS_DOMAIN_ID``): the profile's; a ``ROS_DOMAIN_ID`` already in the environment wins
    (a lab's or a test session's choice), ``eye-graph --domain-id`` over both. ``discovery_range``
    (``ROS_AUTOMATIC_DISCOVERY_RANGE``): ``LOCALHOST`` by default, so that nothing off this machine can see
    or command the robot; ``SUBNET`` is the explicit opt-in for a second PC (vision on another machine),
    with ``static_peers`` (``ROS_STATIC_PEERS``, addresses) where multicast does not reach it. The profile's
    peers replace any ``ROS_STATIC_PEERS`` of the environment (the profile says who may find the robot); the
    runner says so when they differ. This DDS build has no security plugins (README): the network it is
    opened to must be trusted.
    """

    domain_id: int = 0
    discovery_range: str = "LOCALHOST"
    static_peers: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not 0 <= self.domain_id <= 232:
            raise GraphError(f"network.domain_id: {self.domain_id} is outside 0..232")
        if self.discovery_range not in DISCOVERY_RANGES:
            raise GraphError(f"network.discovery_range: {self.discovery_range!r} is not one of {list(DISCOVERY_RANGES)}")

    def environment(self, base: dict[str, str] | None = None, domain_id: int | None = None) -> dict[str, str]:
        """The variables every node of the graph gets (``base``: the environment whose ROS_DOMAIN_ID wins over
        the profile's; ``domain_id``: an explicit choice, which wins over both)."""
        base = os.environ if base is None else base
        if domain_id is not None:
            NetworkSpec(domain_id=domain_id)  # checks the range
        chosen = str(domain_id) if domain_id is not None else base.get("ROS_DOMAIN_ID") or str(self.domain_id)
        env = {"ROS_DOMAIN_ID": chosen,
               "ROS_AUTOMATIC_DISCOVERY_RANGE": self.discovery_range}
        env["ROS_STATIC_PEERS"] = ";".join(self.static_peers)
        return env


@dataclasses.dataclass(frozen=True)
class Profile:
    name: str
    nodes: tuple[NodeSpec, ...]
    shutdown_order: tuple[str, ...] = ()
    use_sim_time: bool = False
    description: str = ""
    clock_node: str = ""
    network: NetworkSpec = NetworkSpec()
    lockstep: bool = False
    frame_consumers: dict = dataclasses.field(default_factory=dict)

    def node(self, name: str) -> NodeSpec:
        for spec in self.nodes:
            if spec.name == name:
                return spec
        raise GraphError(f"profile {self.name}: no node named {name!r} (it has {[n.name for n in self.nodes]})")

    def stop_sequence(self) -> list[str]:
        """Node names in stopping order: ``shutdown_order`` first, then the rest, last started first."""
        rest = [n.name for n in reversed(self.nodes) if n.name not in self.shutdown_order]
        return [n for n in self.shutdown_order if any(s.name == n for s in self.nodes)] + rest

    def node_parameters(self, spec: NodeSpec) -> dict:
        """The node's parameters with the profile's ``use_sim_time`` and ``lockstep``.

        Under simulated time the ``clock_node`` runs on its own (wall) time and is asked to
        publish ``/clock``: in lockstep with ``lockstep`` (``plant_sim``), otherwise with
        ``publish_clock`` (``player``); every other node follows ``/clock``. In lockstep the
        clock node's frames wait for the ``frame_consumers`` present in the profile.
        """
        if self.lockstep:
            if spec.name != self.clock_node:
                return {**spec.parameters, "use_sim_time": True, "lockstep": True}
            present = {n.name for n in self.nodes}
            consumers = [topic for name, topic in self.frame_consumers.items() if name in present]
            return {"lockstep_frame_consumers": consumers, **spec.parameters, "use_sim_time": False, "lockstep": True}
        if self.use_sim_time and spec.name == self.clock_node:
            return {**spec.parameters, "use_sim_time": False, "publish_clock": True}
        return {**spec.parameters, "use_sim_time": self.use_sim_time}

    def real_time(self) -> Profile:
        """This profile with lockstep and simulated time off: every node on the host's clock."""
        return dataclasses.replace(self, lockstep=False, use_sim_time=False)

    def select(self, only: Sequence[str] = (), exclude: Sequence[str] = ()) -> Profile:
        """This profile restricted to ``only`` (if given) and without ``exclude``."""
        for name in [*only, *exclude]:
            self.node(name)
        nodes = tuple(n for n in self.nodes if (not only or n.name in only) and n.name not in exclude)
        kept = {n.name for n in nodes}
        clock_node = self.clock_node if self.clock_node in kept else ""
        return dataclasses.replace(self, nodes=nodes, shutdown_order=tuple(n for n in self.shutdown_order if n in kept),
                                   clock_node=clock_node, lockstep=self.lockstep and bool(clock_node),
                                   use_sim_time=self.use_sim_time and bool(clock_node))

    def with_network(self, **changes) -> Profile:
        """This profile with ``network`` fields changed (``domain_id``, ``discovery_range``, ``static_peers``)."""
        return dataclasses.replace(self, network=dataclasses.replace(self.network, **changes))

    def with_cpus(self, node: str, cpus: tuple[int, ...]) -> Profile:
        """This profile with ``node`` pinned to ``cpus`` (:class:`NodeSpec`)."""
        changed = dataclasses.replace(self.node(node), cpus=tuple(cpus))
        return dataclasses.replace(self, nodes=tuple(changed if n.name == node else n for n in self.nodes))

    def with_parameter(self, node: str, name: str, value) -> Profile:
        spec = self.node(node)
        changed = dataclasses.replace(spec, parameters={**spec.parameters, name: value})
        return dataclasses.replace(self, nodes=tuple(changed if n.name == node else n for n in self.nodes))

    def with_override(self, item: str) -> Profile:
        """This profile with one ``NODE.PARAM=VALUE`` override (VALUE parsed as YAML), as ``eye-graph --set`` and
        the launch files' ``set`` argument give it."""
        target, sep, value = item.partition("=")
        node, dot, name = target.partition(".")
        if not sep or not dot or not node or not name:
            raise GraphError(f"a parameter override is NODE.PARAM=VALUE, got {item!r}")
        return self.with_parameter(node, name, yaml.safe_load(value))


def _field(mapping: dict, key: str, kind, where: str, default=dataclasses.MISSING):
    if key not in mapping:
        if default is dataclasses.MISSING:
            raise GraphError(f"{where}.{key}: missing")
        return default
    value = mapping[key]
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
        raise GraphError(f"{where}.{key}: expected {kind.__name__}, got {type(value).__name__} {value!r}")
    return value


def parse_profile(document: dict, source: str = "profile") -> Profile:
    """A :class:`Profile` from a parsed YAML mapping; GraphError names the bad field."""
    if not isinstance(document, dict):
        raise GraphError(f"{source}: expected a mapping at the top level")
    name = _field(document, "profile", str, source)
    raw_nodes = _field(document, "nodes", list, source)
    nodes = []
    for i, raw in enumerate(raw_nodes):
        where = f"{source}.nodes[{i}]"
        if not isinstance(raw, dict):
            raise GraphError(f"{where}: expected a mapping")
        if unknown := set(raw) - {f.name for f in dataclasses.fields(NodeSpec)}:
            raise GraphError(f"{where}: unknown keys {sorted(unknown)}")
        remappings = _field(raw, "remappings", dict, where, {})
        spec = NodeSpec(name=_field(raw, "name", str, where), package=_field(raw, "package", str, where),
                        executable=_field(raw, "executable", str, where),
                        namespace=_field(raw, "namespace", str, where, ""),
                        parameters=_field(raw, "parameters", dict, where, {}),
                        remappings={str(k): str(v) for k, v in remappings.items()},
                        respawn=_field(raw, "respawn", bool, where, False),
                        respawn_delay_s=_field(raw, "respawn_delay_s", float, where, 1.0),
                        respawn_max_per_minute=_field(raw, "respawn_max_per_minute", int, where, 3),
                        arguments=tuple(str(a) for a in _field(raw, "arguments", list, where, [])),
                        ros_args=_field(raw, "ros_args", bool, where, True),
                        announces=_field(raw, "announces", str, where, ""),
                        announce_option=_field(raw, "announce_option", str, where, ""),
                        ready_timeout_s=_field(raw, "ready_timeout_s", float, where, 30.0),
                        cpus=tuple(_field(raw, "cpus", list, where, [])))
        if not all(isinstance(cpu, int) and not isinstance(cpu, bool) and cpu >= 0 for cpu in spec.cpus):
            raise GraphError(f"{where}.cpus: expected CPU numbers (integers >= 0), got {list(spec.cpus)}")
        if spec.respawn_delay_s < 0:
            raise GraphError(f"{where}.respawn_delay_s: must be >= 0")
        if spec.respawn_max_per_minute < 1:
            raise GraphError(f"{where}.respawn_max_per_minute: must be >= 1")
        if not spec.ros_args and (spec.parameters or spec.remappings or spec.namespace):
            raise GraphError(f"{where}: a program without ros_args takes no parameters, remappings or namespace")
        if spec.announce_option and not spec.announces:
            raise GraphError(f"{where}.announce_option: the node announces nothing")
        if spec.announces and spec.respawn:
            raise GraphError(f"{where}: a node that announces {spec.announces!r} cannot respawn")
        announced = {n.announces for n in nodes if n.announces}
        if missing := spec.references() - announced:
            raise GraphError(f"{where}: uses {sorted(missing)}, not announced by an earlier node")
        nodes.append(spec)
    names = [n.name for n in nodes]
    if duplicates := sorted({n for n in names if names.count(n) > 1}):
        raise GraphError(f"{source}.nodes: duplicate node names {duplicates}")
    order = _field(document, "shutdown_order", list, source, [])
    if unknown := [n for n in order if n not in names]:
        raise GraphError(f"{source}.shutdown_order: unknown nodes {unknown}")
    clock_node = _field(document, "clock_node", str, source, "")
    if clock_node and clock_node not in names:
        raise GraphError(f"{source}.clock_node: unknown node {clock_node!r}")
    raw_network = _field(document, "network", dict, source, {})
    if unknown := set(raw_network) - {f.name for f in dataclasses.fields(NetworkSpec)}:
        raise GraphError(f"{source}.network: unknown keys {sorted(unknown)}")
    network = NetworkSpec(domain_id=_field(raw_network, "domain_id", int, f"{source}.network", 0),
                          discovery_range=_field(raw_network, "discovery_range", str, f"{source}.network", "LOCALHOST"),
                          static_peers=tuple(str(p) for p in _field(raw_network, "static_peers", list,
                                                                     f"{source}.network", [])))
    lockstep = _field(document, "lockstep", bool, source, False)
    if lockstep and not clock_node:
        raise GraphError(f"{source}.lockstep: needs a clock_node, whose time the graph runs on")
    consumers = _field(document, "frame_consumers", dict, source, {})
    if unknown := sorted(set(consumers) - set(names)):
        raise GraphError(f"{source}.frame_consumers: unknown nodes {unknown}")
    if bad := [k for k, v in consumers.items() if not isinstance(v, str) or not v]:
        raise GraphError(f"{source}.frame_consumers: {bad} need a topic name")
    return Profile(name=name, nodes=tuple(nodes), shutdown_order=tuple(order),
                   use_sim_time=_field(document, "use_sim_time", bool, source, False) or lockstep,
                   description=_field(document, "description", str, source, ""), clock_node=clock_node,
                   network=network, lockstep=lockstep, frame_consumers=dict(consumers))


def shipped_profiles() -> list[str]:
    """Names of the profiles shipped in ``eye_bringup/profiles``."""
    return sorted(p.name[:-5] for p in resources.files("eye_bringup").joinpath("profiles").iterdir()
                  if p.name.endswith(".yaml"))


def load_profile(name_or_path: str | Path) -> Profile:
    """A shipped profile by name (``sim``, ``hardware``) or a profile YAML file by path."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        if not path.is_file():
            raise GraphError(f"profile file {path} does not exist")
        text, source = path.read_text(), str(path)
    else:
        entry = resources.files("eye_bringup").joinpath("profiles", f"{name_or_path}.yaml")
        if not entry.is_file():
            raise GraphError(f"no shipped profile {name_or_path!r} (there are {shipped_profiles()})")
        text, source = entry.read_text(), f"{name_or_path}.yaml"
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise GraphError(f"{source}: not valid YAML: {exc}") from exc
    return parse_profile(document, source)


def resolve_executable(package: str, executable: str) -> Path:
    """The program ``ros2 run package executable`` would start (see module doc); GraphError if none."""
    try:
        distribution = metadata.distribution(package)
    except metadata.PackageNotFoundError:
        distribution = None
    if distribution is not None:
        scripts = {ep.name for ep in distribution.entry_points if ep.group == "console_scripts"}
        candidate = Path(sys.executable).parent / executable
        if executable in scripts and candidate.is_file():
            return candidate
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        candidate = Path(prefix) / "lib" / package / executable
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    declared = sorted(ep.name for ep in distribution.entry_points if ep.group == "console_scripts") \
        if distribution is not None else None
    raise GraphError(f"package {package} has no executable {executable!r}"
                     + (f" (it declares {declared})" if declared is not None else " (package not installed)"))


def node_command(spec: NodeSpec, params_file: Path) -> list[str]:
    """The command line that starts ``spec`` with its parameters file, name, namespace and remappings."""
    program = [str(resolve_executable(spec.package, spec.executable)), *spec.arguments]
    if not spec.ros_args:
        return program
    command = [*program, "--ros-args", "-r", f"__node:={spec.name}", "--params-file", str(params_file)]
    if spec.namespace:
        command += ["-r", f"__ns:={spec.namespace if spec.namespace.startswith('/') else '/' + spec.namespace}"]
    for source, target in spec.remappings.items():
        command += ["-r", f"{source}:={target}"]
    return command


@dataclasses.dataclass
class NodeOutcome:
    """How a node ended: its exit code and the signal that stopped it (None if it exited by itself)."""

    name: str
    returncode: int | None = None
    stopped_by: str | None = None
    restarts: int = 0
    crashes: list[int] = dataclasses.field(default_factory=list)
    respawn_times_s: list[float] = dataclasses.field(default_factory=list)
    gave_up: bool = False


class _Running:
    def __init__(self, spec: NodeSpec, command: list[str], sink: Callable[[str], None], log_dir: Path | None,
                 environment: dict[str, str]):
        self.spec = spec
        self.command = command
        self._sink = sink
        self._log = open(log_dir / f"{spec.name}.log", "a") if log_dir else None
        self.process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                        stdin=subprocess.DEVNULL, start_new_session=True,
                                        env={**os.environ, **environment, "PYTHONUNBUFFERED": "1"})
        self.first_line: str | None = None
        self.first_line_ready = threading.Event()
        self._reader = threading.Thread(target=self._stream, name=f"log-{spec.name}", daemon=True)
        self._reader.start()

    def _stream(self) -> None:
        for raw in self.process.stdout:
            line = raw.decode(errors="replace").rstrip("\n")
            if self.first_line is None:
                self.first_line = line.strip()
                self.first_line_ready.set()
            self._sink(f"[{self.spec.name}] {line}")
            if self._log:
                self._log.write(line + "\n")
                self._log.flush()
        self.first_line_ready.set()  # end of output: nothing more will come

    def finish(self) -> None:
        self._reader.join(timeout=5)
        if self._log:
            self._log.close()


class GraphRunner:
    """Runs a :class:`Profile`: start all, watch (report exits, respawn), stop in order (module doc)."""

    def __init__(self, profile: Profile, *, sink: Callable[[str], None] | None = None,
                 log_dir: str | Path | None = None, sigint_timeout_s: float = 10.0, sigterm_timeout_s: float = 5.0,
                 domain_id: int | None = None):
        self.profile = profile
        self._sink_lock = threading.Lock()
        self._sink = sink or self._print
        self.log_dir = Path(log_dir) if log_dir else None
        self.sigint_timeout_s = sigint_timeout_s
        self.sigterm_timeout_s = sigterm_timeout_s
        self._params_dir = tempfile.TemporaryDirectory(prefix=f"eye_graph_{profile.name}_")
        self.running: dict[str, _Running] = {}
        self.outcomes = {n.name: NodeOutcome(n.name) for n in profile.nodes}
        self._respawn_at: dict[str, float] = {}
        self.stop_requested = threading.Event()
        #: values announced by nodes (``announces``), substituted into later nodes' ``${name}``
        self.variables: dict[str, str] = {}
        self.commands = {spec.name: node_command(spec, self._write_params(spec)) for spec in profile.nodes}
        #: the DDS environment of every node (:class:`NetworkSpec`)
        self.environment = profile.network.environment(domain_id=domain_id)

    def _print(self, line: str, stream: TextIO | None = None) -> None:
        with self._sink_lock:
            print(line, file=stream or sys.stdout, flush=True)

    def log(self, message: str) -> None:
        self._sink(f"[eye-graph] {message}")

    def _write_params(self, spec: NodeSpec) -> Path:
        path = Path(self._params_dir.name) / f"{spec.name}.yaml"
        parameters = substitute(self.profile.node_parameters(spec), self.variables, f"node {spec.name}") \
            if self.variables else self.profile.node_parameters(spec)
        path.write_text(yaml.safe_dump({"/**": {"ros__parameters": parameters}}))
        return path

    def start(self) -> None:
        """Start every node, in profile order."""
        if self.log_dir:
            self.log_dir.mkdir(parents=True, exist_ok=True)
        env = self.environment
        self.log(f"profile {self.profile.name}: starting {len(self.profile.nodes)} nodes on ROS_DOMAIN_ID "
                 f"{env['ROS_DOMAIN_ID']}, discovery {env['ROS_AUTOMATIC_DISCOVERY_RANGE']}"
                 + (f", static peers {env['ROS_STATIC_PEERS']}" if env["ROS_STATIC_PEERS"] else ""))
        inherited = os.environ.get("ROS_STATIC_PEERS", "")
        if inherited and inherited != env["ROS_STATIC_PEERS"]:
            self.log(f"ROS_STATIC_PEERS {inherited!r} of the environment is not used: the profile's network "
                     f"section lists the peers ({env['ROS_STATIC_PEERS'] or 'none'})")
        for spec in self.profile.nodes:
            self._start(spec)

    def _start(self, spec: NodeSpec) -> None:
        if spec.references():
            self.commands[spec.name] = substitute(node_command(spec, self._write_params(spec)), self.variables,
                                                  f"node {spec.name}")
        node = self.running[spec.name] = _Running(spec, self.commands[spec.name], self._sink, self.log_dir,
                                                  self.environment)
        pinned = set(spec.cpus) & os.sched_getaffinity(0)
        if pinned and len(os.sched_getaffinity(0)) > 1:
            os.sched_setaffinity(node.process.pid, pinned)
        self.log(f"started {spec.name} ({spec.package}/{spec.executable}, pid {node.process.pid})")
        if spec.announces:
            if not node.first_line_ready.wait(spec.ready_timeout_s) or not node.first_line:
                self.stop()
                raise GraphError(f"{spec.name} did not announce {spec.announces} within {spec.ready_timeout_s:g} s")
            self.variables[spec.announces] = node.first_line
            self.log(f"{spec.name} announced {spec.announces} = {node.first_line}")

    def poll(self) -> None:
        """Report nodes that exited on their own and respawn those that should be."""
        now = time.monotonic()
        for name, node in list(self.running.items()):
            code = node.process.poll()
            if code is None:
                continue
            node.finish()
            del self.running[name]
            outcome = self.outcomes[name]
            outcome.returncode = code
            how = f"signal {signal.Signals(-code).name}" if code < 0 else f"code {code}"
            if code != 0:
                outcome.crashes.append(code)
            if node.spec.respawn and not self.stop_requested.is_set():
                again, why = respawn_decision(name, code, outcome.respawn_times_s, now, node.spec.respawn_max_per_minute)
                if again:
                    self._respawn_at[name] = now + node.spec.respawn_delay_s
                    outcome.respawn_times_s.append(now)
                    self.log(f"{name} exited ({how}); the other nodes keep running; respawning in "
                             f"{node.spec.respawn_delay_s:g} s")
                else:
                    outcome.gave_up = code != 0
                    self.log(f"{name} exited ({how}); the other nodes keep running; {why}")
            else:
                self.log(f"{name} exited ({how}); the other nodes keep running")
        for name, when in list(self._respawn_at.items()):
            if now >= when and not self.stop_requested.is_set():
                del self._respawn_at[name]
                self.outcomes[name].restarts += 1
                self._start(self.profile.node(name))

    def alive(self) -> list[str]:
        return [n for n, r in self.running.items() if r.process.poll() is None]

    def cpu_seconds(self) -> dict[str, float]:
        """CPU time (user + system, s) each running node has used so far (Linux ``/proc``)."""
        ticks = os.sysconf("SC_CLK_TCK")
        used = {}
        for name, node in self.running.items():
            try:
                fields = Path(f"/proc/{node.process.pid}/stat").read_text().rpartition(")")[2].split()
            except OSError:
                continue  # it has just exited
            used[name] = (int(fields[11]) + int(fields[12])) / ticks  # utime, stime: fields 14 and 15 of stat(5)
        return used

    def _stop_one(self, name: str) -> None:
        node = self.running.pop(name, None)
        if node is None:
            return
        outcome = self.outcomes[name]
        for sig, timeout in ((signal.SIGINT, self.sigint_timeout_s), (signal.SIGTERM, self.sigterm_timeout_s),
                             (signal.SIGKILL, None)):
            if node.process.poll() is not None:
                break
            node.process.send_signal(sig)
            outcome.stopped_by = sig.name
            try:
                node.process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.log(f"{name} still running {timeout:g} s after {sig.name}")
        outcome.returncode = node.process.wait()
        node.finish()
        self.log(f"stopped {name} ({outcome.stopped_by or 'had exited'}, exit code {outcome.returncode})")

    def stop(self) -> dict[str, NodeOutcome]:
        """Stop every node in :meth:`Profile.stop_sequence`, each SIGINT → SIGTERM → SIGKILL."""
        self.stop_requested.set()
        self._respawn_at.clear()
        if self.running:
            self.log(f"shutting down in order: {', '.join(n for n in self.profile.stop_sequence() if n in self.running)}")
        for name in self.profile.stop_sequence():
            self._stop_one(name)
        self._params_dir.cleanup()
        return self.outcomes

    def __enter__(self) -> GraphRunner:
        """``with GraphRunner(profile) as graph:`` starts the graph and stops it in order on the way out."""
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def run(self, duration_s: float | None = None, period_s: float = 0.1) -> dict[str, NodeOutcome]:
        """Start, watch until :attr:`stop_requested` (or ``duration_s``), then stop in order."""
        self.start()
        deadline = None if duration_s is None else time.monotonic() + duration_s
        try:
            while not self.stop_requested.wait(period_s):
                self.poll()
                if deadline is not None and time.monotonic() >= deadline:
                    break
        finally:
            outcomes = self.stop()
        return outcomes
