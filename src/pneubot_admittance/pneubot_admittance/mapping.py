"""Task-space mapping of the admittance node: demand by inverse kinematics, and J^T F.

Position-based impedance control (Richardson et al., Control Engineering
Practice 13 (2005) 291-303, Section 6) demands the end-point

.. math:: p_d = p_{ref} + x_i

(task frame, m: x vertical up, y horizontal reach), turns it into joint
demands by inverse kinematics, and resolves the measured end-point force
into the joint torques it exerts,

.. math:: \\tau_{ex} = J(q)^T F, \\qquad J = \\partial(x, y) / \\partial(q_2, q_3)

(N·m from N; virtual work: tau · dq = F · dp for dp = J dq), which the servo
opposes with its feed-forward term.  joint1 is not moved by the 2-D stack:
its demand is ``hold.joint1`` and its torque entry is 0.

Where p_d leaves the reachable set R = {p in the workspace box : IK(p)
exists within the joint limits}, the demand is held at the point of R
nearest to p_d, argmin over p in R of ||p - p_d||.  R is not convex (the
reach annulus and the joint limits cut the box's corners), so the nearest
point is found in two steps: the box clip of p_d, which is the answer when
it is reachable (it is then the nearest point of the box, a superset of R);
otherwise the nearest point of a joint-space grid mapped into R, refined
by SLSQP (scipy.optimize.minimize) over (q2, q3) with the joint limits as
bounds and the box as constraints (Nocedal & Wright, *Numerical
Optimization*, 2nd ed., 2006, Ch. 18).

Example
-------
>>> from pneubot_description.model import RobotModel
>>> mapping = TaskMapping(RobotModel.load())
>>> res = mapping.demand([-0.10, 0.45], [0.0, 0.10])
>>> res.limited, res.commanded_xy.round(6).tolist()
(False, [-0.1, 0.55])
>>> mapping.demand([-0.10, 0.45], [0.0, 1.0]).commanded_xy.round(3).tolist()
[-0.1, 0.7]
"""

from dataclasses import dataclass

import math

import numpy as np
from scipy.optimize import minimize

from pneubot_admittance.errors import ForceInputError
from pneubot_description.errors import UnreachableError

__all__ = ['DemandResult', 'TaskMapping']

_BOX_MARGIN_M = 1e-9         # the refinement keeps this far inside the box, so the result is in it, m


@dataclass(frozen=True)
class DemandResult:
    """Joint demand for one sample.

    Attributes
    ----------
    q : numpy.ndarray, shape (3,)
        Joint demand (joint1, joint2, joint3), rad.
    commanded_xy : numpy.ndarray, shape (2,)
        End-point the demand reaches (task x, y), m: reference + offset, or
        the nearest reachable point to it.
    target_xy : numpy.ndarray, shape (2,)
        Reference + offset as asked, m.
    limited : bool
        True when the target was not reachable and the demand is held at
        ``commanded_xy``.
    reason : str
        Why the target was not reachable ('' when ``limited`` is False).
    """

    q: np.ndarray
    commanded_xy: np.ndarray
    target_xy: np.ndarray
    limited: bool
    reason: str


def _finite_point(values, what):
    try:
        p = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise UnreachableError(f'{what} = {values!r}: expected (x, y) in m') from None
    # Scalar tests on the two floats: numpy's reductions cost more than the arithmetic on a 2-vector
    # (this runs twice per sample).
    if p.shape != (2,) or not all(math.isfinite(v) for v in p.tolist()):
        raise UnreachableError(f'{what} = {p.tolist()} m: expected 2 finite numbers (x, y)')
    return p


