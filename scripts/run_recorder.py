#!/usr/bin/env python3
"""Run pneubot_recorder with config/recorder.yaml. Arguments pass through:
--ros-args -p out_dir:=sessions/today -p patient_id:=P0042 -p split_s:=60.0 -p storage:=sqlite3
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _runner import run  # noqa: E402

if __name__ == '__main__':
    from pneubot_common.realtime import RECORDER_PRIORITY   # above normal processes, below control
    sys.exit(run('pneubot_session.recorder_node', params=('recorder.yaml',), control=RECORDER_PRIORITY))
