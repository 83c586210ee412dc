"""Measured joint angles by name, refused when they cannot be a real pose.

ROS-free. A ``joint_states`` message names its joints; the nodes need the angles in
their own joint order (``joint1, joint2, joint3``) and must not act on a sensor fault:
an angle that is not finite, or further than a margin outside the joint's limits
(docs/design.md, "Bad input"), would wind up a velocity estimate and a controller
state to Inf and NaN and drive the valves on garbage.  :class:`JointAngleCheck` does
both; ``pneubot_common.node_support.JointStateInput`` is its thin wrapper for a node.

Example
-------
>>> check = JointAngleCheck(['joint1', 'joint2'], [-1.0, -1.0], [1.0, 1.0])
>>> check.parse(['joint2', 'joint1'], [0.25, -0.5]).tolist()
[-0.5, 0.25]
>>> check.check([0.0, 1.7])
Traceback (most recent call last):
...
pneubot_common.joint_input.JointInputError: q: joint2 = 1.7 rad, outside [-1.500, 1.500] rad \
(the joint limits +- 0.5 rad: a sensor fault)
"""

import math

import numpy as np

from pneubot_common.checks import check_range

__all__ = ['ANGLE_MARGIN_RAD', 'JointInputError', 'JointNamesError', 'JointAngleCheck', 'order_by_name']

ANGLE_MARGIN_RAD = 0.5
"""rad: a measured angle this far beyond a joint limit is refused (a sensor fault)."""


class JointInputError(ValueError):
    """Joint angles that are not finite or lie outside the joint limits plus the margin."""


class JointNamesError(ValueError):
    """A message whose names and values do not give every joint once."""


def order_by_name(names, values, joint_names):
    """``values`` (one per entry of ``names``) as an array in ``joint_names`` order, or None
    when the lengths differ or a joint is missing.  Values are not checked."""
    if len(values) != len(names):
        return None
    order = dict(zip(names, values))
    if any(j not in order for j in joint_names):
        return None
    return np.array([order[j] for j in joint_names], dtype=float)


class JointAngleCheck:
    """Angles of ``joint_names``, each within its limits widened by ``margin_rad``.

    Parameters
    ----------
    joint_names : sequence of str
        The joints, in the order the angles are returned.
    lower, upper : sequence of float
        Joint limits, rad, one per joint.
    margin_rad : float
        How far beyond a limit an angle is still taken, rad, [0, 10].
    error : type
        The ``ValueError`` subclass :meth:`check` raises (a package's own input error).
    """

    def __init__(self, joint_names, lower, upper, margin_rad=ANGLE_MARGIN_RAD, error=JointInputError):
        self.joint_names = tuple(joint_names)
        self.margin_rad = check_range('joint angle margin', margin_rad, 'rad', 0.0, 10.0)
        if not len(lower) == len(upper) == len(self.joint_names):
            raise ValueError(f'joint limits: {len(lower)} lower and {len(upper)} upper for '
                             f'{len(self.joint_names)} joints')
        # Plain floats: the check runs on every sample, and scalar tests are cheaper than numpy's.
        self.bounds = [(float(lo) - self.margin_rad, float(hi) + self.margin_rad) for lo, hi in zip(lower, upper)]
        self.error = error

    def check(self, q, what='q'):
        """``q`` (rad, in joint order) as an array, or ``error`` naming the joint and the allowed range."""
        q = np.asarray(q, dtype=float)
        values = q.tolist()
        if not all(math.isfinite(v) for v in values):
            raise self.error(f'{what} = {values} rad: not finite')
        for name, v, (lo, hi) in zip(self.joint_names, values, self.bounds):
            if not lo <= v <= hi:
                raise self.error(f'{what}: {name} = {v:.6g} rad, outside [{lo:.3f}, {hi:.3f}] rad (the joint '
                                 f'limits +- {self.margin_rad:g} rad: a sensor fault)')
        return q

    def parse(self, names, positions):
        """The checked angles (rad, joint order) of a message's ``names`` and ``positions``.

        Raises :class:`JointNamesError` when the names do not give every joint (or the
        lengths differ), ``error`` when an angle is refused.
        """
        q = order_by_name(names, positions, self.joint_names)
        if q is None:
            raise JointNamesError(f'names {list(names)} with {len(positions)} positions; '
                                  f'need {list(self.joint_names)}')
        return self.check(q)
