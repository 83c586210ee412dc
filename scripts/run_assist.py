#!/usr/bin/env python3
"""Run pneubot_assist (normal priority: not a control process). Arguments pass through:
--ros-args -p enabled:=true -p stiffness.max:=250.0"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _runner import run  # noqa: E402

if __name__ == '__main__':
    sys.exit(run('pneubot_admittance.assist_node', params=('assist.yaml',)))
