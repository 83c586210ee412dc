"""The console's live view of the graph, ROS-free: the newest values, 10 s of traces, what is missing.

The bridge node (``console_node.py``) takes the newest ``/admittance/state`` at the push rate
(10-20 Hz, never per sample), the latched ``/safety/status`` and ``/recorder/status``, and
the graph's node names now and then, turns them into plain numbers and hands them to a
:class:`LiveState`. The web server sends :meth:`LiveState.snapshot` to every open page at
each push and :meth:`LiveState.trace` to a page that (re)connects, so the page holds no
state of its own: reloaded, it shows the graph as it is.

Task frame (docs/design.md, "Joint names, frames and signs"): y is the horizontal reach,
x is vertical, up; positions in m, forces in N, K in N/m, C in N·s/m.

Example
-------
>>> live = LiveState(window_s=10.0)
>>> live.update_admittance(AdmittanceSample(t_s=1.0, reference=(-0.1, 0.45), measured=(-0.1, 0.46),
...                                         force=(0.0, 2.0), stiffness=(50, 50), damping=(50, 50)), wall_s=5.0)
>>> live.snapshot(5.1)['endpoint']
{'x': -0.1, 'y': 0.46}
"""
from __future__ import annotations

import collections
from dataclasses import dataclass, field

__all__ = ['AdmittanceSample', 'LiveState', 'SAFETY_STATES', 'PLANTS', 'REQUIRED_NODES', 'STALE_S', 'HEARTBEATS',
           'SILENT_S']

# SafetyStatus constants (pneubot_msgs/msg/SafetyStatus.msg) -> (name, label the page shows, colour class)
SAFETY_STATES = {
    0: ('NOT_STARTED', 'not started', 'idle'),
    1: ('OK', 'OK', 'ok'),
    2: ('PROTECTIVE_STOP', 'protective stop', 'stop'),
}
PLANTS = ('pneubot_sim', 'pneubot_driver')                     # one of them stands for the robot
REQUIRED_NODES = ('pneubot_servo', 'pneubot_admittance', 'pneubot_trajectory')
STALE_S = 0.5      # s without a new admittance/state: the live values are shown as stale
# A node killed (kill -9, a crash) stays in the graph's node list until DDS gives up on its
# process (Fast DDS's participant lease, 20 s by default); what shows at once is that it went
# silent. Each of these nodes publishes its topic on every sample, whatever the safety state:
# once heard, a topic silent for SILENT_S while its node is still listed counts as that node missing.
# The plant has no heartbeat of its own: the servo and the admittance each publish once per
# sample of /joint_states, so both silent at once is the plant silent (and they are not named).
# One reader fewer on the control path's busiest topic (the sim sends every sample to each reader).
HEARTBEATS = {'admittance/state': ('pneubot_admittance',), 'servo/state': ('pneubot_servo',)}
SILENT_S = 0.5     # s


@dataclass
class AdmittanceSample:
    """The part of one ``pneubot_msgs/AdmittanceState`` the page shows (task frame: (x, y))."""

    t_s: float                                  # s, the message's stamp
    reference: tuple                            # m
    measured: tuple                             # m
    force: tuple                                # N, conditioned task force
    stiffness: tuple                            # N/m
    damping: tuple                              # N·s/m
    commanded: tuple = (float('nan'), float('nan'))   # m
    flags: dict = field(default_factory=dict)   # workspace_limited, reference_stale, wrench_stale, tared
    note: str = ''


def _xy(pair):
    return {'x': float(pair[0]), 'y': float(pair[1])}


def _finite_or_none(value):
    return value if value == value and abs(value) != float('inf') else None


