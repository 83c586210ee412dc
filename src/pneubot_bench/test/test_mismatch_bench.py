"""Experiment 11's grid, supervised loop and verdicts, on a few grid points (docs/method.md,
"A plant that differs from its model")."""
import numpy as np
import pytest

from pneubot_bench.context import Bench
from pneubot_bench.loops import TrackingLoop, extend_retract
from pneubot_bench.mismatch_experiments import (ADAPTIVE, INTEGRAL, MISMATCH_CONTROLLERS, T0_S, _integral_radius,
                                                tracking_run)
from pneubot_bench.mismatch_grid import LEVELS, Combination, mismatch_grid, run_supervised, tracking_figures
from pneubot_sim.batch import run_scenario

PP = 'pole placement 0.3±0.05i'


@pytest.fixture(scope='module')
def bench(tmp_path_factory):
    return Bench(quick=True, out=str(tmp_path_factory.mktemp('bench')), seed=0)


@pytest.mark.parametrize('quick, size', [(True, 10), (False, 28)])
def test_grid_is_fixed_and_puts_each_factor_at_both_levels(quick, size):
    """10 (quick: no one-at-a-time plants) or 28 distinct plants, the same on every call; matched
    carries no arm, every other plant the 1 kg arm; each factor takes both its levels somewhere, and
    the corners are balanced (each factor at its high level in half of them)."""
    grid = mismatch_grid(quick)
    assert grid == mismatch_grid(quick)
    assert len(grid) == size and len({c.label for c in grid}) == size
    assert grid[0].overrides()['arm_mass_kg'] == 0.0 and all(c.arm_kg == 1.0 for c in grid[1:])
    corners = [c for c in grid if c.name.startswith('corner')]
    for factor, (lo, hi) in LEVELS.items():
        values = [getattr(c, factor) for c in grid]
        assert lo in values and hi in values, factor
        assert sum(getattr(c, factor) == hi for c in corners) == len(corners) // 2, factor


def test_matched_plant_gives_experiment_4s_figure(bench):
    """The matched grid point, supervised, is experiment 4's run of the paper's pole placement (the same
    plant, servo, trajectory and seed through run_scenario): worst error within 0.05 mm (the only
    difference: the supervisor's float value, from the measured angle, holds the first 10 ms)."""
    traj, ref_fn = extend_retract(bench, 1, T0_S)
    loop = TrackingLoop(bench.model, bench.servo_config(**MISMATCH_CONTROLLERS[PP]), ref_fn)
    out = run_scenario(bench.plant(), loop, T0_S + traj.duration_s)
    sel = out['t'] >= T0_S
    exp4 = 1e3 * float(np.linalg.norm(out['endpoint'] - np.array(loop.log_ref), axis=1)[sel].max())
    grid = tracking_run(bench, mismatch_grid()[0], PP, 1)
    print(f'experiment 4 {exp4:.3f} mm, matched grid point {grid["worst_mm"]:.3f} mm')
    assert 3.0 < exp4 < 5.0
    assert grid['worst_mm'] == pytest.approx(exp4, abs=0.05)
    assert not grid['unstable'] and not grid['stopped']


def test_heavier_links_raise_the_pids_error_and_integral_action_removes_it(bench):
    """Heavier links (no arm), the nominal model's gravity feed-forward short by the extra weight: the
    PID's RMS error rises with the scale (1, 1.2, 1.5; measured 2.73, 2.78, 3.03 mm) and its worst error
    at x1.5 by more than 1.5 mm (4.47 -> 6.43 mm; at x1.2 the start's sag stays below the move's peak
    lag); the integral pole placement's worst error at x1.5 stays within 0.5 mm of matched (4.52, 4.59)."""
    runs = {(s, n): tracking_run(bench, Combination('heavy', links=s, arm_kg=0.0), n, 1)
            for s in (1.0, 1.2, 1.5) for n in ('PID', INTEGRAL) if n == 'PID' or s != 1.2}
    print({k: (round(r['worst_mm'], 3), round(r['rms_mm'], 3)) for k, r in runs.items()})
    pid_rms = [runs[(s, 'PID')]['rms_mm'] for s in (1.0, 1.2, 1.5)]
    assert pid_rms[0] < pid_rms[1] < pid_rms[2]
    assert runs[(1.5, 'PID')]['worst_mm'] > runs[(1.0, 'PID')]['worst_mm'] + 1.5
    assert abs(runs[(1.5, INTEGRAL)]['worst_mm'] - runs[(1.0, INTEGRAL)]['worst_mm']) < 0.5


def test_the_auxiliary_pole_gives_the_integral_design_its_delay_margin(bench):
    """The integral design's linear closed loop (A R + q^-d B S on the identified model): without the
    auxiliary pole its largest |root| is 0.69 on every joint as designed (the poles 0.5 ± 0.1i and H)
    and above 0.9 with one more sample of delay, the margin the delay plants ran out of; with it the
    oscillating roots stay below 0.875 with one more sample and the delay margin is 3.4 samples or more."""
    radius = _integral_radius(bench)
    for joint in bench.model.joint_names:
        plain, aux = radius[f'{joint} | none'], radius[f'{joint} | auxiliary pole']
        assert plain['nominal'] == pytest.approx(0.686, abs=0.005), joint
        assert 0.9 < plain['delay +1'] < 1.0 and plain['delay +2'] > 1.0, joint
        assert aux['oscillating +1'] < 0.875 and aux['delay +2'] < 0.953, joint
        assert aux['delay_margin_samples'] >= 3.4 > 2.0 > plain['delay_margin_samples'], joint


