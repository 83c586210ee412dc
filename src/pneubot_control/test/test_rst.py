"""RST pole placement: placed poles, demand filter H, noise, anti-windup, reset."""

import numpy as np
import pytest
from scipy import signal

from pneubot_control.errors import ControlConfigError
from pneubot_control.rst import (RstController, closed_loop_radius, demand_filter_polynomial, design_rst,
                                 stability_margins)
from pneubot_control.step_metrics import overshoot_pct, rise_time

PAPER_POLES = [0.3 + 0.05j, 0.3 - 0.05j]
FILTERS = [(0.0, 1), (6.0, 1), (6.0, 2)]          # (cut-off Hz, order); 0 = H off


def _design(plant, poles=PAPER_POLES, hz=0.0, order=1, integral=False):
    return design_rst(plant.a, plant.b, plant.delay, poles, plant.dt_s,
                      demand_filter_hz=hz, demand_filter_order=order,
                      integral=integral)


def _run(design, loop, demand, antiwindup=True, u_lim=np.inf, **kwargs):
    ctrl = RstController(design, -u_lim, u_lim, antiwindup=antiwindup)
    return loop(lambda k, r, ym: ctrl.update(r, ym).u, demand, **kwargs)


@pytest.mark.parametrize('integral', [False, True])
@pytest.mark.parametrize('hz, order', FILTERS)
def test_closed_loop_poles_are_requested_plus_observer(paper_plant, hz, order, integral):
    d = _design(paper_plant, hz=hz, order=order, integral=integral)
    # the Diophantine equation holds: A R + q^-d B S = A_m A_o
    char = d.characteristic_polynomial()
    acl = np.convolve(d.Am, d.Ao)
    assert np.max(np.abs(char[:len(acl)] - acl)) < 1e-12
    assert np.max(np.abs(char[len(acl):]), initial=0.0) < 1e-12
    # H is the observer polynomial 1 - h q^-1, h = exp(-2 pi f Ts), ^order
    h = np.exp(-2 * np.pi * hz * paper_plant.dt_s)
    expected_h = np.poly([h] * order) if hz else np.array([1.0])
    np.testing.assert_allclose(d.Ao, expected_h, atol=1e-15)
    if integral:
        assert abs(np.sum(d.R)) < 1e-12       # R(1) = 0: (1 - q^-1) divides R
    poles = d.closed_loop_poles()
    assert len(poles) == 2 + (order if hz else 0)
    for p in PAPER_POLES:                     # simple roots: 1e-9
        assert np.min(np.abs(poles - p)) < 1e-9
    observer = poles[np.argsort(np.abs(poles - h))][:order] if hz else []
    if hz:
        # a double root is found to ~sqrt(eps) each, its mean to ~eps
        assert abs(np.mean(observer) - h) < 1e-9
        assert np.max(np.abs(observer - h)) < 1e-7


def test_poles_placed_for_a_second_plant():
    """A non-integrating plant with a zero and one-sample delay, three poles."""
    poles = [0.5, 0.2 + 0.3j, 0.2 - 0.3j]
    d = design_rst([-1.5, 0.7], [0.1, 0.05], 1, poles, 0.005,
                   demand_filter_hz=10.0, integral=True)
    got = np.sort_complex(d.closed_loop_poles())
    want = np.sort_complex(np.concatenate((poles, [np.exp(-2 * np.pi * 10.0 * 0.005)])))
    np.testing.assert_allclose(got, want, atol=1e-9)
    assert d.t0 == pytest.approx(np.prod([1 - p for p in poles]).real / 0.15)


