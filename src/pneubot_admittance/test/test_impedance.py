"""The impedance filter: ZOH exactness, live parameter changes, statics, the guard."""

import math

import numpy as np
import pytest
import yaml
from scipy import signal

from pneubot_admittance.errors import AdmittanceConfigError, ForceInputError
from pneubot_admittance.impedance import (
    AxisImpedance, ImpedanceFilter, ImpedanceFilter1D, MINIMUM_USABLE, check_impedance,
    fastest_pole_hz)

# (M kg, C N·s/m, K N/m): first order, integrator, under- and overdamped, mass without spring
SYSTEMS = [
    (0.0, 50.0, 50.0),
    (0.0, 50.0, 0.0),
    (0.0, 170.0, 250.0),
    (2.0, 20.0, 100.0),
    (5.0, 100.0, 50.0),
    (1.0, 10.0, 0.0),
]
N_SAMPLES = 400


def step_response(t, mass, damping, stiffness):
    """Closed-form response of 1/(M s^2 + C s + K) to a unit force step at t = 0, m/N."""
    t = np.asarray(t, dtype=float)
    m, c, k = mass, damping, stiffness
    if m == 0.0:
        return t / c if k == 0.0 else (1.0 - np.exp(-k * t / c)) / k
    if k == 0.0:
        return t / c - (m / c ** 2) * (1.0 - np.exp(-c * t / m))
    p1, p2 = np.roots([m, c, k]).astype(complex)
    assert abs(p1 - p2) > 1e-6, 'repeated roots are not covered by this closed form'
    res = (np.exp(p1 * t) / (m * p1 * (p1 - p2)) + np.exp(p2 * t) / (m * p2 * (p2 - p1)))
    return 1.0 / k + res.real


def held_response(force, dt, system):
    """Continuous response at t = (k+1) dt to force[k] held over [k dt, (k+1) dt).

    Superposition of closed-form step responses: x((k+1) dt) = sum_j dF_j h((k+1-j) dt).
    """
    d_force = np.diff(np.concatenate(([0.0], force)))
    h = step_response(dt * np.arange(1, len(force) + 1), *system)
    return np.convolve(d_force, h)[:len(force)]


def state_space(system):
    m, c, k = system
    if m > 0.0:
        return (np.array([[0.0, 1.0], [-k / m, -c / m]]), np.array([[0.0], [1.0 / m]]),
                np.array([[1.0, 0.0]]), np.zeros((1, 1)))
    return np.array([[-k / c]]), np.array([[1.0 / c]]), np.array([[1.0]]), np.zeros((1, 1))


def force_signals(dt, rng):
    t = dt * np.arange(N_SAMPLES)
    return {
        'step': np.full(N_SAMPLES, 10.0),
        'sinusoid': 8.0 * np.sin(2.0 * np.pi * 0.7 * t),
        'random': rng.normal(0.0, 5.0, N_SAMPLES),
    }


def run_filter(system, dt, force):
    filt = ImpedanceFilter1D(AxisImpedance(stiffness=system[2], damping=system[1],
                                           mass=system[0]), dt)
    return np.array([filt.update(f) for f in force])


def rel_error(x, ref):
    return float(np.max(np.abs(x - ref)) / np.max(np.abs(ref)))


@pytest.mark.parametrize('system', SYSTEMS, ids=lambda s: 'M%g_C%g_K%g' % s)
def test_zoh_output_equals_continuous_response_to_held_force(system, dt_s, rng):
    for name, force in force_signals(dt_s, rng).items():
        x = run_filter(system, dt_s, force)
        reference = held_response(force, dt_s, system)
        assert rel_error(x, reference) < 1e-6, (name, rel_error(x, reference))
        # second, independent reference: lsim with a zero-order hold on a 10x finer grid
        fine = 10
        t_fine = dt_s / fine * np.arange(N_SAMPLES * fine + 1)
        u_fine = np.append(np.repeat(force, fine), force[-1])
        _, y_fine, _ = signal.lsim(state_space(system), u_fine, t_fine, interp=False)
        assert rel_error(x, y_fine[fine::fine]) < 1e-6, name


@pytest.mark.parametrize('system', [(0.0, 50.0, 50.0), (2.0, 20.0, 100.0)],
                         ids=['first_order', 'second_order'])
