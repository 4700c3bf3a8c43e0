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

import inspect
import signal
import threading
from collections.abc import Callable
from typing import Any, TypeVar

import rclpy
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

NodeT = TypeVar("NodeT", bound=Node)

#: Exit code of a node that could not start or run with what it was given (a bad parameter, a
#: missing port, an unreadable bag): the error is logged as FATAL, naming what is wrong.
EXIT_BAD_CONFIGURATION = 2


def make_executor(context: rclpy.Context | None = None) -> Executor:
    """The executor every node of the project spins in: rclpy's EventsExecutor.

    Its wait and dispatch are C++: a message received and one published cost less than half the CPU
    they cost with ``SingleThreadedExecutor``, whose Python wait set is rebuilt for every callback
    (two nodes answering each other; the eye_bringup README has the figures). At the lockstep
    graph's 200 Hz, with every node woken by /clock and the state topics, that is most of each
    node's CPU. It is ``rclpy.experimental`` in Jazzy; the node tests run on it.
    """
    return EventsExecutor(context=context)


class WithMessageInfo:
    """A subscription callback ``callback(msg, info)`` that gets the middleware's message info
    (``received_timestamp``, ``publication_sequence_number``, ...) under every rclpy executor.

    rclpy tells the two kinds of callback apart by their signature, which this class gives as
    ``(msg, info)``. The stock executors then call it with two arguments; the EventsExecutor of rclpy
    7.1.6 passes the ``(msg, info)`` tuple as one (a plain two-argument callback fails there with
    "SystemError: null argument to internal routine"). Both reach ``callback(msg, info)``.
    """

    __signature__ = inspect.Signature([inspect.Parameter(name, inspect.Parameter.POSITIONAL_ONLY)
                                       for name in ("msg", "info")])

    def __init__(self, callback: Callable[[Any, dict], None]):
        self.callback = callback

    def __call__(self, *args):
        msg, info = args[0] if len(args) == 1 else args
        return self.callback(msg, info)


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
        executor = make_executor()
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