@pytest.mark.parametrize('integral', [False, True])
def test_reference_response_unchanged_by_h(paper_plant, loop, integral):
    """Noise-free step: H off, first- and second-order H give the same y and u,
    and y is t0 q^-d B / A_m applied to r (the demand response of Eq. (2))."""
    t = np.arange(150) * paper_plant.dt_s
    r = np.where(t >= 0.1, 0.2, 0.0)
    runs = [_run(_design(paper_plant, hz=hz, order=order, integral=integral), loop, r)
            for hz, order in FILTERS]
    for y, _, u in runs[1:]:
        assert np.max(np.abs(y - runs[0][0])) < 1e-9
        assert np.max(np.abs(u - runs[0][2])) < 1e-9
    d = _design(paper_plant)
    bd = np.concatenate((np.zeros(paper_plant.delay), paper_plant.b))
    y_model = signal.lfilter(d.t0 * bd, d.Am, r)
    assert np.max(np.abs(runs[0][0] - y_model)) < 1e-9
    assert runs[0][0][-1] == pytest.approx(0.2, abs=1e-9)


def _hf_rms(u, dt_s, cutoff_hz=10.0):
    """RMS of u above cutoff_hz (4th-order Butterworth high-pass, zero phase)."""
    sos = signal.butter(4, cutoff_hz, 'highpass', fs=1.0 / dt_s, output='sos')
    return float(np.sqrt(np.mean(signal.sosfiltfilt(sos, u) ** 2)))


def _noise_study(plant, loop, integral):
    """Step 0.2 rad at 0.5 s, 200 s at 100 Hz, potentiometer noise 0.001 rad.

    Returns {(hz, order): (hf_rms of u after 3 s in V, 10-90 % rise time in s)}.
    """
    n = 20000
    t = np.arange(n) * plant.dt_s
    r = np.where(t >= 0.5, 0.2, 0.0)
    out = {}
    for hz, order in FILTERS:
        y, _, u = _run(_design(plant, hz=hz, order=order, integral=integral),
                       loop, r, noise_std=0.001, seed=7)
        after = t >= 3.0
        rise = rise_time(t[:300], y[:300], 0.0, 0.2)
        out[(hz, order)] = (_hf_rms(u[after], plant.dt_s), rise)
    return out


def test_demand_filter_cuts_control_chatter(paper_plant, loop):
    """Without integral action, poles 0.3 +/- 0.05j (the paper's case).

    Measured: HF RMS of u 0.0354 V (H off), 0.0106 V (H 6 Hz), 0.0027 V
    (2nd-order H 6 Hz): ratios 3.32x and 13.2x (expected: ~3.3x, >= 10x);
    rise time of the true angle 26.1, 26.3, 26.5 ms.
    """
    res = _noise_study(paper_plant, loop, integral=False)
    off, first, second = (res[k] for k in FILTERS)
    assert off[0] / first[0] >= 3.0
    assert off[0] / second[0] >= 10.0
    for rms_rise in (first, second):
        assert rms_rise[1] == pytest.approx(off[1], rel=0.10)


def test_demand_filter_with_integral_action(paper_plant, loop):
    """Same study with integral action (expected: ~2.4x and ~6.7x).

    Measured: HF RMS 0.140, 0.0572, 0.0207 V: ratios 2.45x and 6.75x;
    rise times 27.0, 25.9, 26.1 ms.
    """
    res = _noise_study(paper_plant, loop, integral=True)
    off, first, second = (res[k] for k in FILTERS)
    assert off[0] / first[0] >= 2.2
    assert off[0] / second[0] >= 6.0
    for rms_rise in (first, second):
        assert rms_rise[1] == pytest.approx(off[1], rel=0.10)


def test_demand_filter_polynomial_is_the_low_pass_pole():
    """1/H at f_c: the pole h = exp(-2 pi f Ts) gives -3 dB at about f_c."""
    ts = 0.01
    ao = demand_filter_polynomial(6.0, ts)
    w, resp = signal.freqz([1.0 - np.exp(-2 * np.pi * 6.0 * ts)], ao, worN=[6.0], fs=1 / ts)
    assert abs(resp[0]) == pytest.approx(1 / np.sqrt(2), rel=0.05)
    assert demand_filter_polynomial(0.0, ts).tolist() == [1.0]


