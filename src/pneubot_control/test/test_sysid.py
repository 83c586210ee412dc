"""Identification: PRBS, batch LS, RLS and model resampling on known ARX models."""

import numpy as np
import pytest

from pneubot_control.errors import ControlConfigError
from pneubot_control.sysid import ArxModel, Rls, fit_arx, prbs, resample_model

PAPER_A = np.array([-1.76, 0.76])
PAPER_B = np.array([0.0845])


@pytest.fixture
def paper_model(paper_plant):
    return ArxModel(np.array(paper_plant.a), np.array(paper_plant.b),
                    paper_plant.delay, dt_s=paper_plant.dt_s)


@pytest.fixture
def lag_model():
    """A non-integrating plant with a zero: poles 0.9, 0.6; B = 0.2 - 0.1 q^-1; d = 1."""
    return ArxModel(np.array([-1.5, 0.54]), np.array([0.2, -0.1]), 1, dt_s=0.01)


def test_prbs_levels_hold_balance_and_seed():
    u = prbs(1000, 0.3, seed=4, min_hold=5)
    assert u.shape == (1000,)
    assert set(np.unique(u)) == {-0.3, 0.3}
    change = np.flatnonzero(np.diff(u)) + 1
    assert np.all(change % 5 == 0)                    # switches only on bit edges
    # a full period of a max-length sequence has one more 1 than 0
    full = prbs(255 * 4, 1.0, seed=8, min_hold=4)
    assert np.sum(full) == pytest.approx(4.0)
    assert np.array_equal(u, prbs(1000, 0.3, seed=4, min_hold=5))
    assert not np.array_equal(u, prbs(1000, 0.3, seed=5, min_hold=5))
    # white-ish for min_hold = 1: lag-1 autocorrelation near zero
    w = prbs(4095, 1.0, seed=1)
    assert abs(np.mean(w[1:] * w[:-1])) < 0.02


@pytest.mark.parametrize('which', ['paper_model', 'lag_model'])
def test_batch_ls_recovers_noise_free_model(which, request):
    truth = request.getfixturevalue(which)
    u = prbs(1500, 0.2, seed=2, min_hold=3)
    y = truth.simulate(u)
    model = fit_arx(u, y, len(truth.a), len(truth.b), truth.delay, dt_s=0.01)
    np.testing.assert_allclose(model.a, truth.a, atol=1e-6)
    np.testing.assert_allclose(model.b, truth.b, atol=1e-6)
    assert model.delay == truth.delay and model.dt_s == 0.01
    assert model.npe < 1e-8 and model.residual_std < 1e-9


def test_batch_ls_with_potentiometer_noise(paper_model):
    """Output noise 0.001 rad (std) on 30 s of PRBS at 100 Hz.

    Stated tolerance: |a_i error| < 0.005, |b error| < 2 % of b, the
    integrator kept (A(1) within 1e-3 of 0).  Measured with this seed:
    a errors 3.2e-4, b error 0.004 %, npe 4.8e-4.  (Synthetic open-loop
    data: the integrating joint wanders far beyond its real range.)
    """
    u = prbs(3000, 0.5, seed=3, min_hold=3)
    y_meas = paper_model.simulate(u) + np.random.default_rng(11).normal(0, 0.001, 3000)
    model = fit_arx(u, y_meas, 2, 1, 2)
    assert np.max(np.abs(model.a - PAPER_A)) < 0.005
    assert abs(model.b[0] - PAPER_B[0]) < 0.02 * PAPER_B[0]
    assert abs(1.0 + np.sum(model.a)) < 1e-3
    assert 0.0 < model.npe < 0.01
    # ARX with output noise: residual ~ noise filtered by A, std ~ 0.001 * ||A||
    assert model.residual_std == pytest.approx(0.001 * np.linalg.norm([1, -1.76, 0.76]), rel=0.1)


def test_predict_and_simulate(paper_model):
    u = prbs(400, 0.2, seed=9, min_hold=2)
    y = paper_model.simulate(u, y0=0.3)
    assert np.all(y[:2] == 0.3)
    yhat = paper_model.predict(u, y)
    assert np.all(np.isnan(yhat[:2]))
    np.testing.assert_allclose(yhat[2:], y[2:], atol=1e-12)
    # simulate against the recursion written out
    ref = np.empty_like(y)
    ref[:2] = 0.3
    for k in range(2, len(u)):
        ref[k] = 1.76 * ref[k - 1] - 0.76 * ref[k - 2] + 0.0845 * u[k - 2]
    np.testing.assert_allclose(y, ref, atol=1e-9)


def test_rls_converges_to_truth_without_noise(lag_model):
    u = prbs(2000, 0.2, seed=5, min_hold=2)
    y = lag_model.simulate(u)
    rls = Rls(2, 2, 1, forgetting=0.99, p0=1e3)
    for uk, yk in zip(u, y):
        theta = rls.update(uk, yk)
    np.testing.assert_allclose(theta, np.r_[lag_model.a, lag_model.b], atol=1e-6)
    assert rls.n_updates == 2000 - 2          # regressor complete from k = 2


def test_rls_matches_batch_with_noise(paper_model):
    u = prbs(3000, 0.5, seed=3, min_hold=3)
    y = paper_model.simulate(u) + np.random.default_rng(11).normal(0, 0.001, 3000)
    batch = fit_arx(u, y, 2, 1, 2)
    rls = Rls(2, 1, 2, forgetting=1.0, p0=1e8)
    for uk, yk in zip(u, y):
        rls.update(uk, yk)
    model = rls.model()
    np.testing.assert_allclose(model.a, batch.a, atol=1e-6)
    np.testing.assert_allclose(model.b, batch.b, atol=1e-6)


