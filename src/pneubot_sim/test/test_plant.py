"""Unit tests of the ROS-free plant: physics, linkage, valves, sensors, config checks.

Each test states its tolerance; the numbers measured when they were written
are in the comments.
"""

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from pneubot_description.model import JOINT_NAMES
from pneubot_sim.plant import Plant, PlantConfig, SimConfigError, load_plant_config

G = 9.81  # m/s^2, pinocchio's default gravity (along -z of base_link)


# ---------------------------------------------------------------------------
# Rigid-body dynamics
# ---------------------------------------------------------------------------

def test_energy_conserved_without_actuators_friction_and_limits(quiet_plant):
    """Free swing from a non-equilibrium pose: symplectic Euler at 1 kHz keeps the energy.

    Tolerance: the largest deviation of E = T + V from its start over 2 s,
    relative to the largest kinetic energy reached, < 0.5 %
    (measured 0.09 %: 5 mJ against a kinetic energy of 6.0 J).
    """
    plant = quiet_plant()
    plant.actuators_enabled = False     # no cylinder force, hence no cylinder friction either
    plant.limits_enabled = False
    plant.reset([0.2, 0.3, -1.2])       # off balance: the arm falls and swings
    e0 = plant.energy()
    energies, kinetic = [], []
    for _ in range(200):                # 2 s at 100 Hz, 10 physics steps each
        plant.step_control(np.zeros(3))
        energies.append(plant.energy())
        kinetic.append(0.5 * plant.qd @ plant.model.mass_matrix(plant.q) @ plant.qd)
    drift = np.max(np.abs(np.array(energies) - e0))
    swing = max(kinetic)
    print(f'energy drift {drift * 1e3:.2f} mJ over 2 s, max kinetic {swing:.2f} J '
          f'({100 * drift / swing:.3f} %)')
    assert swing > 1.0                   # it really moved
    assert drift < 0.005 * swing


def _urdf_bodies(urdf_path):
    """Hand reading of the URDF text (no pinocchio): per link, the bodies rigidly
    attached to it as (mass kg, position along the link's x in m).

    The arm's bodies hang on chains of fixed joints along x with no rotation,
    so a body's position is the sum of the fixed-joint and inertial x offsets.
    """
    root = ET.parse(urdf_path).getroot()
    fixed_parent = {}
    for joint in root.findall('joint'):
        if joint.get('type') == 'fixed':
            xyz = [float(v) for v in joint.find('origin').get('xyz').split()]
            fixed_parent[joint.find('child').get('link')] = (joint.find('parent').get('link'), xyz[0])
    bodies = {}
    for link in root.findall('link'):
        inertial = link.find('inertial')
        if inertial is None:
            continue
        origin = inertial.find('origin')
        x = float(origin.get('xyz').split()[0]) if origin is not None else 0.0
        name = link.get('name')
        while name in fixed_parent:
            name, dx = fixed_parent[name]
            x += dx
        bodies.setdefault(name, []).append((float(inertial.find('mass').get('value')), x))
    l2 = float(root.find("joint[@name='joint3']/origin").get('xyz').split()[0])
    return bodies, l2


@pytest.mark.parametrize('q', [[0.3, 0.5, -1.4], [0.0, 0.7380294, -1.9133967], [-0.2, 1.2, -2.2]])
def test_gravity_with_counterbalance_matches_hand_computation(model, q):
    """g(q) from pinocchio equals the hand sum of mass moments from the URDF.

    joint3 carries link3 (1.2 kg at +0.20 m), the sensor (0.4 kg at +0.40 m) and
    the counterweight (2.5 kg at -0.12 m): S3 = 0.10 kg m, so
    g3 = G S3 cos(q2 + q3); g2 = G (S2 + m3 l2) cos(q2) + g3, with S2 the link2
    moments (link2 and its counterweight) and m3 the mass joint3 carries. Both
    joints keep a gravity load (the counterweights do not cancel it).
    Tolerance 1e-9 N m.
    """
    q = np.asarray(q)
    bodies, l2 = _urdf_bodies(model.urdf_path)
    s2 = sum(m * x for m, x in bodies['link2'])
    s3 = sum(m * x for m, x in bodies['link3'])
    m3 = sum(m for m, _ in bodies['link3'])
    g3 = G * s3 * math.cos(q[1] + q[2])
    g2 = G * (s2 + m3 * l2) * math.cos(q[1]) + g3
    np.testing.assert_allclose(model.gravity(q), [0.0, g2, g3], atol=1e-9)
    # Counterbalanced, not balanced: a residual load remains on joint2 and joint3 ...
    assert abs(s3) > 0.01 and abs(s2 + m3 * l2) > 0.01
    # ... and it is smaller than the load without the counterweights.
    assert abs(s3) < 1.2 * 0.20 + 0.4 * 0.40


