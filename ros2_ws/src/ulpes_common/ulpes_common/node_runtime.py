"""``main()`` boilerplate shared by every node: init, create, spin, clean shutdown.

Modelled on ros2/examples. SIGINT/SIGTERM end the spin; a node may also finish by itself by
calling ``request_shutdown(node, code)`` (the plant does when its run's duration is reached).
Parameter errors exit with status 2 (see ros_params).
"""
from __future__ import annotations

import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

_exit_code = {"value": 0}


def request_shutdown(node, code: int = 0) -> None:
    """Finish the spin of ``node``'s process with ``code`` (called from a callback)."""
    _exit_code["value"] = code
    node.context.try_shutdown()


def make_executor(kind: str = "events"):
    """The executor the graph uses. ``events`` is rclpy's EventsExecutor (3-4x less latency per
    message than the SingleThreadedExecutor here: docs/environment.md); ``single`` is the
    classic one."""
    if kind == "events":
        try:
            from rclpy.experimental import EventsExecutor
            return EventsExecutor()
        except ImportError:  # older rclpy
            pass
    return SingleThreadedExecutor()


def run_node(factory: Callable[[], object], executor_kind: str | None = None,
             args=None) -> int:
    """Create the node with ``factory`` inside an initialised context and spin it until done."""
    rclpy.init(args=args)
    node = None
    try:
        node = factory()
        kind = executor_kind or getattr(node, "executor_kind", "events")
        executor = make_executor(kind)
        executor.add_node(node)
        try:
            # spin_once in a loop, not spin(): EventsExecutor.spin() stalled here (lock-step
            # plant after two steps) while spin_once() does not.
            while node.context.ok():
                executor.spin_once(timeout_sec=0.1)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            on_exit = getattr(node, "on_shutdown", None)
            if on_exit is not None:
                on_exit()
    except SystemExit as exc:
        _exit_code["value"] = exc.code if isinstance(exc.code, int) else 1
    finally:
        if node is not None:
            try:
                node.destroy_node()
            except Exception:  # context already gone at Ctrl-C
                pass
        rclpy.try_shutdown()
    return _exit_code["value"]


def main_for(factory: Callable[[], object]) -> None:
    sys.exit(run_node(factory))
