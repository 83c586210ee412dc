"""ISTE and Nelder-Mead PID tuning on the paper's joint3 model; gains YAML."""

import math

import numpy as np
import pytest
import yaml

from pneubot_control.errors import ControlConfigError
from pneubot_control.pid import Pid, PidGains
from pneubot_control.tune import UNSTABLE_COST, iste, tune_pid, write_gains_yaml

START = PidGains(0.1, 0.05, 0.0, u_min=-0.5, u_max=0.5)
BOUNDS = [(0.0, 3.0), (0.0, 5.0), (0.0, 0.1)]


@pytest.fixture
def simulate(loop):
    """0.2 rad step for 1.5 s on the discrete plant, +/-0.5 V clamp."""
    n, step = 150, 0.2
    t = np.arange(n) * 0.01

    def run(gains):
        pid = Pid(gains, 0.01)
        y, _, _ = loop(lambda k, r, ym: pid.update(r, ym).u, np.full(n, step))
        return t, np.full(n, step), y
    return run


def test_iste_of_exponential_error():
    """e = exp(-t/tau): integral of t e^2 over [0, inf) is tau^2 / 4."""
    t = np.linspace(0.0, 10.0, 20001)
    tau = 0.5
    value = iste(t, np.ones_like(t), 1.0 - np.exp(-t / tau))
    assert value == pytest.approx(tau ** 2 / 4, rel=1e-6)


def test_iste_of_constant_error_is_exact():
    """e = c on [t0, t0 + T]: c^2 T^2 / 2 (trapezoid is exact for a linear integrand)."""
    t = np.linspace(2.0, 5.0, 31)                 # weighting is time since t[0]
    assert iste(t, np.full(31, 0.3), np.zeros(31)) == pytest.approx(0.09 * 9 / 2, rel=1e-12)
    assert iste(t, np.zeros(31), np.zeros(31)) == 0.0


def test_iste_penalises_late_error_more():
    t = np.linspace(0.0, 2.0, 201)
    early = np.where(t < 0.5, 0.1, 0.0)
    late = np.where(t >= 1.5, 0.1, 0.0)
    assert iste(t, late, 0 * t) > 5 * iste(t, early, 0 * t)


def test_tune_lowers_iste_and_is_reproducible(simulate):
    calls = []
    first = tune_pid(simulate, START, BOUNDS, seed=3, maxiter=150,
                     progress=lambda it, cost: calls.append((it, cost)))
    # measured: ISTE 9.4e-4 -> 2.9e-5 rad^2 s^2 (kp 1.18, ki 0, kd 0.029)
    assert first.cost < 0.1 * first.cost0
    assert first.cost == pytest.approx(iste(*simulate(first.gains)), rel=1e-12)
    g = first.gains
    for value, (lo, hi) in zip((g.kp, g.ki, g.kd), BOUNDS):
        assert lo <= value <= hi
    assert (g.u_min, g.u_max, g.derivative_filter_s) == (-0.5, 0.5, 0.02)   # kept from START
    # progress: one call per iteration, best cost never rising
    assert [it for it, _ in calls] == list(range(1, len(calls) + 1))
    assert first.nit - 1 <= len(calls) <= first.nit      # scipy may skip the last callback
    costs = [c for _, c in calls]
    assert all(b <= a for a, b in zip(costs, costs[1:]))
    again = tune_pid(simulate, START, BOUNDS, seed=3, maxiter=150)
    assert again.gains == first.gains and again.cost == first.cost


def test_tune_respects_an_active_bound(simulate):
    """The unconstrained optimum has kp ~ 1.2 V/rad; capped at 0.5 it sits on the cap."""
    capped = [(0.0, 0.5), BOUNDS[1], BOUNDS[2]]
    res = tune_pid(simulate, START, capped, seed=0, maxiter=150)
    assert res.gains.kp <= 0.5
    assert res.gains.kp == pytest.approx(0.5, abs=1e-3)
    assert res.cost < res.cost0


def test_unstable_trials_are_penalised_not_fatal(simulate):
    def fragile(gains):
        if gains.kp > 2.0:
            raise FloatingPointError('diverged')
        return simulate(gains)
    res = tune_pid(fragile, START, BOUNDS, seed=1, maxiter=60)
    assert res.gains.kp <= 2.0 and res.cost < UNSTABLE_COST


@pytest.mark.parametrize('bounds, pattern', [
    ([(0.0, 1.0), (0.0, 1.0)], r'three \(low, high\) pairs'),
    ([(0.0, 1.0), (1.0, 1.0), (0.0, 1.0)], r'bounds.ki = \(1.0, 1.0\)'),
    ([(-1.0, 1.0), (0.0, 1.0), (0.0, 1.0)], r'bounds.kp'),
])
def test_bad_bounds(simulate, bounds, pattern):
    with pytest.raises(ControlConfigError, match=pattern):
        tune_pid(simulate, START, bounds)


def test_write_gains_yaml_round_trip_and_merge(tmp_path):
    path = tmp_path / 'servo_gains.yaml'
    write_gains_yaml(path, 'joint3', PidGains(1.18, 0.0, 0.029), 2.89e-5,
                     {'seed': 3, 'step_rad': 0.2})
    write_gains_yaml(path, 'joint2', PidGains(0.8, 0.1, 0.02), 4.0e-5, {'seed': 1})
    write_gains_yaml(path, 'joint3', PidGains(1.2, 0.0, 0.03), 2.5e-5, {'seed': 4})
    text = path.read_text()
    data = yaml.safe_load(text)
    pid = data['pneubot_servo']['ros__parameters']['pid']
    assert pid == {'joint2': {'kp': 0.8, 'ki': 0.1, 'kd': 0.02},
                   'joint3': {'kp': 1.2, 'ki': 0.0, 'kd': 0.03}}
    headers = [line for line in text.splitlines() if line.startswith('#')]
    assert headers == ['# tune joint2: iste=4e-05, seed=1',
                       '# tune joint3: iste=2.5e-05, seed=4']
    assert all(isinstance(v, float) and math.isfinite(v)
               for gains in pid.values() for v in gains.values())
