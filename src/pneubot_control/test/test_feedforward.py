"""Inverse-dynamics feed-forward: the torque against pinocchio and the damping of an ARX model."""
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pneubot_control.errors import ControlConfigError
from pneubot_control.feedforward import (InverseDynamicsFeedforward, damping_from_arx,
                                         inverse_dynamics_torque)
from pneubot_control.servo import ServoConfig
from pneubot_description.model import RobotModel


@pytest.fixture(scope='module')
def model():
    return RobotModel.load()


def _lagrange_torque(model, q, qd, qdd):
    """M(q) qdd + C(q, qd) qd + g(q) from CRBA, the Coriolis matrix and the gravity vector."""
    pm, data = model.model, model.model.createData()
    m = pin.crba(pm, data, q)
    m = np.triu(m) + np.triu(m, 1).T
    c = pin.computeCoriolisMatrix(pm, data, q, qd)
    return m @ qdd + c @ qd + pin.computeGeneralizedGravity(pm, data, q)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=9, max_size=9))
def test_torque_is_the_rigid_body_dynamics_of_the_motion(model, x):
    q = np.array([0.3 * x[0], 0.5 + 0.6 * x[1], -1.7 + 0.6 * x[2]])
    qd, qdd = 2.0 * np.array(x[3:6]), 5.0 * np.array(x[6:9])
    tau = inverse_dynamics_torque(model, q, qd, qdd)
    np.testing.assert_allclose(tau, pin.rnea(model.model, model.model.createData(), q, qd, qdd),
                               atol=1e-10)
    np.testing.assert_allclose(tau, _lagrange_torque(model, q, qd, qdd), atol=1e-9)
    # At rest it is the gravity torque the servo already feeds forward.
    np.testing.assert_allclose(inverse_dynamics_torque(model, q, np.zeros(3), np.zeros(3)),
                               model.gravity(q), atol=1e-12)
    # Linear in the acceleration, with the mass matrix as the slope.
    step = inverse_dynamics_torque(model, q, qd, qdd + np.array([0.0, 1.0, 0.0])) - tau
    np.testing.assert_allclose(step, model.mass_matrix(q)[:, 1], atol=1e-10)


def test_known_inputs_and_damping(model):
    q = np.array([0.0, 0.738, -1.913])
    qd = np.array([0.0, 0.3, -0.5])
    qdd = np.array([0.0, 1.0, 2.0])
    tau = inverse_dynamics_torque(model, q, qd, qdd)
    with_d = inverse_dynamics_torque(model, q, qd, qdd, damping_nm_s_per_rad=[1.0, 12.75, 7.27])
    np.testing.assert_allclose(with_d - tau, [0.0, 12.75 * 0.3, -7.27 * 0.5], atol=1e-12)
    ff = InverseDynamicsFeedforward(model, ('joint2', 'joint3'), damping_nm_s_per_rad=(12.75, 7.27))
    np.testing.assert_allclose(ff.torque(q[1:], qd[1:], qdd[1:]),
                               inverse_dynamics_torque(model, q, qd, qdd, [0.0, 12.75, 7.27])[1:],
                               atol=1e-12)
    np.testing.assert_allclose(ff.motion_torque(q[1:], np.zeros(2), np.zeros(2)), 0.0, atol=1e-12)
    k_tau = np.array([model.torque_per_volt(j) for j in ('joint2', 'joint3')])
    np.testing.assert_allclose(ff.volts(q[1:], qd[1:], qdd[1:]) * k_tau, ff.torque(q[1:], qd[1:], qdd[1:]))
    with pytest.raises(ControlConfigError, match='dynamics_damping_nm_s_per_rad'):
        InverseDynamicsFeedforward(model, ('joint2', 'joint3'), damping_nm_s_per_rad=(-1.0, 0.0))
    with pytest.raises(ControlConfigError, match="'joint9' is not a joint"):
        InverseDynamicsFeedforward(model, ('joint9',))
    with pytest.raises(ControlConfigError, match='dynamics_damping_nm_s_per_rad'):
        ServoConfig(dynamics_damping_nm_s_per_rad=(1.0, 2.0)).validate()


def test_damping_from_the_papers_joint3_model():
    # Eq. (1): 0.0845 / (0.24 * 0.01) = 35.2 rad/s per V.
    assert damping_from_arx([-1.76, 0.76], [0.0845], 0.01, 219.0) == pytest.approx(219.0 / 35.2083, rel=1e-4)
    with pytest.raises(ControlConfigError, match='integrator'):
        damping_from_arx([-1.5, 0.6], [0.1], 0.01, 219.0)
