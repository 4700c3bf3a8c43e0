"""``eye-graph PROFILE``: run a profile's node graph without ``ros2 launch`` (see :mod:`eye_bringup.graph`).

``PROFILE`` is a shipped profile name (``sim``, ``hardware``) or a YAML file.
Every node runs as its own process; their logs are streamed with a ``[node]``
prefix. Ctrl-C or SIGTERM stops the graph in the profile's shutdown order (the
driver first, so torque goes off first). With ``--json`` the run's outcome
(or, with ``--dry-run``, the commands) is printed as one JSON object.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import signal
import sys

from eye_bringup.graph import GraphError, GraphRunner, load_profile, shipped_profiles


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="eye-graph", description=__doc__.splitlines()[0])
    parser.add_argument("profile", help=f"shipped profile ({', '.join(shipped_profiles())}) or a profile YAML file")
    parser.add_argument("--only", nargs="+", default=[], metavar="NODE", help="run only these nodes")
    parser.add_argument("--exclude", nargs="+", default=[], metavar="NODE", help="do not run these nodes")
    parser.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                        help="override a parameter (VALUE parsed as YAML), repeatable")
    parser.add_argument("--sim-time", action="store_true", help="run every node with use_sim_time (/clock)")
    parser.add_argument("--domain-id", type=int, default=None, metavar="ID",
                        help="ROS_DOMAIN_ID of every node (default: the environment's, else the profile's)")
    parser.add_argument("--discovery-range", choices=["LOCALHOST", "SUBNET"], default=None,
                        help="ROS_AUTOMATIC_DISCOVERY_RANGE (default: the profile's, LOCALHOST); SUBNET is the "
                             "opt-in for nodes on a second PC (README: the network must be trusted)")
    parser.add_argument("--static-peer", action="append", default=None, metavar="ADDRESS",
                        help="ROS_STATIC_PEERS entry (the other PC's address), repeatable")
    parser.add_argument("--real-time", action="store_true",
                        help="run a lockstep profile (sim) on the host's clock instead, for timing experiments")
    parser.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    parser.add_argument("--log-dir", default=None, help="also write each node's log to DIR/<node>.log")
    parser.add_argument("--sigint-timeout", type=float, default=10.0, metavar="S",
                        help="wait this long after SIGINT before SIGTERM (default 10)")
    parser.add_argument("--sigterm-timeout", type=float, default=5.0, metavar="S",
                        help="wait this long after SIGTERM before SIGKILL (default 5)")
    parser.add_argument("--dry-run", action="store_true", help="print the commands, start nothing")
    parser.add_argument("--json", action="store_true", help="print one JSON object with the outcome")
    return parser


def configured_profile(args):
    profile = load_profile(args.profile).select(args.only, args.exclude)
    for item in args.set:
        profile = profile.with_override(item)
    if args.real_time and args.sim_time:
        raise GraphError("--real-time and --sim-time exclude each other")
    if args.real_time:
        profile = profile.real_time()
    if args.sim_time:
        profile = dataclasses.replace(profile, use_sim_time=True)
    if args.discovery_range is not None:
        profile = profile.with_network(discovery_range=args.discovery_range)
    if args.static_peer is not None:
        profile = profile.with_network(static_peers=tuple(args.static_peer))
    return profile


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        profile = configured_profile(args)
        runner = GraphRunner(profile, log_dir=args.log_dir, sigint_timeout_s=args.sigint_timeout,
                             sigterm_timeout_s=args.sigterm_timeout, domain_id=args.domain_id,
                             sink=(lambda line: print(line, file=sys.stderr, flush=True)) if args.json else None)
    except GraphError as exc:
        print(f"eye-graph: {exc}", file=sys.stderr)
        return 2
    if args.dry_run:
        if args.json:
            print(json.dumps({"profile": profile.name, "commands": runner.commands, "environment": runner.environment,
                              "parameters": {n.name: profile.node_parameters(n) for n in profile.nodes if n.ros_args},
                              "stop_sequence": profile.stop_sequence()}))
        else:
            for spec in profile.nodes:
                shown = f"  # {profile.node_parameters(spec)}" if spec.ros_args else ""
                print(f"{spec.name}: {' '.join(runner.commands[spec.name])}{shown}")
            print(f"stop order: {', '.join(profile.stop_sequence())}")
        runner.stop()
        return 0

    def request_stop(signum, _frame):
        runner.log(f"{signal.Signals(signum).name} received")
        runner.stop_requested.set()

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    try:
        outcomes = runner.run(args.duration)
    except GraphError as exc:  # e.g. a node that never announced its value; the started ones are stopped
        print(f"eye-graph: {exc}", file=sys.stderr)
        return 2
    failed = sorted(n for n, o in outcomes.items() if o.crashes or o.returncode not in (0, None))
    if args.json:
        print(json.dumps({"profile": profile.name, "stop_sequence": profile.stop_sequence(), "failed": failed,
                          "nodes": {n: o.__dict__ for n, o in outcomes.items()}}))
    elif failed:
        print(f"eye-graph: nodes that failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
