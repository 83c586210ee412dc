"""Task-space mapping: demand by IK, nearest reachable point, tau_ex = J^T F by virtual work."""

import numpy as np
import pytest

from pneubot_admittance.errors import ForceInputError
from pneubot_admittance.mapping import TaskMapping
from pneubot_description.errors import UnreachableError


@pytest.fixture(scope='module')
def reachable_cloud(model):
    """Dense sample of the reachable set: a 500 x 500 joint grid mapped into the box, m."""
    q2, q3 = np.meshgrid(np.linspace(model.lower[1], model.upper[1], 500),
                         np.linspace(model.lower[2], model.upper[2], 500), indexing='ij')
    x = model.l2 * np.sin(q2) + model.l3 * np.sin(q2 + q3)
    y = model.l2 * np.cos(q2) + model.l3 * np.cos(q2 + q3)
    pts = np.column_stack((x.ravel(), y.ravel()))
    ws = model.workspace
    inside = ((pts[:, 0] >= ws['x_min']) & (pts[:, 0] <= ws['x_max'])
              & (pts[:, 1] >= ws['y_min']) & (pts[:, 1] <= ws['y_max']))
    # the vectorised closed form used here agrees with pinocchio's forward kinematics
    for i in (0, 1234, 99999, 249999):
        q = np.array([0.0, q2.ravel()[i], q3.ravel()[i]])
        assert np.allclose(model.fk(q), pts[i], atol=1e-12)
    return pts[inside]


def test_reachable_demand_is_reference_plus_offset_through_ik(model, mapping):
    res = mapping.demand([-0.10, 0.45], [0.02, 0.10])
    assert not res.limited and res.reason == ''
    assert res.commanded_xy == pytest.approx([-0.08, 0.55], abs=1e-12)
    assert model.fk(res.q) == pytest.approx([-0.08, 0.55], abs=1e-9)
    assert res.q[0] == model.hold_joint1
    assert res.q[2] < 0.0                                   # the configured elbow-up branch


def test_joint1_demand_is_the_hold_value(model):
    res = TaskMapping(model, joint1_rad=0.3).demand([-0.10, 0.45], [0.0, 0.0])
    assert res.q[0] == 0.3
    assert model.fk(res.q) == pytest.approx([-0.10, 0.45], abs=1e-9)   # task frame turns with joint1


@pytest.mark.parametrize('target, expected', [
    ((-0.10, 0.95), (-0.10, 0.70)),       # beyond y_max: clipped along y only
    ((-0.70, 0.45), (-0.45, 0.45)),       # below x_min
    ((0.60, 0.50), (0.35, 0.50)),         # above x_max
    ((-0.60, 0.10), (-0.45, 0.25)),       # beyond the corner (x_min, y_min)
])
def test_outside_the_box_the_demand_is_clamped_to_the_box(model, mapping, target, expected):
    assert mapping.is_reachable(expected)
    res = mapping.demand(target, (0.0, 0.0))
    assert res.limited and 'outside the workspace box' in res.reason
    assert res.commanded_xy == pytest.approx(expected, abs=1e-12)
    assert res.target_xy == pytest.approx(target, abs=1e-12)
    assert model.fk(res.q) == pytest.approx(expected, abs=1e-9)


def test_outside_the_box_and_past_the_joint_limits_is_held_inside_both(model, mapping):
    # (0.35, 0.25), the box corner, needs joint2 = 1.95 rad > 1.5 rad: the clip is not enough
    res = mapping.demand((0.50, 0.10), (0.0, 0.0))
    assert res.limited
    assert mapping.is_reachable(res.commanded_xy)
    assert res.commanded_xy[0] == pytest.approx(0.35, abs=1e-8)     # on the box's top edge
    assert res.q[1] == pytest.approx(model.upper[1], abs=1e-6)    # held on the joint2 limit
    assert model.fk(res.q) == pytest.approx(res.commanded_xy, abs=1e-9)