def test_balance_voltage_holds_the_pose_and_zero_voltage_sags(make_plant, model):
    """At rest at a pose, u = balance_voltage(q) holds it; u = 0 lets the arm fall.

    Balance: |drift| < 1e-6 rad per joint over 1 s (measured 0). A 2 % error in
    the voltage already drifts more than 1e-4 rad (the balance is exact, not
    helped by friction). u = 0: joint2 falls > 0.1 rad and joint3 > 0.005 rad
    in 1 s (measured 0.29 and 0.015 rad).
    """
    q0 = np.array([0.0, 0.7380294, -1.9133967])
    u_bal = model.balance_voltage(q0)
    assert np.all(u_bal[1:] > 0.0)

    def drift(u):
        plant = make_plant()
        plant.reset(q0)
        for _ in range(100):
            plant.step_control(u)
        return plant.q - q0

    held = drift(u_bal)
    print(f'balance {u_bal} V: drift {held} rad; u = 0: {drift(np.zeros(3))} rad')
    assert np.max(np.abs(held)) < 1e-6
    assert np.max(np.abs(drift(0.98 * u_bal))) > 1e-4
    sag = drift(np.zeros(3))
    assert sag[1] < -0.1 and sag[2] < -0.005


# ---------------------------------------------------------------------------
# Cylinder linkage
# ---------------------------------------------------------------------------

def _hand_torque_arm(a, b, phi0, theta, h=1e-6):
    """Mount A at (a, 0) on the proximal ray, B at b (cos phi, sin phi); r = dl/dtheta
    by central difference."""
    def length(th):
        phi = th + phi0
        return math.hypot(b * math.cos(phi) - a, b * math.sin(phi))
    return (length(theta + h) - length(theta - h)) / (2 * h)


@pytest.mark.parametrize('theta3', [-2.3, -1.7, -1.1])
def test_torque_arm_matches_mount_triangle(model, quiet_plant, theta3):
    """plant.torque_arm(q) = Linkage.torque_arm = d|AB|/dtheta of the mount triangle, 1e-8 m.

    joint3: a = 0.06 m, b = 0.08 m, phi0 = 3.45 rad (config/robot.yaml).
    """
    plant = quiet_plant()
    q = np.array([0.3, 0.5, theta3])
    r_plant = plant.torque_arm(q)
    for i, name in enumerate(JOINT_NAMES):
        lk = model.linkages[name]
        hand = _hand_torque_arm(lk.a_m, lk.b_m, lk.phi0_rad, q[i])
        assert r_plant[i] == pytest.approx(hand, abs=1e-8)
        assert lk.torque_arm(q[i]) == pytest.approx(hand, abs=1e-8)
    lk3 = model.linkages['joint3']
    assert (lk3.a_m, lk3.b_m, lk3.phi0_rad) == (0.06, 0.08, 3.45)


def test_torque_arm_is_larger_for_negative_angles(model, quiet_plant):
    """About joint3's mid angle (-1.7 rad), r(mid - 0.5) > r(mid) > r(mid + 0.5)
    (measured 54.5, 43.6, 29.5 mm): the paper's larger gain for negative angles."""
    plant = quiet_plant()
    mid = 0.5 * (model.lower[2] + model.upper[2])
    r = [plant.torque_arm(np.array([0.0, 0.5, mid + d]))[2] for d in (-0.5, 0.0, 0.5)]
    print(f'joint3 torque arm at mid-0.5, mid, mid+0.5: {np.round(np.array(r) * 1e3, 1)} mm')
    assert r[0] > r[1] > r[2] > 0.0
    assert r[0] / r[2] > 1.5