def test_antiwindup_with_integral_action_limits_overshoot(paper_plant, loop):
    """0.2 rad step, +/-0.5 V clamp, poles 0.3 +/- 0.05j, integral, H 6 Hz.

    The naive form (state on the unclamped signal) overshoots 28.9 %; the
    anti-windup form 0.0 % (the bound asserted: 1 %).
    """
    d = _design(paper_plant, hz=6.0, integral=True)
    r = np.where(np.arange(300) >= 10, 0.2, 0.0)
    y_aw, _, u_aw = _run(d, loop, r, antiwindup=True, u_lim=0.5)
    y_nv, _, u_nv = _run(d, loop, r, antiwindup=False, u_lim=0.5)
    assert np.max(u_aw) == pytest.approx(0.5) and np.max(u_nv) == pytest.approx(0.5)
    assert overshoot_pct(y_aw, 0.0, 0.2) < 1.0
    assert overshoot_pct(y_nv, 0.0, 0.2) > 20.0
    assert abs(y_aw[-1] - 0.2) < 1e-6


def test_antiwindup_allows_faster_poles(paper_plant, loop):
    """0.5 rad step, +/-0.5 V clamp, faster poles 0.1 +/- 0.05j, no integral.

    Anti-windup: overshoot 4.65 % (bound asserted: 6 %), settles.  Naive:
    R's root at -1.56 (an unstable controller mode) runs away while the
    output is clamped; the loop locks into a +/-0.5 V chatter and never
    gets past 0.10 rad of the 0.5 rad demand.
    """
    d = _design(paper_plant, poles=[0.1 + 0.05j, 0.1 - 0.05j])
    assert np.max(np.abs(np.roots(d.R))) > 1.0           # the controller alone is unstable
    r = np.where(np.arange(300) >= 10, 0.5, 0.0)
    y_aw, _, _ = _run(d, loop, r, antiwindup=True, u_lim=0.5)
    y_nv, _, u_nv = _run(d, loop, r, antiwindup=False, u_lim=0.5)
    assert overshoot_pct(y_aw, 0.0, 0.5) < 6.0
    assert np.max(np.abs(y_aw[150:] - 0.5)) < 1e-3
    assert np.max(y_nv) < 0.25
    assert np.all(np.abs(u_nv[200:]) == 0.5)             # bang-bang, not settling


def test_reset_with_integral_holds_output(paper_plant, loop):
    """Hand over at steady state against a load: next outputs equal the old one."""
    d = _design(paper_plant, hz=6.0, integral=True)
    ctrl = RstController(d)
    y, y_meas, u = loop(lambda k, r, ym: ctrl.update(r, ym).u, np.full(600, 0.1),
                        load_v=-0.05)
    assert u[-1] == pytest.approx(0.05, abs=1e-9)
    new = RstController(_design(paper_plant, poles=[0.5, 0.5], integral=True))
    new.reset(y_meas[-1], u_out=u[-1])
    for _ in range(20):
        assert abs(new.update(y_meas[-1], y_meas[-1]).u - u[-1]) < 1e-9


def test_reset_without_integral_starts_from_u_out(paper_plant):
    """No integral action cannot hold 0.3 V at zero error: first output is 0.3 V,
    then a bias decays by the slowest pole (0.304) per sample, no step."""
    ctrl = RstController(_design(paper_plant, hz=6.0))
    ctrl.reset(0.4, u_out=0.3)
    outs = [ctrl.update(0.4, 0.4).u for _ in range(10)]
    assert outs[0] == pytest.approx(0.3, abs=1e-12)
    rho = abs(PAPER_POLES[0])
    np.testing.assert_allclose(outs, 0.3 * rho ** np.arange(10), atol=1e-12)


