"""Self-tuning pole placement on discrete ARX plants: convergence, forgetting, each safeguard, the swap.

The plant is the shipped joint3 model (config/servo.yaml, identified on the simulator with
two B coefficients): A = 1 - 1.5298 q^-1 + 0.5296 q^-2, B = 0.0447 + 0.0722 q^-1, d = 2,
100 Hz, with a constant load of 2 mV at its input (a gravity residue).
"""
import copy
import math

import numpy as np
import pytest

from pneubot_control.errors import ControlConfigError
from pneubot_control.rst import RstController, design_rst
from pneubot_control.selftune import AdaptiveRst, RecursiveArx, SelfTuneConfig, check_model
from pneubot_control.servo import RstSpec, Servo, ServoConfig
from pneubot_control.sysid import ArxModel, Rls, prbs

A = np.array([-1.5298, 0.5296])
B = np.array([0.0447, 0.0722])
POLES = [0.5 + 0.1j, 0.5 - 0.1j]
LOAD_V = 0.002


@pytest.fixture(scope='module')
def design():
    return design_rst(A, B, 2, POLES, 0.01, demand_filter_hz=6.0, demand_filter_order=2)


class ArxPlant:
    """A y = q^-2 (g B) (u + load) + e, with the gain g settable between samples."""

    def __init__(self, eq_noise=0.0, seed=0):
        self.y = [0.0, 0.0]
        self.u = [0.0, 0.0, 0.0]          # u_{k-1}, u_{k-2}, u_{k-3}
        self.gain = 1.0
        self.rng = np.random.default_rng(seed)
        self.eq_noise = eq_noise

    def output(self):
        y = -A[0] * self.y[0] - A[1] * self.y[1] + self.gain * (
            B[0] * (self.u[1] + LOAD_V) + B[1] * (self.u[2] + LOAD_V))
        if self.eq_noise:
            y += self.rng.normal(0.0, self.eq_noise)
        self.y = [y, self.y[0]]
        return y

    def apply(self, u):
        self.u = [u] + self.u[:2]