def test_the_integral_design_holds_one_extra_sample_of_delay_on_the_simulator(bench):
    """The plant that diverged without the auxiliary pole (one extra sample of delay, the 1 kg arm):
    the integral design tracks within 0.6 mm of its figure on the nominal plant (measured 5.01 and
    5.04 mm), unsaturated; and the self-tuning one, on this smooth trajectory never excited enough
    to update, is the fixed design: the same figure, no redesign."""
    grid = {c.name: c for c in mismatch_grid()}
    nominal = tracking_run(bench, grid['nominal'], INTEGRAL, 1)
    delayed = tracking_run(bench, grid['delay +1'], INTEGRAL, 1)
    adaptive = tracking_run(bench, grid['delay +1'], ADAPTIVE, 1)
    print(f'integral: nominal {nominal["worst_mm"]:.3f} mm, delay +1 {delayed["worst_mm"]:.3f} mm; self-tuning '
          f'{adaptive["worst_mm"]:.3f} mm, {adaptive["redesigns"]} redesigns')
    assert not delayed['unstable'] and not delayed['stopped'] and delayed['saturated_pct'] == 0.0
    assert delayed['worst_mm'] < nominal['worst_mm'] + 0.6 < 6.0
    assert adaptive['worst_mm'] == pytest.approx(delayed['worst_mm'], abs=1e-9) and adaptive['redesigns'] == 0


def _synthetic(u, err_mm, dt=0.01):
    n = len(u)
    t = np.arange(n) * dt
    endpoint = np.zeros((n, 2))
    endpoint[:, 1] = np.asarray(err_mm) * 1e-3
    return {'t': t, 'u': np.column_stack([np.zeros(n), u, u]), 'endpoint': endpoint, 'stop_s': None,
            'stop_reason': None}


def test_instability_verdict_on_divergence_and_persistent_saturation():
    """Verdicts on made-up runs of 2 s: 60 mm of error is diverged; 0.6 s at the limit in a row is
    persistent; chatter to the limit on every other sample (50 % of samples) is too; 0.3 s at the
    limit once, with 5 mm of error, is neither. Overshoot: 3 mm past the target after the move."""
    ref = np.zeros((200, 2))
    quiet = np.zeros(200)
    assert tracking_figures(_synthetic(quiet, np.full(200, 60.0)), ref, 0.0, 0.12, [])['unstable']
    held = quiet.copy()
    held[50:110] = 0.12
    r = tracking_figures(_synthetic(held, np.full(200, 5.0)), ref, 0.0, 0.12, [])
    assert r['unstable'] and r['longest_saturation_s'] == pytest.approx(0.6) and 'without a break' in r['why']
    chatter = np.where(np.arange(200) % 2 == 0, 0.12, -0.12)
    r = tracking_figures(_synthetic(chatter, np.full(200, 5.0)), ref, 0.0, 0.12, [])
    assert r['unstable'] and r['saturated_pct'] == pytest.approx(100.0)
    once = quiet.copy()
    once[50:80] = -0.12
    err = np.full(200, 5.0)
    err[120:] = 3.0
    r = tracking_figures(_synthetic(once, err), ref, 0.0, 0.12, [(1.2, 0.0, 1.0)])
    assert not r['unstable'] and r['worst_mm'] == pytest.approx(5.0) and r['overshoot_mm'] == pytest.approx(3.0)
    assert tracking_figures(_synthetic(once, err), ref, 0.0, 0.12, [(1.2, 0.0, -1.0)])['overshoot_mm'] == 0.0


def test_supervisor_on_the_loop_stops_a_nan_command_and_floats_the_arm(bench):
    """A controller answering NaN from t = 1 s: the supervisor latches at the first NaN command's
    sample (its reason names it), its state is not OK from then on, and after the 0.1 s ramp it
    applies the float value, within 10 mV of the balance voltage on this matched plant; before the
    NaN the commands pass unchanged."""
    plant = bench.plant()
    u_hold = plant.balance_voltage(plant.q)

    def controller(t, sample):
        return u_hold if t < 1.0 - 1e-9 else np.full(3, np.nan)

    out = run_supervised(bench.model, plant, controller, 1.5)
    assert out['stop_s'] == pytest.approx(1.0, abs=0.011)
    assert 'NaN' in out['stop_reason']
    assert out['ok'][:100].all() and not out['ok'][100:].any()
    np.testing.assert_allclose(out['u_applied'][50], u_hold, atol=1e-12)      # commands pass unchanged
    assert np.all(np.abs(out['u_applied'][-1] - u_hold) < 0.01)               # floating near the balance
