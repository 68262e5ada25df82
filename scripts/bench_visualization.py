#!/usr/bin/env python3
"""The old name of ``python3 scripts/bench.py visualization``, with the same options."""
import os
import sys

bench = os.path.join(os.path.dirname(os.path.abspath(__file__)), "bench.py")
os.execv(sys.executable, [sys.executable, bench, "visualization", *sys.argv[1:]])
