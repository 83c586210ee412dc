#!/usr/bin/env python3
"""Run pneubot_admittance. Arguments pass through, e.g.
--ros-args --params-file config/impedance/test2.yaml -p stiffness.y:=170.0"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _runner import run  # noqa: E402

if __name__ == '__main__':
    sys.exit(run('pneubot_admittance.admittance_node', params=('admittance.yaml',), control=True))
