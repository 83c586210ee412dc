#!/usr/bin/env python3
"""Run pneubot_trajectory. Arguments pass through: --ros-args -p trajectory_file:=circle.yaml -p repetitions:=2"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _runner import run  # noqa: E402

if __name__ == '__main__':
    sys.exit(run('pneubot_admittance.trajectory_node', params=('trajectory.yaml',)))