def test_rls_tracks_a_change_with_forgetting(lag_model):
    """Gain halves halfway: lambda = 0.98 follows it, lambda = 1 averages."""
    u = prbs(4000, 0.2, seed=6, min_hold=2)
    half = ArxModel(lag_model.a, 0.5 * lag_model.b, 1)
    y = np.concatenate((lag_model.simulate(u[:2000]), np.zeros(2000)))
    # continue the same state with the halved gain
    for k in range(2000, 4000):
        y[k] = 1.5 * y[k - 1] - 0.54 * y[k - 2] + half.b[0] * u[k - 1] + half.b[1] * u[k - 2]
    fast, slow = Rls(2, 2, 1, forgetting=0.98), Rls(2, 2, 1, forgetting=1.0)
    for uk, yk in zip(u, y):
        fast.update(uk, yk)
        slow.update(uk, yk)
    np.testing.assert_allclose(fast.model().b, half.b, atol=1e-4)
    assert np.max(np.abs(slow.model().b - half.b)) > 1e-3


def test_resample_round_trip(paper_model):
    """100 Hz -> 200 Hz -> 100 Hz returns Eq. (1)."""
    fast = resample_model(paper_model, 0.005)
    assert fast.delay == 3 and fast.dt_s == 0.005
    # poles 1 and 0.76 -> 1 and sqrt(0.76); ramp rate (rad/s per V) kept
    np.testing.assert_allclose(np.sort(np.roots(fast.A).real), [np.sqrt(0.76), 1.0], atol=1e-9)
    rate_100 = 0.0845 / (1 - 0.76) / 0.01
    rate_200 = fast.b[0] / (1 - np.sqrt(0.76)) / 0.005
    assert rate_200 == pytest.approx(rate_100, rel=1e-12)
    back = resample_model(fast, 0.01)
    np.testing.assert_allclose(back.a, PAPER_A, atol=1e-9)
    np.testing.assert_allclose(back.b, PAPER_B, atol=1e-12)
    assert back.delay == 2


@pytest.mark.parametrize('dt_new', [0.0025, 0.005, 0.02])
def test_resampled_step_response_matches(paper_model, dt_new):
    """0.1 V step for 1 s at the old and new rate, compared at common times.

    The delay is an integer number of new samples, so the lag may be off by
    up to half a new sample: the bound is ramp rate x step x dt_new / 2
    (measured 3.6, 8.2 and 20.0 mrad against 4.4, 8.8 and 35.2 mrad).
    """
    new = resample_model(paper_model, dt_new)
    y_old = paper_model.simulate(np.full(100, 0.1))
    y_new = new.simulate(np.full(int(round(1.0 / dt_new)), 0.1))
    if dt_new < 0.01:
        diff = y_new[::int(round(0.01 / dt_new))] - y_old
    else:
        diff = y_new - y_old[::int(round(dt_new / 0.01))]
    rate_rad_per_s_per_v = 0.0845 / (1 - 0.76) / 0.01
    bound = rate_rad_per_s_per_v * 0.1 * dt_new / 2
    assert np.max(np.abs(diff)) < bound
    assert y_old[-1] > 50 * bound          # the responses are far from trivial


def test_resample_non_integrating_keeps_dc_gain(lag_model):
    slow = resample_model(lag_model, 0.02)
    assert slow.delay == 1
    assert np.sum(slow.b) / np.sum(slow.A) == pytest.approx(
        np.sum(lag_model.b) / np.sum(lag_model.A), rel=1e-12)
    np.testing.assert_allclose(np.sort(np.roots(slow.A).real), [0.36, 0.81], atol=1e-9)


def test_resample_refusals(paper_model):
    with pytest.raises(ControlConfigError, match=r'model.dt_s = None s'):
        resample_model(ArxModel(PAPER_A, PAPER_B, 2), 0.005)
    with pytest.raises(ControlConfigError, match=r'non-positive real axis'):
        resample_model(ArxModel(np.array([0.5]), PAPER_B, 1, dt_s=0.01), 0.005)
    with pytest.raises(ControlConfigError, match=r'dt_new = 0.0 s'):
        resample_model(paper_model, 0.0)


@pytest.mark.parametrize('call, pattern', [
    (lambda: fit_arx(np.zeros(10), np.zeros(11), 2, 1, 2), r'u has 10 samples and y has 11'),
    (lambda: fit_arx(np.ones(7), np.arange(7.0), 2, 1, 2), r'need at least'),
    (lambda: fit_arx(np.ones(100), np.ones(100), 2, 1, 2), r'rank'),
    (lambda: fit_arx(np.zeros(100), np.zeros(100), 2, 0, 2), r'nb = 0'),
    (lambda: fit_arx(np.zeros(100), np.zeros(100), 2, 1, -1), r'delay = -1 samples'),
    (lambda: Rls(2, 1, 2, forgetting=1.2), r'forgetting = 1.2'),
    (lambda: prbs(100, -1.0, seed=0), r'amplitude = -1.0 V'),
])
def test_validation(call, pattern):
    with pytest.raises(ControlConfigError, match=pattern):
        call()
