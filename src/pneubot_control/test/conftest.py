"""Shared fixtures: the paper's joint3 model as a discrete plant, and the loop around it.

Step-response figures (rise time, overshoot, settling) are pneubot_control.step_metrics's.

The plant is Richardson et al. (2005) Eq. (1),
theta3 = 0.0845 z^-2 / (1 - 1.76 z^-1 + 0.76 z^-2) u_des, run at Ts = 0.01 s
(the paper gives no sample period; 100 Hz is this project's reading, docs/method.md).
"""

from dataclasses import dataclass

import numpy as np
import pytest


@dataclass(frozen=True)
class PlantModel:
    """ARX plant A y = q^-d B (u + load): a = [a1, ...], b = [b0, ...]."""

    a: tuple
    b: tuple
    delay: int
    dt_s: float


PAPER_JOINT3 = PlantModel(a=(-1.76, 0.76), b=(0.0845,), delay=2, dt_s=0.01)


def run_loop(control, demand, plant=PAPER_JOINT3, noise_std=0.0, seed=0,
             load_v=0.0, gain_fn=None):
    """Close the loop around the discrete plant, one controller call per sample.

    At sample k the plant output y_k (from past outputs and inputs) is
    measured with additive Gaussian noise (potentiometer-like, std
    ``noise_std`` rad), ``control(k, r_k, y_meas_k)`` returns u_k (V), and the
    plant receives u_k + ``load_v`` (a constant input disturbance, e.g.
    residual gravity), times ``gain_fn(y_k)`` if given (an angle-dependent
    actuator gain, as the cylinder linkage makes it).

    Returns
    -------
    y, y_meas, u : numpy.ndarray
        True output (rad), measured output (rad), controller output (V).
    """
    demand = np.asarray(demand, dtype=float)
    n = len(demand)
    a, b, d = plant.a, plant.b, plant.delay
    noise = np.random.default_rng(seed).normal(0.0, noise_std, n) \
        if noise_std > 0.0 else np.zeros(n)
    y = np.zeros(n)
    y_meas = np.zeros(n)
    u = np.zeros(n)
    plant_in = np.zeros(n)
    for k in range(n):
        yk = 0.0
        for i, ai in enumerate(a, start=1):
            if k - i >= 0:
                yk -= ai * y[k - i]
        for j, bj in enumerate(b):
            if k - d - j >= 0:
                yk += bj * plant_in[k - d - j]
        y[k] = yk
        y_meas[k] = yk + noise[k]
        u[k] = control(k, demand[k], y_meas[k])
        gain = 1.0 if gain_fn is None else gain_fn(yk)
        plant_in[k] = gain * (u[k] + load_v)
    return y, y_meas, u


@pytest.fixture
def paper_plant():
    """The paper's joint3 model (Eq. (1)) at 100 Hz."""
    return PAPER_JOINT3


@pytest.fixture
def loop():
    """``run_loop(control, demand, ...)``: see :func:`run_loop`."""
    return run_loop