# ---------------------------------------------------------------------------
# Valves
# ---------------------------------------------------------------------------

def test_pressures_clamp_to_atmosphere_and_supply(quiet_plant, model):
    """|u| = 1 V asks for P_eq +/- 2.45 MPa: each chamber ends at p_supply or p_atm, never beyond."""
    v = model.valves
    plant = quiet_plant()
    u = np.array([1.0, -1.0, 1.0])
    history = []
    for _ in range(5):                   # 50 ms, 25 valve time constants
        plant.step_control(u)
        history.append((plant.p1.copy(), plant.p2.copy()))
    for p1, p2 in history:
        assert np.all(p1 >= v.p_atm_pa - 1e-6) and np.all(p1 <= v.p_supply_pa + 1e-6)
        assert np.all(p2 >= v.p_atm_pa - 1e-6) and np.all(p2 <= v.p_supply_pa + 1e-6)
    p1, p2 = history[-1]
    np.testing.assert_allclose(p1, [v.p_supply_pa, v.p_atm_pa, v.p_supply_pa], rtol=1e-6)
    np.testing.assert_allclose(p2, [v.p_atm_pa, v.p_supply_pa, v.p_atm_pa], rtol=1e-6)


def test_valve_step_is_a_first_order_lag_after_the_transport_delay(quiet_plant, model):
    """Physics-rate step response (control at 1 kHz too, so each step is one physics step).

    Chamber 1 of joint3 after a 0.01 V step at t = 0:
    dP(t) = k_v du (1 - exp(-(t - d) / tau)) for t >= d, 0 before, with
    d = valve_delay_s = 1 ms and tau = valve_lag_s = 2 ms; 0.1 Pa.
    """
    plant = quiet_plant(control_rate_hz=1000.0, physics_rate_hz=1000.0)
    cfg = plant.cfg
    assert (cfg.valve_delay_s, cfg.valve_lag_s) == (0.001, 0.002)
    u0 = plant.u_applied.copy()
    p1_0, p2_0 = plant.p1.copy(), plant.p2.copy()
    du = np.array([0.0, 0.0, 0.01])
    dp_full = model.valves.pressure_gain_pa_per_v * du[2]   # 24.5 kPa
    for n in range(1, 16):
        plant.step_control(u0 + du)
        t = n * plant.dt_physics
        expect = dp_full * (1.0 - math.exp(-(t - cfg.valve_delay_s) / cfg.valve_lag_s)) \
            if t >= cfg.valve_delay_s else 0.0
        assert plant.p1[2] - p1_0[2] == pytest.approx(expect, abs=0.1), n
        assert plant.p2[2] - p2_0[2] == pytest.approx(-expect, abs=0.1), n
        assert plant.p1[:2] == pytest.approx(p1_0[:2], abs=1e-9)
    assert plant.p1[2] - p1_0[2] > 0.99 * dp_full


# ---------------------------------------------------------------------------
# Sensors
# ---------------------------------------------------------------------------

N_SAMPLES = 2000


def test_potentiometer_noise_statistics(make_plant):
    """At rest, 2000 samples: std within 10 % of sqrt(sigma^2 + res^2 / 12) (5.03e-4 rad),
    mean within 3 sigma / sqrt(n) (3.4e-5 rad) of the true angle, every reading a
    multiple of the resolution."""
    plant = make_plant(seed=7)
    cfg = plant.cfg
    q_true = plant.q.copy()
    meas = np.array([plant.sample().q_meas for _ in range(N_SAMPLES)])
    assert np.array_equal(plant.q, q_true)          # sampling does not move the arm
    sigma = math.sqrt(cfg.pot_noise_rad ** 2 + cfg.pot_resolution_rad ** 2 / 12.0)
    std = meas.std(axis=0, ddof=1)
    print(f'pot std {std} rad, expected {sigma:.3e}; mean error {meas.mean(axis=0) - q_true}')
    np.testing.assert_allclose(std, sigma, rtol=0.10)
    assert np.all(np.abs(meas.mean(axis=0) - q_true) < 3.0 * sigma / math.sqrt(N_SAMPLES))
    steps = meas / cfg.pot_resolution_rad
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    assert len(np.unique(meas[:, 2])) > 5                    # noisy, not a constant