@pytest.mark.parametrize('integral', [False, True])
def test_reset_at_a_tracking_error_starts_from_u_out(paper_plant, integral):
    """Taking over where demand and measurement differ by 20 mrad: the first output is u_out,
    not u_out plus T(1) times the error (the step a reset at zero error would give)."""
    ctrl = RstController(_design(paper_plant, hz=6.0, integral=integral))
    ctrl.reset(0.38, u_out=0.02, demand=0.40)
    first = ctrl.update(0.40, 0.38).u
    naive = RstController(_design(paper_plant, hz=6.0, integral=integral))
    naive.reset(0.38, u_out=0.02)
    stepped = naive.update(0.40, 0.38).u
    assert first == pytest.approx(0.02, abs=1e-12)
    assert abs(stepped - 0.02) > 0.1                    # T(1) 0.02 rad: what the old reset did


@pytest.mark.parametrize('kwargs, pattern', [
    (dict(poles=[1.1, 0.2]), r'poles = .*allowed \|p\| < 1'),
    (dict(poles=[0.3 + 0.05j, 0.3 + 0.05j]), r'conjugate pairs'),
    (dict(demand_filter_hz=50.0), r'demand_filter_hz = 50.0 Hz: allowed range \[0, 50\) Hz'),
    (dict(demand_filter_order=3, demand_filter_hz=6.0), r'demand_filter_order = 3'),
    (dict(delay=0), r'delay = 0 samples: allowed integers in \[1, inf\)'),
    (dict(b=[0.1, -0.1]), r'B\(1\) = 0'),
    (dict(dt_s=-0.01), r'dt_s = -0.01 s'),
])
def test_design_validation(kwargs, pattern):
    args = dict(a=[-1.76, 0.76], b=[0.0845], delay=2, poles=PAPER_POLES, dt_s=0.01)
    args.update(kwargs)
    with pytest.raises(ControlConfigError, match=pattern):
        design_rst(**args)


def test_common_factor_is_refused():
    # A = (1 - 0.5 q^-1)(1 - q^-1), B = 1 - 0.5 q^-1 share (1 - 0.5 q^-1)
    with pytest.raises(ControlConfigError, match='common factor'):
        design_rst([-1.5, 0.5], [1.0, -0.5], 1, [0.2, 0.3], 0.01)


# ---------------------------------------------------------------- auxiliary pole: a delay margin

# The shipped joint models (config/servo.yaml), the integral design at the shipped poles and H.
SHIPPED = {'joint1': ((-1.7917, 0.7914), (0.0118, 0.0277)), 'joint2': ((-1.8430, 0.8437), (0.0063, 0.0166)),
           'joint3': ((-1.5298, 0.5296), (0.0447, 0.0722))}
SHIPPED_POLES = [0.5 + 0.1j, 0.5 - 0.1j]


def _shipped_integral(joint, aux=()):
    a, b = SHIPPED[joint]
    return design_rst(a, b, 2, SHIPPED_POLES, 0.01, demand_filter_hz=6.0, demand_filter_order=2,
                      integral=True, auxiliary_poles=aux)


@pytest.mark.parametrize('joint', sorted(SHIPPED))
def test_auxiliary_pole_keeps_the_integral_design_stable_with_one_more_sample_of_delay(joint):
    """Designed on the nominal model (d = 2), run on it with one and two more samples of delay.

    Without the auxiliary pole one more sample leaves an oscillating root at 0.91-0.98 (joint2
    0.978: nearly undamped; on the simulator it limit-cycles at the valve limits) and two put it
    outside the unit circle. With the integrator's pole at 0.95 the oscillating roots stay at or
    below 0.87 with one more sample and 0.95 with two; the largest root is the slow real 0.95
    itself. Modulus margin >= 0.55 (Landau's 0.5), delay margin >= 3.4 samples (1.2-1.9 without).
    """
    plain, robust = _shipped_integral(joint), _shipped_integral(joint, (0.95,))
    assert closed_loop_radius(plain) == pytest.approx(0.686, abs=0.002)       # H's double pole
    assert 0.9 < closed_loop_radius(plain, 1) < 0.98
    assert closed_loop_radius(plain, 2) > 1.0
    assert closed_loop_radius(robust, 1, oscillatory=True) < 0.875
    assert closed_loop_radius(robust, 1) < 0.952
    assert closed_loop_radius(robust, 2) < 0.953 and closed_loop_radius(robust, 2, oscillatory=True) < 0.95
    for gain in (0.8, 1.2):                                       # and a valve gain off by 20 %
        assert closed_loop_radius(robust, 1, gain) < 0.96
    modulus, delay = stability_margins(robust)
    modulus0, delay0 = stability_margins(plain)
    assert modulus >= 0.55 and delay >= 3.4
    assert delay0 < 2.0 and modulus0 < modulus - 0.1


