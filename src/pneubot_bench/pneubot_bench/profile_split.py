"""Where a node's CPU goes: the split of a ``PNEUBOT_PROFILE_DIR`` profile (``./pneubot bench --profile``).

A node started with ``PNEUBOT_PROFILE_DIR`` set writes a cProfile of its spinning thread, timed
on that thread's CPU clock (``pneubot_common.node_support``). :func:`split` sorts its functions'
own time (``tottime``) into:

* ``executor``: rclpy's C++ executor between callbacks (waiting is not CPU; what is left is its
  bookkeeping, the take of each message and the conversion of the C message into Python);
* ``publish``: rclpy's publish (conversion to C, serialisation, the UDP send to each reader);
* ``take``: the cycles' own takes of queued messages (:func:`pneubot_common.node_support.drain`);
* ``messages``: the generated message classes' Python (``__init__``, field setters);
* ``rclpy``: the rest of rclpy's Python (clocks, times, the publisher's wrapper);
* ``numpy``: numpy's Python functions and the C methods cProfile sees (``reduce``, ``dot``);
* ``ours``: this project's Python, with the numpy operators and ufuncs (``a - b``, ``np.sqrt``)
  and the pinocchio calls made from it: cProfile does not record those as calls of their own;
* ``other``: the interpreter's built-ins (math, time, list and dict methods), whoever called them.

cProfile adds its own cost to every Python call, so the Python shares are over-stated against the
C++ ones; the profile covers the node's whole spin (start-up and shutdown too). Read the split as
where to look, not as a budget.
"""
from __future__ import annotations

import pstats

__all__ = ['CATEGORIES', 'split']

CATEGORIES = ('executor', 'publish', 'take', 'messages', 'rclpy', 'numpy', 'ours', 'other')

_MESSAGE_PACKAGES = ('/builtin_interfaces/', '/std_msgs/', '/sensor_msgs/', '/geometry_msgs/',
                     '/pneubot_msgs/', '/rosgraph_msgs/', '/rcl_interfaces/', '/std_srvs/')


def _category(filename, name):
    if 'spin_until_future_complete' in name or 'spin_once' in name:
        return 'executor'
    if '_rclpy_pybind11.publish' in name or (filename.endswith('publisher.py') and name == 'publish'):
        return 'publish'
    if 'take_message' in name:
        return 'take'
    if any(p in filename for p in _MESSAGE_PACKAGES):
        return 'messages'
    if '/rclpy/' in filename or 'rclpy' in name:
        return 'rclpy'
    if '/numpy/' in filename or 'numpy' in name or 'pinocchio' in name or '/pinocchio/' in filename:
        return 'numpy'
    if '/pneubot_' in filename:
        return 'ours'
    return 'other'


def split(path):
    """CPU seconds per category (:data:`CATEGORIES`) of the profile at ``path``, and their total.

    Returns
    -------
    (dict, float)
        ``{category: seconds}`` and the profile's total (the spinning thread's CPU while profiled).
    """
    stats = pstats.Stats(path)
    out = dict.fromkeys(CATEGORIES, 0.0)
    for (filename, _line, name), (_cc, _nc, tottime, _ct, _callers) in stats.stats.items():
        out[_category(filename, name)] += tottime
    return out, sum(out.values())