def test_force_sensor_noise_and_bias(make_plant):
    """No applied force, 2000 samples: std within 10 % of force_noise_n (0.15 N), mean
    equal to force_bias_n (0.4, -0.3, 0.2) N within 3 sigma / sqrt(n) (0.01 N)."""
    plant = make_plant(seed=3)
    cfg = plant.cfg
    f = np.array([plant.sample().force_sensor for _ in range(N_SAMPLES)])
    print(f'force std {f.std(axis=0, ddof=1)} N, mean {f.mean(axis=0)} N')
    np.testing.assert_allclose(f.std(axis=0, ddof=1), cfg.force_noise_n, rtol=0.10)
    bound = 3.0 * cfg.force_noise_n / math.sqrt(N_SAMPLES)
    assert np.all(np.abs(f.mean(axis=0) - np.asarray(cfg.force_bias_n)) < bound)


def test_quantisation_is_the_resolution_step(quiet_plant):
    """Without noise, the reading is the true angle rounded to the nearest 0.2 mrad step."""
    plant = quiet_plant(pot_resolution_rad=0.0002)
    plant.reset([0.0, 0.50009, -1.70007])   # 2500.45 and -8500.35 steps
    q = plant.sample().q_meas
    np.testing.assert_allclose(q, [0.0, 0.5000, -1.7000], atol=1e-12)
    plant.reset([0.0, 0.50011, -1.70011])   # 2500.55 and -8500.55 steps
    np.testing.assert_allclose(plant.sample().q_meas, [0.0, 0.5002, -1.7002], atol=1e-12)


@pytest.mark.parametrize('crosstalk', [True, False])
def test_crosstalk_from_a_pure_reach_force_into_task_x(quiet_plant, model, crosstalk):
    """A pure task-y force of 20 N: with cross-talk on, the measured force rotated into
    the task frame (bias removed) has an x component (measured -0.85 N) equal to
    R (C (h e_z x f_s)) (1e-9 N); with cross-talk off it is 0 (1e-9 N) and
    y reads the 20 N."""
    plant = quiet_plant(crosstalk_enabled=crosstalk)
    cfg = plant.cfg
    f_task = np.array([0.0, 20.0, 0.0])
    plant.step_control(plant.u_applied, f_task)
    s = plant.sample()
    r_ts = model.rotation_task_sensor(s.q_true)
    measured_task = r_ts @ (s.force_sensor - np.asarray(cfg.force_bias_n))
    print(f'cross-talk {crosstalk}: measured task force {measured_task} N')
    if crosstalk:
        f_s = r_ts.T @ f_task
        moment = np.cross([0.0, 0.0, cfg.handle_offset_m], f_s)
        xt = np.vstack([np.asarray(cfg.crosstalk), np.zeros((1, 3))])
        expect = r_ts @ (f_s + xt @ moment)
        np.testing.assert_allclose(measured_task, expect, atol=1e-9)
        assert abs(measured_task[0]) > 0.5
    else:
        np.testing.assert_allclose(measured_task, f_task, atol=1e-9)


# ---------------------------------------------------------------------------
# Configuration checks
# ---------------------------------------------------------------------------

