"""Joint input/output data from a recorded session (rosbag2), for identification. No ROS needed.

The servo records every term on /servo/state: the linearised input the plant
saw is U_des + U_ff (feedback plus feed-forward, torque-linear volts), and the
output is the measured angle. A session folder of splits reads as one.
"""
from __future__ import annotations

import os

import numpy as np

__all__ = ['BagDataError', 'bag_paths', 'servo_samples']


class BagDataError(ValueError):
    """A path that is not a readable bag, or a bag without the needed topic or joint."""


def bag_paths(path):
    """The bag folders of ``path``: itself when it holds metadata.yaml, else its splits in order."""
    path = os.fspath(path)
    if os.path.isfile(os.path.join(path, 'metadata.yaml')):
        return [path]
    if not os.path.isdir(path):
        raise BagDataError(f'{path}: not a bag folder (no such directory)')
    splits = sorted(os.path.join(path, d) for d in os.listdir(path)
                    if os.path.isfile(os.path.join(path, d, 'metadata.yaml')))
    if not splits:
        raise BagDataError(f'{path}: no metadata.yaml in it or in a sub-folder; '
                           'for a split left by a killed recorder run ./pneubot recover first')
    return splits


def servo_samples(path, joint):
    """(t_s, u_des_v, theta_rad) arrays of ``joint`` from /servo/state, in stamp order."""
    from rosbags.highlevel import AnyReader

    from pneubot_common.node_support import stamp_to_seconds
    t, u, y = [], [], []
    try:
        with AnyReader([__import__('pathlib').Path(p) for p in bag_paths(path)]) as reader:
            conns = [c for c in reader.connections if c.topic == '/servo/state']
            if not conns:
                topics = sorted({c.topic for c in reader.connections})
                raise BagDataError(f'{path}: no /servo/state in the bag (topics: {", ".join(topics)})')
            for conn, _, raw in reader.messages(connections=conns):
                msg = reader.deserialize(raw, conn.msgtype)
                if joint not in msg.name:
                    raise BagDataError(f'{path}: /servo/state has no joint {joint!r} (joints: {list(msg.name)})')
                i = list(msg.name).index(joint)
                t.append(stamp_to_seconds(msg.header.stamp))
                u.append(float(msg.feedback[i]) + float(msg.feedforward[i]))
                y.append(float(msg.measured[i]))
    except BagDataError:
        raise
    except Exception as exc:  # rosbags raises several types for a corrupt or truncated file
        raise BagDataError(f'{path}: cannot read the bag ({type(exc).__name__}: {exc})') from exc
    if len(t) < 20:
        raise BagDataError(f'{path}: only {len(t)} /servo/state samples; need at least 20')
    order = np.argsort(t)
    return np.asarray(t)[order], np.asarray(u)[order], np.asarray(y)[order]