class TaskMapping:
    """Reference + offset to a reachable joint demand, and force to joint torques.

    Parameters
    ----------
    model : pneubot_description.model.RobotModel
        Kinematics (``ik``, ``fk_planar``, ``jacobian``), joint limits and the
        ``workspace`` box (task frame, m).
    joint1_rad : float or None
        joint1 demand, rad; default ``model.hold_joint1``.
    grid_n : int
        Points per joint of the joint-space grid that seeds the nearest-point
        search (>= 5); 81 gives about 10 mm between neighbouring end-points.
    """

    def __init__(self, model, joint1_rad=None, grid_n=81):
        self.model = model
        self.joint1_rad = float(model.hold_joint1 if joint1_rad is None else joint1_rad)
        model.ik(model.home_xy, joint1=self.joint1_rad)      # joint1 within its limits
        ws = model.workspace
        self.box_lo = np.array([ws['x_min'], ws['y_min']])
        self.box_hi = np.array([ws['x_max'], ws['y_max']])
        self._box = (tuple(self.box_lo.tolist()), tuple(self.box_hi.tolist()))   # plain floats for in_box
        self.q_lo = np.array(model.lower[1:], dtype=float)
        self.q_hi = np.array(model.upper[1:], dtype=float)
        n = int(grid_n)
        if n < 5:
            raise ValueError(f'grid_n = {grid_n}: must be >= 5 points per joint')
        q2, q3 = np.meshgrid(np.linspace(self.q_lo[0], self.q_hi[0], n),
                             np.linspace(self.q_lo[1], self.q_hi[1], n), indexing='ij')
        grid_q = np.column_stack((q2.ravel(), q3.ravel()))
        grid_p = np.array([model.fk_planar(a, b) for a, b in grid_q])
        inside = np.all((grid_p >= self.box_lo) & (grid_p <= self.box_hi), axis=1)
        if not inside.any():
            raise ValueError('no point of the joint-limit range lies in the workspace box')
        self._grid_q = grid_q[inside]
        self._grid_p = grid_p[inside]

    # -- reachability ------------------------------------------------------------------

    def in_box(self, xy):
        """True when (x, y) m lies in the workspace box (bounds included)."""
        x, y = np.asarray(xy, dtype=float).reshape(2).tolist()
        (x_lo, y_lo), (x_hi, y_hi) = self._box
        return x_lo <= x <= x_hi and y_lo <= y <= y_hi

    def _ik(self, xy):
        return self.model.ik(xy, joint1=self.joint1_rad)

    def is_reachable(self, xy):
        """True when (x, y) m is in the box and IK finds it within the joint limits."""
        try:
            p = _finite_point(xy, 'point')
            if not self.in_box(p):
                return False
            self._ik(p)
        except UnreachableError:
            return False
        return True

    def _box_slack(self, q23):
        p = self.model.fk_planar(q23[0], q23[1])
        return np.concatenate((p - self.box_lo, self.box_hi - p))

    def _refine(self, target, q0):
        """SLSQP from q0 (q2, q3); return (q23, p) or None if the result is infeasible."""
        fk = self.model.fk_planar

        def jac23(q23):
            return self.model.jacobian(np.array([self.joint1_rad, q23[0], q23[1]]))

        def cost(q23):
            e = fk(q23[0], q23[1]) - target
            return 0.5 * float(e @ e), jac23(q23).T @ e

        def slack_jac(q23):
            j = jac23(q23)
            return np.vstack((j, -j))

        res = minimize(cost, np.clip(q0, self.q_lo, self.q_hi), jac=True, method='SLSQP',
                       bounds=list(zip(self.q_lo, self.q_hi)),
                       constraints=[{'type': 'ineq', 'fun': lambda q23: self._box_slack(q23) - _BOX_MARGIN_M,
                                     'jac': slack_jac}],
                       options={'maxiter': 100, 'ftol': 1e-14})
        q23 = np.clip(res.x, self.q_lo, self.q_hi)
        if not np.all(np.isfinite(q23)) or np.min(self._box_slack(q23)) < 0.0:
            return None
        return q23, fk(q23[0], q23[1])

    def nearest_reachable(self, xy, q_seed=None):
        """Point of the reachable set nearest to ``xy``, and its joint angles.

        Parameters
        ----------
        xy : array_like, shape (2,)
            Task-frame point, m.
        q_seed : array_like, shape (3,), or None
            A joint configuration to start the refinement from as well (e.g.
            the previous demand), rad.

        Returns
        -------
        (numpy.ndarray, numpy.ndarray)
            The point (x, y) in m and q (3,) in rad, joint1 = ``joint1_rad``.
            A reachable ``xy`` is returned unchanged.

        Raises
        ------
        UnreachableError
            Only for a non-finite ``xy``.
        """
        target = _finite_point(xy, 'point')
        clipped = np.clip(target, self.box_lo, self.box_hi)
        try:
            return clipped, self._ik(clipped)
        except UnreachableError:
            pass
        k = int(np.argmin(np.sum((self._grid_p - target) ** 2, axis=1)))
        best_q, best_p = self._grid_q[k], self._grid_p[k]
        seeds = [best_q]
        if q_seed is not None:
            seed = np.asarray(q_seed, dtype=float).reshape(-1)
            if seed.shape == (3,) and np.all(np.isfinite(seed)):
                seeds.append(seed[1:])
        for q0 in seeds:
            found = self._refine(target, q0)
            if found is not None and (np.linalg.norm(found[1] - target)
                                      < np.linalg.norm(best_p - target)):
                best_q, best_p = found
        return best_p.copy(), np.array([self.joint1_rad, best_q[0], best_q[1]])

    # -- per sample ---------------------------------------------------------------------

    def demand(self, reference_xy, offset_xy, q_seed=None):
        """Joint demand for reference + offset, held at the nearest reachable point.

        Parameters
        ----------
        reference_xy, offset_xy : array_like, shape (2,)
            Therapy reference and impedance offset x_i (task x, y), m.
        q_seed : array_like, shape (3,), or None
            Previous demand, rad: seeds the nearest-point search when limited.

        Returns
        -------
        DemandResult

        Raises
        ------
        UnreachableError
            Only for non-finite inputs; an unreachable target is limited, not raised.
        """
        target = _finite_point(reference_xy, 'reference') + _finite_point(offset_xy, 'offset')
        reason = ''
        if self.in_box(target):
            try:
                q = self._ik(target)
                return DemandResult(q, target.copy(), target, False, '')
            except UnreachableError as err:
                reason = str(err)
        else:
            lo, hi = self.box_lo, self.box_hi
            reason = (f'reference + offset (x={target[0]:.3f}, y={target[1]:.3f}) m is outside '
                      f'the workspace box x [{lo[0]:g}, {hi[0]:g}] m, y [{lo[1]:g}, {hi[1]:g}] m')
        commanded, q = self.nearest_reachable(target, q_seed)
        return DemandResult(q, commanded, target, True, reason)

    def external_torques(self, q, force_task_xy):
        """Joint torques the end-point force exerts, tau_ex = J(q)^T F, with 0 for joint1.

        Parameters
        ----------
        q : array_like, shape (3,)
            Measured joint angles, rad.
        force_task_xy : array_like, shape (2,)
            Force applied to the robot at the end-point (task x, y), N.

        Returns
        -------
        numpy.ndarray, shape (3,)
            (0, tau_2, tau_3), N·m.

        Raises
        ------
        ForceInputError
            For a non-finite force or joint angle.
        """
        f = np.asarray(force_task_xy, dtype=float).reshape(-1)
        q = np.asarray(q, dtype=float).reshape(-1)
        if f.shape != (2,) or not all(math.isfinite(v) for v in f.tolist()):
            raise ForceInputError(f'force_task_xy = {f.tolist()} N: expected 2 finite numbers')
        if q.shape != (3,) or not all(math.isfinite(v) for v in q.tolist()):
            raise ForceInputError(f'q = {q.tolist()} rad: expected 3 finite joint angles')
        tau = self.model.jacobian(q).T @ f
        return np.array([0.0, float(tau[0]), float(tau[1])])