def test_euler_and_tustin_miss_the_held_force_response(system, dt_s, rng):
    ss = state_space(system)
    for name, force in force_signals(dt_s, rng).items():
        truth_next = held_response(force, dt_s, system)           # x((k+1) dt)
        truth_now = np.concatenate(([0.0], truth_next[:-1]))       # x(k dt)
        errors = {}
        for method in ('zoh', 'euler', 'bilinear'):
            a, b, c, d, dt = signal.cont2discrete(ss, dt_s, method=method)
            _, y, _ = signal.dlsim((a, b, c, d, dt), force)
            y = y[:, 0]
            # y[k] estimates x(k dt); give Tustin its best alignment too
            errors[method] = min(rel_error(y, truth_now), rel_error(y, truth_next))
        assert errors['zoh'] < 1e-9, (name, errors)
        assert errors['euler'] > 1e-4, (name, errors)
        assert errors['bilinear'] > 1e-4, (name, errors)


@pytest.mark.parametrize('mass', [0.0, 2.0])
def test_stiffness_change_mid_sinusoid_keeps_the_state(mass, dt_s):
    before = AxisImpedance(stiffness=50.0, damping=20.0 if mass else 50.0, mass=mass)
    after = AxisImpedance(stiffness=250.0, damping=before.damping, mass=mass)
    check_impedance('y', before)
    check_impedance('y', after)
    t = dt_s * np.arange(600)
    force = 8.0 * np.sin(2.0 * np.pi * 0.5 * t)
    switch = 173
    filt = ImpedanceFilter1D(before, dt_s)
    x_before = [filt.update(f) for f in force[:switch]]
    state_at_switch = filt.state
    filt.set_impedance(after)
    assert filt.state[0] == state_at_switch[0]                 # x_i does not jump
    if mass > 0.0:
        assert filt.state[1] == state_at_switch[1]             # nor does its velocity
    else:                                                      # re-derived: v = (F - K x)/C
        v = (force[switch - 1] - 250.0 * state_at_switch[0]) / before.damping
        assert filt.state[1] == pytest.approx(v, rel=1e-12)
    x_after = np.array([filt.update(f) for f in force[switch:]])

    fresh = ImpedanceFilter1D(after, dt_s)
    fresh.reset(*state_at_switch)
    x_fresh = np.array([fresh.update(f) for f in force[switch:]])
    np.testing.assert_allclose(x_after, x_fresh, rtol=0.0, atol=1e-15)

    # independently: the continuous new system from the state at the switch, force held
    system = (after.mass, after.damping, after.stiffness)
    x0 = list(state_at_switch) if mass > 0.0 else [state_at_switch[0]]
    t_rest = dt_s * np.arange(len(force) - switch + 1)
    u_rest = np.append(force[switch:], force[-1])
    _, y, _ = signal.lsim(state_space(system), u_rest, t_rest, X0=x0, interp=False)
    assert rel_error(x_after, y[1:]) < 1e-9

    # continuity across the switch: a step of at most v_max dt (M = 0: the velocity may
    # change at once), or with an unchanged velocity, a change of step of a_max dt^2 (M > 0)
    x_all = np.concatenate((x_before, x_after))
    steps = np.diff(x_all)
    x_max = np.max(np.abs(x_all))
    if mass == 0.0:
        v_max = (8.0 + 250.0 * x_max) / before.damping
        assert abs(steps[switch - 1]) <= v_max * dt_s
    else:
        v_max = np.max(np.abs(steps)) / dt_s
        a_max = (8.0 + 250.0 * x_max + before.damping * v_max) / mass
        assert abs(steps[switch - 1] - steps[switch - 2]) <= a_max * dt_s ** 2
    assert abs(steps[switch - 1]) < 0.02 * x_max
    # and afterwards the stiffer spring's steady amplitude, 8 N / |K - M w^2 + j C w|
    omega = 2.0 * np.pi * 0.5
    amplitude = 8.0 / abs(250.0 - mass * omega ** 2 + 1j * after.damping * omega)
    assert 0.5 * np.ptp(x_after[150:]) == pytest.approx(amplitude, rel=0.02)


