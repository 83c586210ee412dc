#!/usr/bin/env python3
"""Runner script for the test nodes, written as every scripts/run_<role>.py is."""
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(HERE)), 'scripts'))

from _runner import run  # noqa: E402

if __name__ == '__main__':
    sys.exit(run('ping_node', params=()))