class LiveState:
    """What the page shows, built from plain values; one instance per console, updated at the push rate."""

    def __init__(self, window_s=10.0):
        if not window_s > 0:
            raise ValueError(f'window_s = {window_s!r} s: a positive number of seconds expected')
        self.window_s = float(window_s)
        self._trace = collections.deque()       # (t_s, ref x, ref y, measured x, measured y)
        self.sample = None                      # the newest AdmittanceSample
        self.sample_wall_s = None               # wall time it was taken
        self.safety = None                      # (state, reason, source)
        self.nodes = None                       # node names seen, or None before the first look
        self.heard = {}                         # heartbeat topic -> wall time its newest message was taken
        self.recorder = None                    # dict from /recorder/status, or None
        self.limits = {}                        # parameter name -> (low, high) from the descriptors
        self.messages_taken = 0

    # ------------------------------------------------------------------ updates
    def update_admittance(self, sample, wall_s):
        """Take the newest admittance state; its stamp going back (a restarted graph) clears the traces."""
        if self._trace and sample.t_s < self._trace[-1][0]:
            self._trace.clear()
        self.sample, self.sample_wall_s = sample, float(wall_s)
        self.messages_taken += 1
        if not self._trace or sample.t_s > self._trace[-1][0]:
            self._trace.append((float(sample.t_s), float(sample.reference[0]), float(sample.reference[1]),
                                float(sample.measured[0]), float(sample.measured[1])))
        while self._trace and self._trace[0][0] < sample.t_s - self.window_s:
            self._trace.popleft()

    def update_safety(self, state, reason, source):
        self.safety = (int(state), str(reason), str(source))

    def update_nodes(self, names):
        self.nodes = set(names)

    def update_heard(self, topic, wall_s):
        """A message of the heartbeat ``topic`` (a key of HEARTBEATS) was taken at ``wall_s``."""
        if topic not in HEARTBEATS:
            raise ValueError(f'topic = {topic!r}: one of {", ".join(HEARTBEATS)} expected')
        self.heard[topic] = float(wall_s)

    def update_recorder(self, status):
        self.recorder = dict(status) if status is not None else None

    def update_limits(self, limits):
        self.limits = {name: (float(lo), float(hi)) for name, (lo, hi) in limits.items()}

    def reset_refusal(self, confirm):
        """Why a reset confirmed with the text ``confirm`` is not sent (None: send it).

        The page confirms a reset by naming the stop's reason; a reason that changed since
        (another stop) needs a new confirmation.
        """
        if self.safety is None:
            return 'reset not sent: the safety state is unknown (no /safety/status yet)'
        state, reason, _source = self.safety
        if state == 1:
            return 'nothing to reset: the safety state is OK'
        if confirm != reason:
            return (f'reset not sent: the confirmation names {confirm!r} but the reason now is {reason!r}; '
                    'confirm again')
        return None

    # ------------------------------------------------------------------ views
    def trace(self):
        """The last ``window_s`` of [t, reference x, reference y, end-point x, end-point y] rows."""
        return [list(row) for row in self._trace]

    def data_age_s(self, wall_s):
        return None if self.sample_wall_s is None else max(0.0, wall_s - self.sample_wall_s)

    def silent_s(self, node, wall_s):
        """How long ``node``'s heartbeat topic has been silent, if over SILENT_S after it was heard; else None."""
        for topic, nodes in HEARTBEATS.items():
            if node in nodes and topic in self.heard:
                age = wall_s - self.heard[topic]
                return age if age > SILENT_S else None
        return None

    def missing_nodes(self, wall_s=None):
        """The nodes of the graph that are not there, or silent at ``wall_s`` (None before the first look)."""
        return None if self.nodes is None else [name for name, _silent in self._missing(wall_s)]

    def _missing(self, wall_s):
        """[(node, s silent or None: not in the graph)]."""
        def gone(node):
            silent = None if wall_s is None else self.silent_s(node, wall_s)
            return node not in self.nodes or silent is not None, silent
        out = []
        plants = [p for p in PLANTS if p in self.nodes]
        driven = [n for nodes in HEARTBEATS.values() for n in nodes]       # both answer every sample
        silences = [None if wall_s is None else self.silent_s(n, wall_s) for n in driven]
        plant_silent = all(x is not None for x in silences)
        if not plants:
            out.append(('pneubot_sim or pneubot_driver', None))
        elif plant_silent:
            out.append((plants[0], min(silences)))
        for node in REQUIRED_NODES:
            missing, silent = gone(node)
            if plant_silent and node in driven and node in self.nodes:
                continue        # waiting for samples that do not come: the plant's silence, named above
            if missing:
                out.append((node, silent))
        return out

    def warnings(self, wall_s):
        """Lines the page shows in its warning bar, most important first."""
        out = []
        missing = self._missing(wall_s) if self.nodes is not None else []
        if missing:
            out.append('node missing: ' + ', '.join(
                name if silent is None else f'{name} (silent {silent:.1f} s: stopped or died)'
                for name, silent in missing))
        age = self.data_age_s(wall_s)
        if age is None:
            out.append('no live data yet (no /admittance/state): is the graph running?')
        elif age > STALE_S:
            out.append(f'live data stale: no /admittance/state for {age:.1f} s')
        if self.safety is None:
            out.append('safety state unknown: no /safety/status yet')
        s = self.sample
        if s is not None and age is not None and age <= STALE_S:
            for flag, text in (('wrench_stale', 'force sensor silent (wrench stale)'),
                               ('workspace_limited', 'end-point held at the workspace limit')):
                if s.flags.get(flag):
                    out.append(text)
        return out

    def snapshot(self, wall_s):
        """The JSON-able dict pushed to the page (``type`` 'live')."""
        s = self.sample
        age = self.data_age_s(wall_s)
        out = {'type': 'live', 'wall_s': float(wall_s), 'data_age_s': age,
               'stale': age is None or age > STALE_S, 'warnings': self.warnings(wall_s),
               'missing': self.missing_nodes(wall_s), 'recorder': self.recorder,
               'limits': {k: list(v) for k, v in self.limits.items()}}
        if s is None:
            out.update(endpoint=None, reference=None, force=None, stiffness=None, damping=None,
                       flags={}, note='', point=None)
        else:
            out.update(endpoint=_xy(s.measured), reference=_xy(s.reference), force=_xy(s.force),
                       stiffness=_xy(s.stiffness), damping=_xy(s.damping),
                       commanded={k: _finite_or_none(v) for k, v in _xy(s.commanded).items()},
                       flags={k: bool(v) for k, v in s.flags.items()}, note=s.note,
                       t_s=s.t_s, point=list(self._trace[-1]) if self._trace else None)
        if self.safety is None:
            out['safety'] = {'state': 'UNKNOWN', 'label': 'unknown', 'level': 'unknown', 'reason': '',
                             'source': ''}
        else:
            state, reason, source = self.safety
            name, label, level = SAFETY_STATES.get(state, (f'STATE_{state}', f'state {state}', 'unknown'))
            out['safety'] = {'state': name, 'label': label, 'level': level, 'reason': reason, 'source': source}
        return out