def test_constant_force_settles_on_the_spring(dt_s):
    filt = ImpedanceFilter(dt_s, {'x': AxisImpedance(100.0, 50.0),
                                  'y': AxisImpedance(200.0, 50.0)})
    for _ in range(3000):                       # 30 s, 60 time constants of C/K = 0.5 s
        xi_x, xi_y = filt.update(10.0, -10.0)
    assert xi_x == pytest.approx(0.10, abs=1e-9)   # 10 N / 100 N/m, moves with the force
    assert xi_y == pytest.approx(-0.05, abs=1e-9)  # -10 N / 200 N/m
    assert filt.state('x')[1] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(filt.offset, [0.10, -0.05], atol=1e-9)
    filt.reset()
    np.testing.assert_array_equal(filt.offset, [0.0, 0.0])


def test_second_order_settles_and_rings_at_its_natural_frequency(dt_s):
    imp = AxisImpedance(stiffness=100.0, damping=10.0, mass=2.0)   # wn = 7.07 rad/s
    filt = ImpedanceFilter1D(imp, dt_s)
    x = np.array([filt.update(10.0) for _ in range(4000)])
    assert x[-1] == pytest.approx(0.10, abs=1e-6)
    zeta = 10.0 / (2.0 * math.sqrt(100.0 * 2.0))
    overshoot = math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta ** 2))
    assert np.max(x) == pytest.approx(0.10 * (1.0 + overshoot), rel=2e-3)


def test_bad_force_leaves_the_state_alone(dt_s):
    filt = ImpedanceFilter(dt_s)
    filt.update(5.0, 5.0)
    before = filt.offset
    for bad in (math.nan, math.inf):
        with pytest.raises(ForceInputError):
            filt.update(1.0, bad)
    np.testing.assert_array_equal(filt.offset, before)


# -- the guard ---------------------------------------------------------------------------

ACCEPTED_EDGES = [
    AxisImpedance(stiffness=0.0, damping=10.0),
    AxisImpedance(stiffness=500.0, damping=500.0),
    AxisImpedance(stiffness=50.0, damping=10.0),
    AxisImpedance(stiffness=50.0, damping=500.0, mass=0.0),
    AxisImpedance(stiffness=50.0, damping=10.0, mass=20.0),
    MINIMUM_USABLE,
]


@pytest.mark.parametrize('imp', ACCEPTED_EDGES)
def test_range_edges_are_accepted(imp):
    check_impedance('x', imp)


@pytest.mark.parametrize('field, value, text', [
    ('stiffness', -1e-3, '[0, 500] N/m'),
    ('stiffness', 500.001, '[0, 500] N/m'),
    ('damping', 9.999, '[10, 500] N·s/m'),
    ('damping', 500.001, '[10, 500] N·s/m'),
    ('mass', -1e-3, '[0, 20] kg'),
    ('mass', 20.001, '[0, 20] kg'),
    ('stiffness', math.nan, 'not a finite number'),
    ('damping', math.inf, 'not a finite number'),
    ('mass', -math.inf, 'not a finite number'),
    ('stiffness', math.inf, 'not a finite number'),
    ('damping', math.nan, 'not a finite number'),
    ('mass', math.nan, 'not a finite number'),
])
def test_out_of_range_and_non_finite_values_are_refused(field, value, text):
    values = {'stiffness': 50.0, 'damping': 500.0, 'mass': 0.0}
    values[field] = value
    with pytest.raises(AdmittanceConfigError) as err:
        check_impedance('y', AxisImpedance(**values))
    message = str(err.value)
    assert f'{field}.y = {value!r}' in message
    assert text in message


def test_the_8_hz_example_is_refused_with_its_pole():
    imp = AxisImpedance(stiffness=500.0, damping=10.0, mass=0.0)
    assert fastest_pole_hz(imp) == pytest.approx(500.0 / (2.0 * math.pi * 10.0), rel=1e-12)
    with pytest.raises(AdmittanceConfigError) as err:
        check_impedance('x', imp)
    message = str(err.value)
    assert '7.96 Hz' in message
    assert 'limits.max_pole_hz = 2 Hz' in message
    assert 'stiffness.x' in message and 'damping.x' in message
    check_impedance('x', imp, max_pole_hz=8.0)                 # 7.96 Hz < 8 Hz: accepted
    # just either side of the 2 Hz default: K/C = 4 pi
    check_impedance('x', AxisImpedance(stiffness=4.0 * math.pi * 10.0 * 0.999, damping=10.0))
    with pytest.raises(AdmittanceConfigError):
        check_impedance('x', AxisImpedance(stiffness=4.0 * math.pi * 10.0 * 1.001, damping=10.0))