def square(k, amplitude=0.02, period=50):
    return amplitude if (k // period) % 2 else -amplitude


def closed_loop(ctl, n, demand=square, meas_noise=0.0, gain_at=None, gain=0.7, seed=1, plant=None):
    """Run ``ctl.update(demand, measured)`` on the plant; returns r, y (true), u arrays."""
    plant = plant or ArxPlant()
    rng = np.random.default_rng(seed)
    r, y, u = np.zeros(n), np.zeros(n), np.zeros(n)
    for k in range(n):
        if gain_at is not None and k == gain_at:
            plant.gain = gain
        y[k] = plant.output()
        r[k] = demand(k)
        u[k] = ctl.update(r[k], y[k] + (rng.normal(0.0, meas_noise) if meas_noise else 0.0)).u
        plant.apply(u[k])
    return r, y, u


def rms(x):
    return float(np.sqrt(np.mean(np.asarray(x) ** 2)))


def test_rls_converges_to_the_plant_in_a_prbs_driven_closed_loop():
    """A weak P controller (0.5 V/rad) plus a white PRBS of 20 mV at the plant input."""
    n = 3000
    excitation = prbs(n, 0.02, seed=0, min_hold=1)
    results = {}
    for label, eq_noise in (('noise-free', 0.0), ('equation noise 0.1 mrad', 1e-4)):
        plant = ArxPlant(eq_noise=eq_noise, seed=2)
        est = RecursiveArx(2, 2, 2, SelfTuneConfig(), theta0=[-1.76, 0.76, 0.05, 0.05])
        trace = []
        for k in range(n):
            y = plant.output()
            est.observe(y)
            u = -0.5 * y + excitation[k]
            est.push_input(u)
            plant.apply(u)
            trace.append(est.theta.copy())
        trace = np.array(trace)
        results[label] = [(k, float(np.max(np.abs(trace[k, :2] - A))),
                           float(np.max(np.abs(trace[k, 2:4] / B - 1.0)) * 100.0))
                          for k in (300, 1000, n - 1)]
        results[label + ' c'] = est.offset
    for label in ('noise-free', 'equation noise 0.1 mrad'):
        print(f'{label}: ' + '; '.join(f'sample {k}: |a err| {ea:.4f}, b err {eb:.2f} %'
                                        for k, ea, eb in results[label]))
    final = results['noise-free'][-1]
    assert final[1] < 1e-6 and final[2] < 1e-4
    assert results['noise-free'][1][1] < 0.01 and results['noise-free'][1][2] < 1.0
    noisy = results['equation noise 0.1 mrad'][-1]
    assert noisy[1] < 0.01 and noisy[2] < 1.0
    # The constant term is the load: c = B(1) * 2 mV.
    assert results['noise-free c'] == pytest.approx(B.sum() * LOAD_V, rel=1e-4)


@pytest.mark.parametrize('forgetting, within', [(0.99, 250), (0.98, 120)])
def test_forgetting_tracks_a_30_percent_gain_step(forgetting, within):
    n, k_step = 6000, 3000
    excitation = prbs(n, 0.02, seed=0, min_hold=1)
    plant = ArxPlant(eq_noise=1e-4, seed=3)
    est = RecursiveArx(2, 2, 2, SelfTuneConfig(forgetting=forgetting), theta0=np.r_[A, B])
    gain_est = np.zeros(n)
    for k in range(n):
        if k == k_step:
            plant.gain = 1.3
        y = plant.output()
        est.observe(y)
        u = -0.5 * y + excitation[k]
        est.push_input(u)
        plant.apply(u)
        gain_est[k] = est.theta[2:4].sum() / B.sum()
    err = np.abs(gain_est / 1.3 - 1.0)
    settled = next(k for k in range(k_step, n) if np.all(err[k:] < 0.05)) - k_step
    print(f'lambda {forgetting}: B(1) within 5 % of the new gain {settled} samples after the step '
          f'(memory {1 / (1 - forgetting):.0f}); final error {100 * err[-1]:.2f} %')
    assert settled <= within
    assert np.all(np.abs(gain_est[k_step - 500:k_step] - 1.0) < 0.05)


def test_no_excitation_freezes_the_estimate_and_keeps_the_design(design):
    """A held demand and potentiometer noise (0.5 mrad): nothing to learn from."""
    ctl = AdaptiveRst(design, SelfTuneConfig(), -0.12, 0.12)
    theta0, p0 = ctl.estimator.theta.copy(), ctl.estimator.P.copy()
    closed_loop(ctl, 3000, demand=lambda k: 0.0, meas_noise=5e-4)
    print(f'held demand, 3000 samples: excitation {ctl.estimator.excitation:.2e} (bound 0.01), '
          f'{ctl.estimator.n_updates} updates, {ctl.redesigns} redesigns')
    assert ctl.estimator.excitation < 1e-3
    assert ctl.estimator.n_updates == 0 and ctl.redesigns == 0
    assert ctl.design is design
    np.testing.assert_array_equal(ctl.estimator.theta, theta0)
    np.testing.assert_array_equal(ctl.estimator.P, p0)
    # Why: plain RLS with forgetting on the same kind of data drifts to a meaningless model and
    # its covariance winds up.
    rls = Rls(2, 2, 2, forgetting=0.99, p0=10.0)
    rls.theta = np.r_[A, B]
    plant, rng = ArxPlant(), np.random.default_rng(1)
    fixed = RstController(design, -0.12, 0.12)
    for _ in range(3000):
        y = plant.output() + rng.normal(0.0, 5e-4)
        u = fixed.update(0.0, y).u
        rls.update(u, y)
        plant.apply(u)
    drift = rls.theta[2:].sum() / B.sum()
    print(f'plain RLS on the same data: B(1) {drift:.2f} times the truth, trace P {np.trace(rls.P):.3g} '
          f'(from 40)')
    assert abs(drift - 1.0) > 0.5 or np.trace(rls.P) > 1e3


def test_excitation_that_stops_leaves_the_adapted_design_in_force(design):
    ctl = AdaptiveRst(design, SelfTuneConfig(), -0.12, 0.12)
    plant = ArxPlant()
    closed_loop(ctl, 3000, plant=plant, meas_noise=5e-4, gain_at=0, gain=0.7)
    redesigns = ctl.redesigns
    # The excitation measure averages over 100 samples: it fades within a few hundred.
    closed_loop(ctl, 400, demand=lambda k: 0.02, plant=plant, meas_noise=5e-4)
    adapted, fading, theta = ctl.design, ctl.redesigns - redesigns, ctl.estimator.theta.copy()
    closed_loop(ctl, 3000, demand=lambda k: 0.02, plant=plant, meas_noise=5e-4)
    print(f'after 3000 samples of steps: {redesigns} redesigns, B(1) {adapted.b.sum() / B.sum():.3f} of the '
          f'initial (plant 0.7); held: {fading} more while the excitation fades (400 samples), then '
          f'{ctl.redesigns - redesigns - fading} in 3000; excitation {ctl.estimator.excitation:.1e}, '
          f'trace P {np.trace(ctl.estimator.P):.0f}')
    assert redesigns > 10 and adapted is not design
    assert ctl.estimator.excitation < 1e-3
    assert ctl.design is adapted and ctl.redesigns == redesigns + fading
    np.testing.assert_array_equal(ctl.estimator.theta, theta)
    # held at its cap: the scaling P *= cap / trace P lands within rounding of it (4e-12 over seen)
    assert np.trace(ctl.estimator.P) <= SelfTuneConfig().max_trace * (1 + 1e-12)


@pytest.mark.parametrize('theta, reason', [
    ([-2.3, 1.2, 0.0447, 0.0722], 'unstable'),                # roots 1.2 and ~1.0
    ([-1.5298, 0.5296, -0.0447, -0.0722], 'wrong gain sign'),
    ([-1.5298, 0.5296, 0.0045, 0.0072], 'gain out of range'),  # a tenth of the gain
    ([-1.995, 0.995, 0.0447, 0.0722], 'second root near the unit circle'),  # two roots near 1
])
def test_refused_estimates_keep_the_last_good_design(design, theta, reason):
    ctl = AdaptiveRst(design, SelfTuneConfig(), -0.12, 0.12)
    ctl.estimator.theta[:4] = theta
    got = ctl.try_redesign()
    assert got is not None and got.startswith(reason)
    assert ctl.refusals[reason] == 1
    r, y, u = closed_loop(ctl, 5, demand=lambda k: 0.0)
    assert ctl.design is design and ctl.redesigns == 0


def test_a_wrong_sign_plant_is_never_designed_for(design):
    """The estimator sees a plant whose gain sign is reversed (a swapped valve pair)."""
    ctl = AdaptiveRst(design, SelfTuneConfig(), -0.12, 0.12)
    plant = ArxPlant()
    plant.gain = -1.0
    excitation = prbs(2000, 0.02, seed=4, min_hold=1)
    accepted = None
    for k in range(2000):
        y = plant.output()
        ctl.estimator.observe(y)
        u = 0.5 * y + excitation[k]           # an outer loop that keeps the reversed plant bounded
        ctl.estimator.push_input(u)
        plant.apply(u)
        if k % 20 == 19 and ctl.try_redesign() is None:
            accepted = float(ctl.estimator.theta[2:4].sum())
    print(f'reversed plant: B(1) estimate {ctl.estimator.theta[2:4].sum():.4f} rad/V; refusals '
          f'{dict(ctl.refusals)}; last accepted B(1) {accepted:.4f} rad/V (initial {B.sum():.4f})')
    assert ctl.estimator.theta[2:4].sum() < 0.0
    assert ctl.refusals['wrong gain sign'] > 50
    # On its way through zero the estimate passes gains the checks accept (down to half the
    # initial) and then ones they refuse as too small; the design in force is the last one
    # accepted, never one with the wrong sign.
    assert ctl.refusals['gain out of range'] >= 1
    r, y, u = closed_loop(ctl, 3, demand=lambda k: 0.0)
    assert ctl.design.b.sum() == pytest.approx(accepted, rel=1e-12)
    assert 0.5 * B.sum() <= ctl.design.b.sum() <= B.sum()


def test_model_checks_allow_the_integrator_within_tolerance():
    cfg = SelfTuneConfig()
    on_circle = ArxModel(np.array([-1.53, 0.53]), B, 2)                 # roots 1.0, 0.53
    assert check_model(on_circle, cfg, B.sum()) is None
    slightly_out = ArxModel(np.poly([1.015, 0.53])[1:], B, 2)
    assert check_model(slightly_out, cfg, B.sum()) is None
    out = ArxModel(np.poly([1.05, 0.53])[1:], B, 2)
    assert check_model(out, cfg, B.sum()).startswith('unstable')
    stable = ArxModel(np.poly([0.95, 0.5])[1:], B, 2)
    assert check_model(stable, cfg, B.sum()) is None
    with pytest.raises(ControlConfigError, match='selftune.gain_ratio'):
        SelfTuneConfig(gain_ratio=(1.2, 4.0)).validate()
    with pytest.raises(ControlConfigError, match='selftune.forgetting'):
        SelfTuneConfig(forgetting=1.5).validate()


SWAP_AT = 1203          # three samples after a demand step, mid-transient


def _swap_run(design, handover, gain):
    """Steps on the plant; at SWAP_AT a design for ``gain`` x the model's gain is swapped in.

    ``handover``: 'take over' (AdaptiveRst's swap) or 'reset' (a fresh controller restarted at
    the last sample, as RstController.reset does). Returns the outputs of the run and of the
    same loop without the swap from SWAP_AT on.
    """
    ctl = AdaptiveRst(design, SelfTuneConfig(min_excitation=1e9), -0.12, 0.12)   # never adapts
    plant = ArxPlant()
    out, last = [], None
    for k in range(1300):
        if k == SWAP_AT:
            twin, twin_plant = copy.deepcopy(ctl), copy.deepcopy(plant)
            ctl.estimator.theta[:4] = np.r_[A, gain * B]
            assert ctl.try_redesign() is None           # swapped in at the next update
            if handover == 'reset':
                new = RstController(ctl._pending, -0.12, 0.12)
                new.reset(last[1], last[2], demand=last[0])
                ctl.controller, ctl.design, ctl._pending = new, ctl._pending, None
        y = plant.output()
        out.append(ctl.update(square(k), y).u)
        last = (square(k), y, out[-1])
        plant.apply(out[-1])
    ref = []
    for k in range(SWAP_AT, 1300):
        y = twin_plant.output()
        ref.append(twin.update(square(k), y).u)
        twin_plant.apply(ref[-1])
    return np.array(out), np.array(ref)


def test_a_redesign_swaps_in_without_a_bump(design):
    # The same law swapped in mid-transient: taken over, the loop cannot tell; restarted, it can.
    same, ref = _swap_run(design, 'take over', 1.0)
    same_reset, _ = _swap_run(design, 'reset', 1.0)
    k = SWAP_AT
    assert np.max(np.abs(same[k:] - ref)) < 1e-12
    bump_reset = float(np.max(np.abs(same_reset[k:] - ref)))
    # A design for 0.7 x the gain: the swap sample carries the old law's output exactly, and the
    # new law's output comes in as the bias decays.
    took, ref = _swap_run(design, 'take over', 0.7)
    restarted, _ = _swap_run(design, 'reset', 0.7)
    own = np.abs(np.diff(ref[:12]))                     # the transient's own changes
    extra = np.abs(np.diff(np.r_[0.0, took[k:k + 12] - ref[:12]]))
    extra_reset = np.abs(np.diff(np.r_[0.0, restarted[k:k + 12] - ref[:12]]))
    print(f'swap {k - 1200} samples after a 40 mrad demand step: same law taken over: 0 difference '
          f'(restarted by reset: {bump_reset * 1e3:.2f} mV); law for 0.7 x the gain: extra change at '
          f'the swap {extra[0] * 1e3:.4f} mV (reset: {extra_reset[0] * 1e3:.2f} mV), largest extra '
          f'change per sample over 12 samples {extra.max() * 1e3:.2f} mV (reset: '
          f'{extra_reset.max() * 1e3:.2f} mV), against the transient\'s own changes of up to '
          f'{own.max() * 1e3:.1f} mV')
    assert bump_reset > 1e-3
    assert extra[0] < 1e-12
    assert extra.max() < 1e-3 and extra.max() < 0.25 * extra_reset.max()


def test_adaptive_rst_resets_like_an_rst_controller(design):
    ctl = AdaptiveRst(design, SelfTuneConfig(), -0.12, 0.12)
    plain = RstController(design, -0.12, 0.12)
    for c in (ctl, plain):
        c.reset(0.01, 0.004, demand=0.01)
    assert ctl.update(0.01, 0.01).u == pytest.approx(plain.update(0.01, 0.01).u, abs=1e-15)
    ctl.u_min, ctl.u_max = -0.001, 0.001
    assert ctl.update(0.5, 0.0).u == pytest.approx(0.001)
    with pytest.raises(ControlConfigError, match=r'demands = \[\]: allowed at least one value'):
        plain.take_over([], [0.0], [0.0])


def test_servo_switches_a_joint_to_self_tuning_with_its_flag(design):
    from pneubot_description.model import RobotModel
    rst = {j: RstSpec(tuple(A), tuple(B), 2, adaptive=(j == 'joint3'))
           for j in ('joint1', 'joint2', 'joint3')}
    servo = Servo(ServoConfig(controller='pole_placement', rst=rst, pole_re=0.5, pole_im=0.1),
                  RobotModel.load())
    kinds = [type(c).__name__ for c in servo._controllers]
    assert kinds == ['RstController', 'RstController', 'AdaptiveRst']
    with pytest.raises(ControlConfigError, match='selftune.p0'):
        ServoConfig(controller='pole_placement', rst=rst, selftune=SelfTuneConfig(p0=-1.0)).validate()
    assert not math.isnan(servo.update(servo.lower + 0.5, servo.lower + 0.5).output.sum())