@pytest.mark.parametrize('overrides, named', [
    ({'physics_rate_hz': 1000.0, 'control_rate_hz': 300.0}, 'physics_rate_hz'),
    ({'physics_rate_hz': 950.0}, 'physics_rate_hz'),
    ({'pot_noise_rad': -1e-4}, 'pot_noise_rad'),
    ({'pot_resolution_rad': -1e-4}, 'pot_resolution_rad'),
    ({'force_noise_n': -0.1}, 'force_noise_n'),
    ({'crosstalk': [[0.0, 1.5], [1.0, 0.0]]}, 'crosstalk'),
    ({'crosstalk': [[0.0, 1.5, 0.0]]}, 'crosstalk'),
    ({'crosstalk': [[float('nan'), 1.5, 0.0], [1.0, 0.0, 0.0]]}, 'crosstalk'),
    ({'valve_lag_s': float('nan')}, 'valve_lag_s'),
    ({'control_rate_hz': float('nan')}, 'control_rate_hz'),
    ({'flow_damping_nm_s_per_rad': [12.75, float('nan'), 7.27]}, 'flow_damping_nm_s_per_rad'),
    ({'coulomb_n': [2.0, 2.0]}, 'coulomb_n'),
    ({'force_bias_n': [0.4, -0.3]}, 'force_bias_n'),
    ({'initial_q': [0.0, float('nan'), -1.9]}, 'initial_q'),
    ({'coulomb_v_eps_m_per_s': 0.0}, 'coulomb_v_eps_m_per_s'),
])
def test_config_validate_refuses_out_of_range(overrides, named):
    with pytest.raises(SimConfigError, match=named) as info:
        PlantConfig(**overrides).validate()
    assert isinstance(info.value, ValueError)
    print(info.value)


def test_config_refusal_names_value_unit_and_range():
    with pytest.raises(SimConfigError) as info:
        PlantConfig(pot_noise_rad=-1e-4).validate()
    text = str(info.value)
    assert 'pot_noise_rad' in text and '-0.0001' in text and 'rad' in text and '[0.0, 0.1]' in text


def test_plant_refuses_a_bad_config_and_the_shipped_one_loads(sim_yaml, tmp_path):
    with pytest.raises(SimConfigError, match='pot_noise_rad'):
        Plant(PlantConfig(pot_noise_rad=-1.0))
    cfg = load_plant_config(sim_yaml)
    assert (cfg.control_rate_hz, cfg.physics_rate_hz, cfg.substeps) == (100.0, 1000.0, 10)
    bad = tmp_path / 'sim.yaml'
    bad.write_text('plant:\n  pot_noise: 0.001\n')
    with pytest.raises(SimConfigError, match="unknown plant parameter 'pot_noise'"):
        load_plant_config(bad)


def test_crosstalk_refusal_shows_the_value():
    with pytest.raises(SimConfigError, match=r'crosstalk.*nan'):
        PlantConfig(crosstalk=[[float('nan'), 1.5, 0.0], [1.0, 0.0, 0.0]]).validate()


# ---------------------------------------------------------------------------
# Identification check: joint3 identifies as the paper's Eq. (1)
# ---------------------------------------------------------------------------

PAPER_A = (-1.76, 0.76)
PAPER_B = 0.0845
PI_KP = np.array([0.0, 1.0, 0.5])     # V/rad, weak PI on the linearised input (joint2, joint3)
PI_KI = np.array([0.0, 0.5, 0.3])     # V/(rad s)


