"""Joint angles by name with the joint-limit margin, and the node-side refusal count."""

import math

import numpy as np
import pytest

from pneubot_common.joint_input import (ANGLE_MARGIN_RAD, JointAngleCheck, JointInputError, JointNamesError,
                                        order_by_name)
from pneubot_common.node_support import JointStateInput, Refusals

NAMES = ('joint1', 'joint2', 'joint3')
LOWER, UPPER = [-1.0, -0.5, -2.0], [1.0, 1.5, 0.0]


class Msg:
    def __init__(self, name, position):
        self.name, self.position = list(name), list(position)


class Logger:
    def __init__(self):
        self.lines = []

    def warning(self, text):
        self.lines.append(text)


def test_angles_come_in_the_nodes_order_whatever_the_messages():
    check = JointAngleCheck(NAMES, LOWER, UPPER)
    q = check.parse(['joint3', 'joint1', 'joint2'], [-1.0, 0.5, 0.25])
    np.testing.assert_array_equal(q, [0.5, 0.25, -1.0])
    assert order_by_name(['joint1', 'joint2'], [0.0, 0.0], NAMES) is None         # joint3 missing
    assert order_by_name(list(NAMES), [0.0, 0.0], NAMES) is None                  # 3 names, 2 values


def test_the_margin_is_inclusive_and_anything_beyond_or_not_finite_is_refused():
    check = JointAngleCheck(NAMES, LOWER, UPPER)
    edge = [LOWER[0] - ANGLE_MARGIN_RAD, UPPER[1] + ANGLE_MARGIN_RAD, 0.0]
    np.testing.assert_array_equal(check.check(edge), edge)
    with pytest.raises(JointInputError) as err:
        check.check([0.0, UPPER[1] + ANGLE_MARGIN_RAD + 1e-9, 0.0])
    assert str(err.value) == ('q: joint2 = 2 rad, outside [-1.000, 2.000] rad (the joint limits +- 0.5 rad: '
                              'a sensor fault)')
    with pytest.raises(JointInputError, match='not finite'):
        check.check([0.0, math.nan, 0.0])
    with pytest.raises(JointNamesError, match=r"need \['joint1', 'joint2', 'joint3'\]"):
        check.parse(['joint1', 'joint2'], [0.0, 0.0])


def test_the_node_input_counts_every_refusal_and_warns_once_per_period():
    log, now = Logger(), [0]
    refusals = Refusals(log, lambda: now[0], period_s=2.0)
    joints = JointStateInput(NAMES, LOWER, UPPER, refusals)
    assert joints.parse(Msg(NAMES, [0.0, 0.0, 0.0])).tolist() == [0.0, 0.0, 0.0]
    assert joints.parse(Msg(NAMES[:2], [0.0, 0.0])) is None
    assert joints.parse(Msg(NAMES, [0.0, 9.0, 0.0])) is None
    now[0] = int(1e9)
    assert joints.parse(Msg(NAMES, [0.0, 9.0, 0.0])) is None          # same kind within 2 s: counted, not logged
    refusals.refuse('demand', 'refused joint_demand')                   # another input of the node, same count
    assert refusals.count == 4
    assert len(log.lines) == 3
    assert log.lines[0].startswith('joint_states refused: names') and log.lines[0].endswith('(1 refused since start)')
    assert log.lines[1].startswith('joint_states refused: q: joint2 = 9 rad')
    assert log.lines[2] == 'refused joint_demand (4 refused since start)'
