r"""ISTE tuning of a joint's PID gains by the Nelder-Mead simplex.

The paper tuned each joint's PID by the downhill simplex method minimising
the integral of squared time-weighted error over a step response
(Richardson et al., Control Engineering Practice 13 (2005), Section 3):

.. math::

    J_\mathrm{ISTE} = \int_0^{t_f} t\, e(t)^2\, dt,\qquad e = r - y .

The search is ``scipy.optimize.minimize(method='Nelder-Mead')`` with box
bounds on (kp, ki, kd) (J. A. Nelder and R. Mead, The Computer Journal 7
(1965) 308-313; bounds handled by scipy's clipping).
"""

import math
import os
from dataclasses import dataclass, field, replace

import numpy as np
import yaml
from scipy import integrate, optimize

from pneubot_control.errors import ControlConfigError, check_int_range
from pneubot_control.pid import PidGains

__all__ = ['TuneResult', 'iste', 'tune_pid', 'write_gains_yaml',
           'UNSTABLE_COST']

#: Cost returned for a simulation that fails or returns non-finite values.
UNSTABLE_COST = 1e12

_GAIN_NAMES = ('kp', 'ki', 'kd')


def iste(t, demand, measured):
    r"""Return :math:`\int t\,(r - y)^2\,dt` by the trapezoid rule.

    Parameters
    ----------
    t : array_like
        Sample times (s), increasing; the weighting uses ``t - t[0]``, i.e.
        the time since the step (start the record at the step).
    demand, measured : array_like
        r and y (rad), same length as ``t``.

    Returns
    -------
    float
        ISTE (rad^2 s^2).

    Examples
    --------
    >>> t = np.linspace(0.0, 30.0, 30001)
    >>> round(iste(t, np.ones_like(t), 1.0 - np.exp(-t)), 6)     # 1/4
    0.25
    """
    t = np.asarray(t, dtype=float)
    e = np.asarray(demand, dtype=float) - np.asarray(measured, dtype=float)
    if t.shape != e.shape or t.ndim != 1:
        raise ControlConfigError(
            f't has shape {t.shape} and demand - measured {e.shape}: they '
            f'must be the same 1-D length')
    return float(integrate.trapezoid((t - t[0]) * e ** 2, t))


@dataclass(frozen=True)
class TuneResult:
    """Result of :func:`tune_pid`.

    Attributes
    ----------
    gains : PidGains
        Best gains found (other fields copied from the start gains).
    cost : float
        ISTE of ``gains`` (rad^2 s^2).
    cost0 : float
        ISTE of the start point.
    x0 : tuple of float
        Start (kp, ki, kd).
    nit, nfev : int
        Simplex iterations and simulations run.
    success : bool
        scipy's convergence flag (False when ``maxiter`` stopped it).
    message : str
    seed : int
    history : tuple of float
        Best cost after each iteration.
    """

    gains: PidGains
    cost: float
    cost0: float
    x0: tuple
    nit: int
    nfev: int
    success: bool
    message: str
    seed: int
    history: tuple = field(default=())


def _check_bounds(bounds):
    try:
        pairs = [(float(lo), float(hi)) for lo, hi in bounds]
    except (TypeError, ValueError):
        raise ControlConfigError(
            f'bounds = {bounds!r}: give three (low, high) pairs for kp, ki, kd') from None
    if len(pairs) != 3:
        raise ControlConfigError(
            f'bounds = {bounds!r}: give three (low, high) pairs for kp, ki, kd')
    for name, (lo, hi) in zip(_GAIN_NAMES, pairs):
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo < hi):
            raise ControlConfigError(
                f'bounds.{name} = ({lo}, {hi}): allowed finite 0 <= low < high')
    return np.array(pairs)


def _start_simplex(x0, bounds, rng):
    """x0 plus one vertex per gain, moved 10-20 % of the bound width."""
    n = len(x0)
    simplex = np.tile(x0, (n + 1, 1))
    width = bounds[:, 1] - bounds[:, 0]
    for i in range(n):
        step = rng.uniform(0.1, 0.2) * width[i]
        sign = 1.0 if rng.random() < 0.5 else -1.0
        target = x0[i] + sign * step
        if not bounds[i, 0] <= target <= bounds[i, 1]:
            target = x0[i] - sign * step
        simplex[i + 1, i] = np.clip(target, bounds[i, 0], bounds[i, 1])
    return simplex