def _identify_joint3(plant, model, seconds=20.0, amplitude_v=0.04, seed=0):
    """Closed-loop PRBS experiment on joint3 around a weak PI, as the paper did.

    The PI (and the PRBS on joint3) act on the linearised input u_des; the
    valves get u = u_des / g(theta) + u_g(theta) (the linearising element and
    the gravity balance), clipped to the valve range. The input fitted is
    u * g(theta), the control voltage times g, at 100 Hz; the structure is
    ARX na = 2, nb = 1, delay 2: y_k = -a1 y_{k-1} - a2 y_{k-2} + b u_{k-2}.
    The PRBS holds each level for 3 samples.
    """
    from pneubot_sim.batch import run_scenario
    q0 = np.array(model.ik(model.home_xy))
    q0[2] = model.linkages['joint3'].ref_rad           # -1.55 rad, where g = 1
    plant.reset(q0)
    n = int(round(seconds * plant.cfg.control_rate_hz))
    dt = 1.0 / plant.cfg.control_rate_hz
    levels = np.random.default_rng(seed).choice([-1.0, 1.0], n // 3 + 1)
    prbs = np.repeat(levels, 3)[:n] * amplitude_v
    g2, g3 = model.linkages['joint2'].gain, model.linkages['joint3'].gain
    u_lim = model.valves.u_limit_v
    state = {'k': 0, 'integral': np.zeros(3), 'u_des': [], 'clipped': 0}

    def controller(_t, sample):
        y = sample.q_meas
        e = q0 - y
        state['integral'] += e * dt
        u_des = PI_KP * e + PI_KI * state['integral']
        u_des[2] += prbs[state['k']]
        state['k'] += 1
        bal = model.balance_voltage(y)
        u = np.array([0.0, u_des[1] / g2(y[1]) + bal[1], u_des[2] / g3(y[2]) + bal[2]])
        u_out = np.clip(u, -u_lim, u_lim)
        state['clipped'] += int(np.any(u_out != u))
        state['u_des'].append(u_out[2] * g3(y[2]))
        return u_out

    out = run_scenario(plant, controller, seconds)
    u = np.array(state['u_des'])
    y = out['q_meas'][:, 2]
    phi = np.column_stack([-y[1:-1], -y[:-2], u[:-2]])
    theta = np.linalg.lstsq(phi, y[2:], rcond=None)[0]
    return theta, state['clipped'], seconds / out['wall_s']


def test_joint3_identifies_as_the_papers_model(make_plant, model):
    """From config/sim.yaml with its noise: a1, a2 within +/-0.05 of -1.76, 0.76,
    b within 15 % of 0.0845 (measured -1.757, 0.757, 0.0861); the valves never
    saturate in the experiment, and 1 + a1 + a2 ~ 0 (the integrator, 1e-2)."""
    plant = make_plant(seed=0)
    assert plant.cfg.pot_noise_rad > 0 and plant.cfg.pot_resolution_rad > 0
    (a1, a2, b), clipped, rtf = _identify_joint3(plant, model)
    print(f'identified a1 = {a1:.4f}, a2 = {a2:.4f}, b = {b:.4f} (paper -1.76, 0.76, 0.0845); '
          f'{rtf:.0f}x real time')
    assert clipped == 0
    assert a1 == pytest.approx(PAPER_A[0], abs=0.05)
    assert a2 == pytest.approx(PAPER_A[1], abs=0.05)
    assert b == pytest.approx(PAPER_B, rel=0.15)
    assert abs(1.0 + a1 + a2) < 1e-2


@pytest.mark.parametrize('crosstalk', [True, False])
def test_handle_weight_and_calibration_loads_read_through_the_moment_crosstalk(quiet_plant, model, crosstalk):
    """r = f + X m + b of every load beyond the gauges: the handle's weight at its centre of mass in
    two poses, and a known force at a jig point; sensor_model() states the same model."""
    plant = quiet_plant(crosstalk_enabled=crosstalk, handle_mass_kg=0.4, handle_com_m=[0.0, 0.01, 0.05])
    truth = plant.sensor_model()
    x = truth['moment_gain']
    assert np.any(x) == crosstalk and truth['handle_mass_kg'] == 0.4
    for q in ([0.0, 0.2, -1.9], [0.3, 1.1, -1.2]):
        plant.reset(q)
        rot = model.fk_frames(plant.q)[1].rotation
        w = rot.T @ np.array([0.0, 0.0, -0.4 * 9.80665])
        expected = w + x @ np.cross([0.0, 0.01, 0.05], w) + truth['bias_n']
        np.testing.assert_allclose(plant.sample().force_sensor, expected, atol=1e-9)
        force, point = np.array([5.0, -20.0, 3.0]), np.array([0.1, 0.0, 0.2])
        plant.set_calibration_loads([force], [point])
        fs = rot.T @ force
        np.testing.assert_allclose(plant.sample().force_sensor,
                                   expected + fs + x @ np.cross(point, fs), atol=1e-9)
        plant.set_calibration_loads(None)
    with pytest.raises(ValueError, match='calibration loads'):
        plant.set_calibration_loads([[1.0, 2.0, 3.0]], [[0.0, 0.0]])
    with pytest.raises(SimConfigError, match='handle_com_m'):
        PlantConfig(handle_com_m=[0.0, 0.0]).validate()
