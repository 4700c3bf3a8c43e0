"""spin_node: a Ctrl-C that lands in a busy callback ends the node with exit code 0, after its close."""

import signal
import subprocess
import sys
import textwrap
import time

import pytest

# A node that spends nearly all its time inside rclpy's message conversion (publishing 640x480
# images as fast as it can): the signal lands in C++ code, where a KeyboardInterrupt raised by
# rclpy's own handler would not be a clean exit.
BUSY_NODE = textwrap.dedent("""
    import sys
    from rclpy.node import Node
    from sensor_msgs.msg import Image
    from eye_description.node_main import spin_node

    class Busy(Node):
        def __init__(self):
            super().__init__("busy")
            self.publisher = self.create_publisher(Image, "busy/image", 1)
            self.image = Image(height=480, width=640, encoding="mono8", step=640, data=bytes(640 * 480))
            self.create_timer(0.0, self.publish)
            self.published = 0

        def publish(self):
            for _ in range(20):
                self.publisher.publish(self.image)
                self.published += 1
            if self.published == 20:
                print("busy", flush=True)

    def close(node):
        print(f"closed after {node.published} images", flush=True)

    def broken():
        raise ValueError("bad parameter 'rate': -1 is below 0")

    if sys.argv[1] == "busy":
        raise SystemExit(spin_node(Busy, name="busy", close=close))
    raise SystemExit(spin_node(broken, name="broken"))
""")


def _start(mode: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", BUSY_NODE, mode], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


@pytest.mark.dds
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_message_conversion_ends_the_node_cleanly(signum):
    for _ in range(3):
        process = _start("busy")
        assert process.stdout.readline().strip() == "busy"
        time.sleep(0.2)
        process.send_signal(signum)
        output, _ = process.communicate(timeout=20)
        assert process.returncode == 0, output
        assert "closed after" in output and "Traceback" not in output


def test_a_configuration_error_is_logged_by_name_and_exits_2():
    process = _start("broken")
    output, _ = process.communicate(timeout=20)
    assert process.returncode == 2
    assert "[FATAL]" in output and "[broken]" in output and "'rate': -1 is below 0" in output


def test_the_rate_log_logs_warnings_and_errors_of_one_activity_and_says_which(tmp_path):
    """A node whose rate goes from WARN to ERROR logs both (rclpy refuses one call site with two severities)."""
    import rclpy
    from eye_description.diagnostics import RATE_LOG_PERIOD_S, RateLog
    from eye_description.rate_monitor import ERROR, OK, WARN, RateReport

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("rate_log_test", context=context)
        log = RateLog(node)
        report = lambda level: RateReport("bus cycle", 200.0, {OK: 199.0, WARN: 150.0, ERROR: 50.0}[level], 0.005,
                                          0, 200, 1.0, level)
        assert log([report(OK)], 0.0) == (OK, "", report(OK).values())
        level, message, _ = log([report(WARN)], 1.0)
        assert level == WARN and message.startswith("bus cycle 150.0 Hz of 200 Hz (75 %)")
        assert log([report(ERROR)], 1.0 + RATE_LOG_PERIOD_S)[0] == ERROR
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