def test_nearest_reachable_point_matches_a_brute_force_search(model, mapping, reachable_cloud):
    rng = np.random.default_rng(7)
    targets = np.column_stack((rng.uniform(-0.8, 0.7, 120), rng.uniform(-0.1, 1.0, 120)))
    n_limited, gaps = 0, []
    for target in targets:
        res = mapping.demand(target, (0.0, 0.0))
        dist = float(np.linalg.norm(res.commanded_xy - target))
        brute = float(np.sqrt(np.min(np.sum((reachable_cloud - target) ** 2, axis=1))))
        # every cloud point is reachable, so the true minimum is <= brute: the mapping must be too
        assert dist <= brute + 1e-7, (target, dist, brute)
        gaps.append(brute - dist)
        assert res.limited == (dist > 0.0)
        # the held demand is really reachable: in the box, inside the joint limits, fk-consistent
        assert mapping.is_reachable(res.commanded_xy)
        assert np.all(res.q[1:] >= model.lower[1:]) and np.all(res.q[1:] <= model.upper[1:])
        assert model.fk(res.q) == pytest.approx(res.commanded_xy, abs=1e-9)
        n_limited += res.limited
    assert n_limited > 60                     # the sample exercises the limiting path
    assert max(gaps) < 3e-3                   # and the brute force is fine enough to compare


def test_unreachable_point_inside_the_box_is_held_on_the_reach_boundary(model, mapping):
    # (-0.45, 0.70) is in the box but 0.832 m from the shoulder; the longest reach is set by
    # the joint3 limit (the elbow straightens to q3 = -0.9 rad): 2 l cos(0.45) = 0.720 m
    target = np.array([-0.45, 0.70])
    res = mapping.demand(target, (0.0, 0.0))
    assert res.limited and 'from the shoulder' in res.reason
    r_max = np.sqrt(model.l2 ** 2 + model.l3 ** 2 + 2 * model.l2 * model.l3 * np.cos(model.upper[2]))
    assert r_max == pytest.approx(0.7204, abs=1e-4)
    assert res.q[2] == pytest.approx(model.upper[2], abs=1e-9)
    # the nearest point of that circle lies on the ray to the target
    assert res.commanded_xy == pytest.approx(target / np.linalg.norm(target) * r_max, abs=1e-6)
    assert mapping.is_reachable(res.commanded_xy)


def test_seed_does_not_change_the_nearest_point(mapping):
    target = (0.34, 0.69)
    free = mapping.demand(target, (0.0, 0.0))
    seeded = mapping.demand(target, (0.0, 0.0), q_seed=free.q + [0.0, 0.05, -0.05])
    assert seeded.commanded_xy == pytest.approx(free.commanded_xy, abs=1e-7)


def test_non_finite_inputs_raise_the_model_error(mapping):
    with pytest.raises(UnreachableError, match='offset'):
        mapping.demand([0.0, 0.45], [float('nan'), 0.0])
    assert not mapping.is_reachable([float('inf'), 0.45])


@pytest.mark.parametrize('q', [[0.0, 0.7380294, -1.9133967], [0.0, 0.2, -1.2], [0.0, 1.1, -2.3]])
@pytest.mark.parametrize('force', [(0.0, 10.0), (10.0, 0.0), (-3.0, 7.5)])
def test_external_torque_is_j_transpose_f_by_virtual_work(model, mapping, q, force):
    q = np.array(q)
    tau = mapping.external_torques(q, force)
    assert tau[0] == 0.0                                   # joint1 is not driven by the plane force
    h = 1e-6
    for i in (1, 2):
        dq = np.zeros(3)
        dq[i] = h
        dp = (model.fk(q + dq) - model.fk(q - dq)) / (2.0 * h)   # pinocchio FK, not the Jacobian
        assert tau[i] == pytest.approx(float(np.dot(force, dp)), rel=1e-6, abs=1e-8)


def test_external_torque_signs_at_home(model, mapping):
    q = model.ik(model.home_xy)
    x_end, y_end = model.home_xy
    # y = l2 cos q2 + l3 cos(q2 + q3), so dy/dq2 = -x: a 10 N push outward (+y) at the home
    # end-point, 0.10 m below the shoulder, turns joint2 toward positive angles by 1.0 N·m
    tau = mapping.external_torques(q, (0.0, 10.0))
    assert tau[1] == pytest.approx(-x_end * 10.0, rel=1e-9) and tau[1] > 0.0
    # x = l2 sin q2 + l3 sin(q2 + q3), so dx/dq2 = y: a push down (-x) loads joint2 by -y F
    tau_down = mapping.external_torques(q, (-10.0, 0.0))
    assert tau_down[1] == pytest.approx(-y_end * 10.0, rel=1e-9)
    assert tau_down[2] < 0.0


def test_external_torque_refuses_non_finite(mapping):
    with pytest.raises(ForceInputError, match='force_task_xy'):
        mapping.external_torques([0.0, 0.7, -1.9], [float('nan'), 0.0])