def test_auxiliary_pole_leaves_the_demand_response_alone(paper_plant, loop):
    """Noise-free step: y with the auxiliary poles equals y without (t0 q^-d B / A_m); the characteristic
    polynomial is A_m H (1 - 0.95 q^-1)(1 - 0.6 q^-1) and T carries the same factors."""
    t = np.arange(300) * paper_plant.dt_s
    r = np.where(t >= 0.1, 0.2, 0.0)
    plain = _design(paper_plant, hz=6.0, integral=True)
    aux = design_rst(paper_plant.a, paper_plant.b, paper_plant.delay, PAPER_POLES, paper_plant.dt_s,
                     demand_filter_hz=6.0, integral=True, auxiliary_poles=[0.95, 0.6])
    np.testing.assert_allclose(aux.Ao, np.convolve(plain.Ao, np.poly([0.95, 0.6])), atol=1e-15)
    np.testing.assert_allclose(aux.T, aux.t0 * aux.Ao, atol=1e-15)
    acl = np.convolve(aux.Am, aux.Ao)
    char = aux.characteristic_polynomial()
    assert np.max(np.abs(char[:len(acl)] - acl)) < 1e-12
    y0, _, _ = _run(plain, loop, r)
    y1, _, _ = _run(aux, loop, r)
    assert np.max(np.abs(y1 - y0)) < 1e-9


@pytest.mark.parametrize('aux, pattern', [
    ([1.0], r'auxiliary_poles = \[\(1\+0j\)\] \(z-plane\): allowed \|p\| < 1'),
    ([0.5 + 0.1j], r'auxiliary_poles = .*conjugate pairs'),
])
def test_auxiliary_pole_validation(aux, pattern):
    with pytest.raises(ControlConfigError, match=pattern):
        design_rst([-1.76, 0.76], [0.0845], 2, PAPER_POLES, 0.01, auxiliary_poles=aux)


@pytest.mark.parametrize('integral', [False, True])
def test_error_feedback_with_the_exact_model_feedforward_tracks_without_error(paper_plant, loop, integral):
    """A smooth demand (minimum-jerk 0.2 rad in 0.5 s), the exact inverse of the ARX model as feed-forward,
    u_ff,k = A r_(k+d) / b0: with error feedback (T = S) the output is the demand to rounding error (3e-16
    rad); with the default T = t0 A_o the feedback pushes the demand a second time: 4 mrad of error without
    integral action, 21 mrad (a tenth of the move) with it."""
    n = 200
    s = np.clip((np.arange(n + 2) - 20) / 50.0, 0.0, 1.0)
    r = 0.2 * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)
    a1, a2 = paper_plant.a
    uff = (r[2:] + a1 * r[1:-1] + a2 * r[:-2]) / paper_plant.b[0]
    errors = {}
    for error_feedback in (False, True):
        d = design_rst(paper_plant.a, paper_plant.b, paper_plant.delay, PAPER_POLES, paper_plant.dt_s,
                       demand_filter_hz=6.0, integral=integral, error_feedback=error_feedback)
        assert np.array_equal(d.T, d.S) == error_feedback
        ctrl = RstController(d)
        y, _, _ = loop(lambda k, rk, ym: ctrl.update(rk, ym).u + uff[k], r[:n])
        errors[error_feedback] = float(np.max(np.abs(y - r[:n])))
    assert errors[True] < 1e-12
    assert errors[False] > (0.02 if integral else 0.003)
