#!/usr/bin/env python3
"""Benchmark the per-step messages published as rclpy objects and as cdr_messages bytes.

    python3 scripts/bench_cdr.py [--count 5000] [--repeat 5] [--json FILE]

Prints, per message type, µs per message for: the encoding alone (ulpes_common.cdr_messages),
refilling the rclpy message object, ``publish(msg)`` and ``publish(bytes)`` to no subscriber and
to one raw in-process subscriber (EventsExecutor), and what a node saves per message; then the
sums over one step of the graph. The code is ``ulpes_bringup.bench_cdr``.
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bootstrap  # noqa: E402


def main(argv=None) -> int:
    from ulpes_bringup.bench_cdr import main as bench_main

    return bench_main(argv)


if __name__ == "__main__":
    _bootstrap.ensure()
    sys.exit(main())
