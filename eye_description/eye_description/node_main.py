"""The one ``main()`` loop of the project's nodes: spin until Ctrl-C, SIGTERM or an external shutdown.

This is shell, not core: it is the only module of eye_description that imports rclpy, and no core
module imports it.

rclpy's own signal handler raises KeyboardInterrupt wherever the main thread happens to be. Inside
rclpy's C++ message conversion that surfaces as a RuntimeError, or as an RCLError when the context
is shut down between two waits of the executor, and the node exits 1 on an ordinary Ctrl-C. So
:func:`spin_node` turns rclpy's handler off and lets SIGINT and SIGTERM only set a flag, which the
spin loop checks between callbacks: a callback in progress (a bus transaction, a publish, a bag
write) always completes, then ``close`` runs, and a second Ctrl-C cannot cut that short either.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from typing import TypeVar

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

NodeT = TypeVar("NodeT", bound=Node)

#: Exit code of a node that could not start or run with what it was given (a bad parameter, a
#: missing port, an unreadable bag): the error is logged as FATAL, naming what is wrong.
EXIT_BAD_CONFIGURATION = 2


def spin_node(make_node: Callable[[], NodeT], *, name: str, args: list[str] | None = None,
              fatal_errors: tuple[type[Exception], ...] = (ValueError,),
              close: Callable[[NodeT], None] | None = None,
              finished: Callable[[NodeT], bool] | None = None,
              exit_code: Callable[[NodeT], int] | None = None,
              poll_period_s: float = 0.05) -> int:
    """Build a node with ``make_node`` and spin it until a signal, an external shutdown or ``finished``.

    Args:
        make_node: builds the node (after ``rclpy.init``).
        name: the logger name for errors raised before the node exists.
        args: the command line, for ``rclpy.init`` (ROS arguments such as ``--ros-args -p ...``).
        fatal_errors: exceptions that mean bad configuration: logged as FATAL, exit code 2.
        close: runs once before the node is destroyed (torque off, close the bag, stop playback).
        finished: polled between callbacks; True ends the spin (e.g. a player at the end of its bag).
        exit_code: asked after ``close`` for the exit code of a node that ran (e.g. 1 for a recorder
            whose disk failed, so that a supervisor sees the loss); 0 if not given.
        poll_period_s: the longest wait for work between two checks of the stop flag, s.

    Returns:
        The process exit code: ``exit_code(node)`` (default 0) after a signal, an external shutdown or
        ``finished``; 2 after a ``fatal_errors`` exception. Any other exception propagates (a bug
        should be loud).
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    node: NodeT | None = None
    code = 0
    try:
        node = make_node()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok() and not (finished is not None and finished(node)):
            executor.spin_once(timeout_sec=poll_period_s)
    except ExternalShutdownException:
        pass
    except fatal_errors as error:
        rclpy.logging.get_logger(name).fatal(str(error))
        return EXIT_BAD_CONFIGURATION
    finally:
        if node is not None:
            if close is not None:
                close(node)
            if exit_code is not None:
                code = exit_code(node)
            node.destroy_node()
        rclpy.try_shutdown()
    return code