def tune_pid(simulate, x0, bounds, seed=0, maxiter=200, progress=None):
    """Minimise the ISTE of a step response over (kp, ki, kd) by Nelder-Mead.

    Parameters
    ----------
    simulate : callable
        ``simulate(gains: PidGains) -> (t, r, y)``: runs one step response
        with those gains (on the sim, or a model) and returns time (s),
        demand and measured angle (rad), starting at the step.
    x0 : PidGains or sequence of 3 floats
        Start point.  With a :class:`PidGains` its other fields (filter,
        limits, anti-windup) are kept in every trial.
    bounds : sequence of 3 (low, high) pairs
        Box on kp (V/rad), ki (V/(rad s)), kd (V s/rad), 0 <= low < high.
    seed : int
        Seeds the start simplex (the vertex offsets); the same seed and
        ``simulate`` give the identical result.
    maxiter : int
        Iteration limit, >= 1.
    progress : callable, optional
        ``progress(iteration, best_cost)`` after each iteration (e.g. to
        advance a tqdm bar).

    Returns
    -------
    TuneResult

    Notes
    -----
    A simulation that raises ``FloatingPointError``/``ValueError`` or
    returns non-finite data costs :data:`UNSTABLE_COST`, so an unstable
    trial repels the simplex instead of stopping the search.
    """
    template = x0 if isinstance(x0, PidGains) else PidGains(1.0, 0.0, 0.0)
    start = np.array([template.kp, template.ki, template.kd]) \
        if isinstance(x0, PidGains) else np.asarray(x0, dtype=float).ravel()
    if start.shape != (3,) or not np.all(np.isfinite(start)):
        raise ControlConfigError(
            f'x0 = {x0!r}: give PidGains or three finite numbers (kp, ki, kd)')
    box = _check_bounds(bounds)
    maxiter = check_int_range('maxiter', maxiter, 'iterations', 1)
    start = np.clip(start, box[:, 0], box[:, 1])
    rng = np.random.default_rng(seed)

    def gains_at(x):
        return replace(template, kp=float(x[0]), ki=float(x[1]), kd=float(x[2]))

    def cost(x):
        try:
            t, r, y = simulate(gains_at(x))
            value = iste(t, r, y)
        except (FloatingPointError, ValueError, OverflowError):
            return UNSTABLE_COST
        return value if math.isfinite(value) else UNSTABLE_COST

    cost0 = cost(start)
    best = {'cost': cost0}
    history = []

    def on_iteration(intermediate_result):
        best['cost'] = min(best['cost'], float(intermediate_result.fun))
        history.append(best['cost'])
        if progress is not None:
            progress(len(history), best['cost'])

    result = optimize.minimize(
        cost, start, method='Nelder-Mead', bounds=box, callback=on_iteration,
        options={'maxiter': maxiter, 'initial_simplex': _start_simplex(start, box, rng),
                 'xatol': 1e-5, 'fatol': 1e-12})
    x_best = np.clip(result.x, box[:, 0], box[:, 1])
    cost_best = float(result.fun)
    if cost0 < cost_best:
        x_best, cost_best = start, cost0
    return TuneResult(
        gains=gains_at(x_best), cost=cost_best, cost0=cost0,
        x0=tuple(float(v) for v in start), nit=int(result.nit),
        nfev=int(result.nfev) + 1, success=bool(result.success),
        message=str(result.message), seed=int(seed), history=tuple(history))


def _header_lines(joint, gains, cost, meta):
    items = [f'iste={cost:.6g}'] + [f'{k}={v}' for k, v in sorted((meta or {}).items())]
    return [f'# tune {joint}: ' + ', '.join(items)]


def write_gains_yaml(path, joint, gains, cost, meta=None):
    """Write (or merge) tuned gains into a ROS 2 parameters file.

    The file reads::

        # tune joint3: iste=..., <meta key=value ...>
        pneubot_servo:
          ros__parameters:
            pid:
              joint3: {kp: ..., ki: ..., kd: ...}

    so it loads with ``--ros-args --params-file`` and sets
    ``pid.joint3.kp`` and friends.  The cost and ``meta`` (seed, bounds,
    step size, ...) go in a comment line, which the ROS parameter parser
    ignores.  An existing file's other joints, parameters and ``# tune``
    lines of other joints are kept.

    Parameters
    ----------
    path : str or os.PathLike
    joint : str
        Joint name, e.g. ``'joint3'``.
    gains : PidGains
    cost : float
        ISTE (rad^2 s^2) of the gains.
    meta : dict, optional
        Extra facts for the comment line.
    """
    if not isinstance(joint, str) or not joint:
        raise ControlConfigError(f'joint = {joint!r}: give a joint name such as "joint3"')
    data, old_headers = {}, []
    if os.path.exists(path):
        with open(path, encoding='utf-8') as f:
            text = f.read()
        data = yaml.safe_load(text) or {}
        old_headers = [line for line in text.splitlines()
                       if line.startswith('# tune ')
                       and not line.startswith(f'# tune {joint}:')]
    params = data.setdefault('pneubot_servo', {}).setdefault('ros__parameters', {})
    params.setdefault('pid', {})[joint] = {
        'kp': float(gains.kp), 'ki': float(gains.ki), 'kd': float(gains.kd)}
    headers = old_headers + _header_lines(joint, gains, float(cost), meta)
    with open(path, 'w', encoding='utf-8') as f:
        f.write('\n'.join(headers) + '\n')
        yaml.safe_dump(data, f, default_flow_style=False, sort_keys=True)
