"""``eye-bus``: the fake bus on a pty, a bus scan, and the cycle benchmark.

- ``eye-bus fake --pty [--ids 1 2 3 4 5 6] [--baud B] [--cable-tensions] [--link [PATH]] [--signal-faults ID]``
  serves emulated XM430-W210-R (factory settings) on a pseudo-terminal; with ``--cable-tensions`` the
  motors are loaded by the plant's ``eye/cable_tensions`` (over ROS, :mod:`.cable_load`), as the
  driver's in-process fake bus is, else they run unloaded. The pty path (with ``--link``: a stable
  symlink to it, like ``/dev/serial/by-id/...``, which survives an unplug) is the first line on
  stdout; events (watchdog trips, reboots, injected hardware errors) go to stderr as
  ``<CLOCK_MONOTONIC s> <message>``. With ``--signal-faults ID``, SIGUSR1 raises an overload on motor
  ID and SIGUSR2 unplugs the adapter, or plugs it back (fault injection from another process).
  Serves until SIGINT/SIGTERM.
- ``eye-bus scan --port P [--baud B ...] [--json]`` broadcast-pings at each baud rate
  and lists ID, model number and firmware version (``--port fake`` scans an
  in-process fake bus).
- ``eye-bus bench [--json]`` runs the driver's cycle (one Sync Write of goal
  positions + one Fast Sync Read of current, velocity and position, six motors)
  on the fake bus: ``cycle_hz`` against ``wire_limit_hz`` at 1 and 4 Mbps with
  wire timing emulated, and the software overhead per cycle with it off.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time

import dynamixel_sdk as sdk

from eye_description.frames import MUSCLES

from .control_table import BAUD_RATES_BPS
from .fake_bus import BITS_PER_BYTE, FakeBus, FakePortHandler, FaultInjection
from .port import FAKE_PORT, PortError, open_port

DEFAULT_IDS = (1, 2, 3, 4, 5, 6)


def _stderr_event(message: str) -> None:
    print(f"{time.monotonic():.6f} {message}", file=sys.stderr, flush=True)


def _fake(args: argparse.Namespace) -> int:
    from .pty_bridge import PtyBridge
    if not args.pty:
        print("eye-bus fake: only --pty is offered (the in-process fake is port 'fake' of the driver)",
              file=sys.stderr)
        return 2
    faults = FaultInjection(drop_reply=args.drop_rate, corrupt_reply=args.corrupt_rate, late_reply=args.late_rate,
                            late_reply_s=args.late_s, mute_ids=frozenset(args.mute), hardware_error=args.overload_rate,
                            seed=args.seed)
    bus = FakeBus(args.ids, baud_bps=args.baud, wire_timing=args.wire_timing, faults=faults,
                  event_log=_stderr_event)
    bus.log_goal_writes = args.log_goals
    bridge = PtyBridge(bus, link=args.link or None)
    cable_load = None
    if args.cable_tensions:
        from eye_description.description import load_description

        from .cable_load import CableLoadThread
        if len(args.joint_names) != len(args.ids):
            print(f"eye-bus fake: --joint-names needs one name per ID {list(args.ids)}", file=sys.stderr)
            return 2
        cable_load = CableLoadThread(bus, args.joint_names, load_description().cables.spindle_radius_m)

    def stop(signum, frame):
        bridge.stop()

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    if args.signal_faults is not None:
        from .control_table import HardwareError

        def overload(signum, frame):  # runs between two steps of the serving loop, in its thread
            bus.devices[args.signal_faults].raise_hardware_error(HardwareError.OVERLOAD)
            _stderr_event(f"ID {args.signal_faults}: overload raised (SIGUSR1)")

        def toggle_plug(signum, frame):
            (bridge.replug if bridge.unplugged else bridge.unplug)()
            _stderr_event(f"adapter {'unplugged' if bridge.unplugged else 'plugged back in'} (SIGUSR2)")

        signal.signal(signal.SIGUSR1, overload)
        signal.signal(signal.SIGUSR2, toggle_plug)
    print(bridge.link if args.link is not None else bridge.path, flush=True)
    _stderr_event(f"serving IDs {list(args.ids)} at {args.baud} bps on {bridge.path}"
                  f"{' with wire timing' if args.wire_timing else ''}")
    try:
        bridge.serve(args.duration)
    finally:
        bridge.close()
        if cable_load is not None:
            cable_load.close()
    return 0


def _scan(args: argparse.Namespace) -> int:
    found, problems = [], []
    for baud in args.baud:
        bus = FakeBus(DEFAULT_IDS, baud_bps=baud) if args.port == FAKE_PORT else None
        try:
            port = open_port(args.port, baud, fake_bus=bus, warn=lambda m: print(m, file=sys.stderr))
        except PortError as error:
            problems.append(str(error))
            continue
        try:
            devices, result = sdk.PacketHandler(2.0).broadcastPing(port)
        finally:
            port.closePort()
        for device_id, (model, firmware) in sorted(devices.items()):
            found.append({"id": device_id, "model_number": model, "firmware_version": firmware, "baud_bps": baud})
    report = {"port": args.port, "baud_bps": list(args.baud), "devices": found, "problems": problems}
    if args.json:
        print(json.dumps(report))
    else:
        for device in found:
            print(f"ID {device['id']:3d}  model {device['model_number']}  firmware {device['firmware_version']}"
                  f"  at {device['baud_bps']} bps")
        for problem in problems:
            print(problem, file=sys.stderr)
        if not found:
            print("no devices answered", file=sys.stderr)
    return 0 if found else 1


def bench_cycle(baud_bps: int, wire_timing: bool, cycles: int, ids=DEFAULT_IDS) -> dict:
    """Run ``cycles`` driver cycles on an in-process fake bus; rates and bytes per cycle.

    The fake's motors are not stepped (``step_motors=False``): on the robot the motors
    compute in their own firmware, so the host's rate is measured without the emulator's
    dynamics on the host's CPU. Status polling is off, as in the issue's wire-limit budget.
    """
    from .driver import DriverConfig, DynamixelDriver
    bus = FakeBus(ids, baud_bps=baud_bps, wire_timing=False, step_motors=False)
    port = FakePortHandler(bus)
    port.baudrate = baud_bps
    port.openPort()
    # The Hardware Error Status read (every 5 ms on the robot: 58 more bytes, 214 a cycle, a 467 Hz wire limit
    # at 1 Mbps) is status polling too, so it is off here.
    driver = DynamixelDriver(port, DriverConfig(ids=tuple(ids), joint_names=tuple(f"m{i}" for i in ids),
                                                status_period_cycles=0, hardware_error_period_s=math.inf))
    driver.bring_up()
    bus.wire_timing = wire_timing
    fake_time = _time_fake_bus(bus)
    for _ in range(20):  # warm up
        driver.cycle()
    bytes_before = bus.bytes_in + bus.bytes_out
    driver.cycle()
    nominal_bytes = bus.bytes_in + bus.bytes_out - bytes_before  # one clean cycle: the wire budget
    bytes_before = bus.bytes_in + bus.bytes_out
    fake_time[0] = 0.0
    start = time.perf_counter()
    for _ in range(cycles):
        driver.cycle()
    elapsed = time.perf_counter() - start
    bytes_per_cycle = (bus.bytes_in + bus.bytes_out - bytes_before) / cycles
    wire_s = nominal_bytes * BITS_PER_BYTE / baud_bps
    driver.shutdown()
    failures = sum(driver.counts[k] for k in ("rx_timeout", "rx_corrupt", "cycle_read_failed"))
    return {"baud_bps": baud_bps, "wire_timing": wire_timing, "cycles": cycles,
            "cycle_hz": cycles / elapsed, "cycle_us": elapsed / cycles * 1e6,
            "bytes_per_cycle_nominal": nominal_bytes, "bytes_per_cycle": bytes_per_cycle,
            "wire_limit_hz": 1.0 / wire_s,
            "fraction_of_wire_limit": (cycles / elapsed) * wire_s, "read_failures": failures,
            "fake_bus_us_per_cycle": fake_time[0] / cycles * 1e6}


def _time_fake_bus(bus: FakeBus) -> list[float]:
    """Accumulate the time spent inside the fake bus (the emulated devices' work, not the host's)."""
    total = [0.0]
    for name in ("write", "read", "available"):
        method = getattr(bus, name)

        def timed(*args, _method=method):
            start = time.perf_counter()
            try:
                return _method(*args)
            finally:
                total[0] += time.perf_counter() - start

        setattr(bus, name, timed)
    return total


def _bench(args: argparse.Namespace) -> int:
    runs = [bench_cycle(baud, True, args.cycles) for baud in (1_000_000, 4_000_000)]
    overhead = bench_cycle(1_000_000, False, args.cycles)
    report = {"wire_timing": {str(r["baud_bps"]): r for r in runs},
              "software_overhead_us_per_cycle": overhead["cycle_us"],
              "host_overhead_us_per_cycle": overhead["cycle_us"] - overhead["fake_bus_us_per_cycle"],
              "fake_bus_us_per_cycle": overhead["fake_bus_us_per_cycle"],
              "software_only_cycle_hz": overhead["cycle_hz"],
              "goal_fraction_of_wire_limit": 0.8,
              "meets_goal": all(r["fraction_of_wire_limit"] >= 0.8 for r in runs)}
    if args.json:
        print(json.dumps(report))
    else:
        for r in runs:
            print(f"{r['baud_bps'] / 1e6:.0f} Mbps: {r['cycle_hz']:.0f} Hz of a {r['wire_limit_hz']:.0f} Hz wire limit "
                  f"({100 * r['fraction_of_wire_limit']:.0f} %), {r['bytes_per_cycle_nominal']} bytes per cycle, "
                  f"{r['read_failures']} read failures")
        print(f"software overhead (wire timing off): {overhead['cycle_us']:.0f} us per cycle, of which "
              f"{overhead['fake_bus_us_per_cycle']:.0f} us in the emulated devices, "
              f"{report['host_overhead_us_per_cycle']:.0f} us on the host (driver + dynamixel_sdk)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="eye-bus", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    fake = sub.add_parser("fake", help="serve emulated XM430-W210-R on a pty")
    fake.add_argument("--pty", action="store_true", help="expose the bus as a pseudo-terminal")
    fake.add_argument("--ids", type=int, nargs="+", default=list(DEFAULT_IDS))
    fake.add_argument("--baud", type=int, default=57600, help="bit rate (factory default 57600)")
    fake.add_argument("--wire-timing", action="store_true", help="deliver bytes at the baud rate's pace")
    fake.add_argument("--drop-rate", type=float, default=0.0, help="probability a reply is lost")
    fake.add_argument("--corrupt-rate", type=float, default=0.0, help="probability a reply has a flipped bit")
    fake.add_argument("--late-rate", type=float, default=0.0, help="probability a reply comes --late-s late")
    fake.add_argument("--late-s", type=float, default=0.05, help="how late a late reply is, s")
    fake.add_argument("--mute", type=int, nargs="*", default=[], help="IDs that never answer")
    fake.add_argument("--overload-rate", type=float, default=0.0,
                      help="probability per motor and Sync Write of an overload hardware error")
    fake.add_argument("--log-goals", action="store_true",
                      help="log every Sync Write of Goal Position with its CLOCK_MONOTONIC arrival time")
    fake.add_argument("--cable-tensions", action="store_true",
                      help="load the motors with the plant's eye/cable_tensions (tension x spindle radius)")
    fake.add_argument("--joint-names", nargs="+", default=list(MUSCLES),
                      help="the cable of each ID, in --ids order (default MR LR SR IR SO IO)")
    fake.add_argument("--seed", type=int, default=0)
    fake.add_argument("--link", nargs="?", const="", default=None, metavar="PATH",
                      help="print (and serve behind) a stable symlink to the pty, which survives an unplug; at "
                           "PATH if given (e.g. for ros2 launch, which cannot read the printed path)")
    fake.add_argument("--signal-faults", type=int, default=None, metavar="ID",
                      help="SIGUSR1 raises an overload on motor ID; SIGUSR2 unplugs or replugs the adapter")
    fake.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    fake.set_defaults(run=_fake)
    scan = sub.add_parser("scan", help="broadcast-ping a bus and list what answers")
    scan.add_argument("--port", required=True, help="serial device, pty path or 'fake'")
    scan.add_argument("--baud", type=int, nargs="+", default=[57600, 1_000_000],
                      choices=sorted(BAUD_RATES_BPS.values()), metavar="B")
    scan.add_argument("--json", action="store_true")
    scan.set_defaults(run=_scan)
    bench = sub.add_parser("bench", help="cycle rate against the wire limit on the fake bus")
    bench.add_argument("--cycles", type=int, default=2000)
    bench.add_argument("--json", action="store_true")
    bench.set_defaults(run=_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