def test_a_light_mass_has_a_fast_pole_and_is_refused():
    imp = AxisImpedance(stiffness=50.0, damping=50.0, mass=0.5)   # pole near -C/M = -100 rad/s
    assert fastest_pole_hz(imp) == pytest.approx(
        np.max(np.abs(np.roots([0.5, 50.0, 50.0]))) / (2.0 * math.pi))
    assert fastest_pole_hz(imp) > 15.0
    with pytest.raises(AdmittanceConfigError, match='fastest pole at 15.75 Hz'):
        check_impedance('y', imp)
    # underdamped: the pole modulus is the natural frequency sqrt(K/M)
    assert fastest_pole_hz(AxisImpedance(100.0, 10.0, 2.0)) == pytest.approx(
        math.sqrt(50.0) / (2.0 * math.pi), rel=1e-12)


@pytest.mark.parametrize('bad', [0.0, -1.0, math.nan, math.inf])
def test_bad_max_pole_limit_is_refused(bad):
    with pytest.raises(AdmittanceConfigError, match='limits.max_pole_hz'):
        check_impedance('x', MINIMUM_USABLE, max_pole_hz=bad)


def test_paper_presets_load_and_pass_the_guard(config_dir):
    table = {1: (50, 50, 8), 2: (170, 50, 8), 3: (50, 170, 8), 4: (250, 250, 15),
             5: (130, 130, 12)}
    for test, (k, c, amplitude) in table.items():
        path = config_dir / 'impedance' / f'test{test}.yaml'
        text = path.read_text(encoding='utf-8')
        assert f'±{amplitude} N' in text
        params = yaml.safe_load(text)['pneubot_admittance']['ros__parameters']
        for axis in ('x', 'y'):
            imp = AxisImpedance(params['stiffness'][axis], params['damping'][axis],
                                params['mass'][axis])
            assert (imp.stiffness, imp.damping, imp.mass) == (k, c, 0.0)
            assert isinstance(params['stiffness'][axis], float)   # a double parameter
            check_impedance(axis, imp)


def test_set_axis_validates_before_applying(dt_s):
    filt = ImpedanceFilter(dt_s)
    for _ in range(50):
        filt.update(8.0, 8.0)
    state = filt.state('x')
    with pytest.raises(AdmittanceConfigError, match='7.96 Hz'):
        filt.set_axis('x', AxisImpedance(500.0, 10.0))
    assert filt.params('x') == MINIMUM_USABLE
    assert filt.state('x') == state
    filt.set_axis('x', AxisImpedance(170.0, 50.0))
    assert filt.params('x') == AxisImpedance(170.0, 50.0)
    assert filt.state('x')[0] == state[0]
    with pytest.raises(AdmittanceConfigError):
        filt.set_axis('z', MINIMUM_USABLE)


def test_validate_parameters_checks_the_combined_set(dt_s):
    filt = ImpedanceFilter(dt_s)
    assert filt.validate_parameters({'stiffness.y': 170.0}) == {
        'y': AxisImpedance(170.0, 50.0, 0.0)}
    assert filt.params('y') == MINIMUM_USABLE                   # nothing applied
    # each value alone is in range; together the pole is at 7.96 Hz
    with pytest.raises(AdmittanceConfigError, match='7.96 Hz'):
        filt.validate_parameters({'stiffness.x': 500.0, 'damping.x': 10.0})
    with pytest.raises(AdmittanceConfigError, match=r'damping.y = 5.0 N·s/m: allowed range'):
        filt.validate_parameters({'damping.y': 5.0})
    with pytest.raises(AdmittanceConfigError, match="'stiffness.z' is not an impedance"):
        filt.validate_parameters({'stiffness.z': 100.0})


def test_ill_posed_filter_is_refused(dt_s):
    with pytest.raises(AdmittanceConfigError, match='damping must be > 0 when mass is 0'):
        ImpedanceFilter1D(AxisImpedance(50.0, 0.0, 0.0), dt_s)
    with pytest.raises(AdmittanceConfigError, match='dt_s'):
        ImpedanceFilter1D(MINIMUM_USABLE, 0.0)
