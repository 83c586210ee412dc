"""Experiment 11's machinery: the grid of mismatched plants, the supervised batch loop, the verdicts.

ROS-free. The plants differ from the controllers' model by the knobs of
:class:`pneubot_sim.plant.PlantConfig` (docs/method.md, "A plant that differs from its model"); the
controllers keep the nominal model. A run is the paper's tracking scenario (or the held impedance
test) on :class:`pneubot_sim.sim_cycle.SimCycle` with the safety supervisor of config/safety.yaml
deciding every valve output, as the sim node does in lockstep: the command answering sample k is
handed to the supervisor, which applies it from sample k+1 on.

Example
-------
>>> [c.name for c in mismatch_grid()][:3]
['matched', 'nominal', 'links x0.8']
>>> len(mismatch_grid(quick=True))
10
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

__all__ = ['ARM_NOMINAL_KG', 'LEVELS', 'DIVERGED_MM', 'PERSISTENT_SATURATION_S', 'SATURATED_SHARE',
           'Combination', 'mismatch_grid', 'run_supervised', 'tracking_figures']

#: kg, the patient's arm resting on the handle in every grid point but "matched": about the weight of
#: a forearm and hand that the handle carries for a passive patient. No controller models it.
ARM_NOMINAL_KG = 1.0
#: The two levels of each factor (low, high) about the nominal (docs/method.md).
LEVELS = {'links': (0.8, 1.2), 'arm': (0.8, 1.2), 'friction': (0.5, 2.0), 'valve': (0.8, 1.2),
          'delay': (0, 1), 'noise': (1.0, 2.0)}
_FIELD = {'links': 'link_mass_scale', 'arm': 'arm_mass_scale', 'friction': 'friction_scale',
          'valve': 'valve_gain_scale', 'delay': 'extra_delay_samples', 'noise': 'pot_noise_scale'}
_SHORT = {'links': 'm', 'arm': 'a', 'friction': 'f', 'valve': 'v', 'delay': 'd', 'noise': 'n'}

DIVERGED_MM = 50.0              # mm: an end-point error this large (5 x the floor) counts as diverged
PERSISTENT_SATURATION_S = 0.5   # s: a joint2/3 command held at the valve limit this long without a break
SATURATED_SHARE = 0.25          # share of the samples with joint2 or joint3 at the valve limit


@dataclass(frozen=True)
class Combination:
    """One plant of the grid: the factors' values (1 / 0 = nominal) and the arm's nominal mass (kg)."""

    name: str
    links: float = 1.0
    arm: float = 1.0
    friction: float = 1.0
    valve: float = 1.0
    delay: int = 0
    noise: float = 1.0
    arm_kg: float = ARM_NOMINAL_KG

    def overrides(self):
        """PlantConfig overrides of this plant (:func:`pneubot_bench.context.Bench.plant`)."""
        out = {_FIELD[f]: getattr(self, f) for f in _FIELD}
        out['link_mass_scale'] = [float(self.links)] * 3
        out['extra_delay_samples'] = int(self.delay)
        out['arm_mass_kg'] = float(self.arm_kg)
        return out

    @property
    def label(self):
        """Short text of the factors away from nominal, e.g. 'm1.2 f2 d1' (the figure's ticks)."""
        if self.arm_kg == 0.0:
            return 'matched'
        parts = [f'{_SHORT[f]}{getattr(self, f):g}' for f in _FIELD if getattr(self, f) != _nominal(f)]
        return ' '.join(parts) or 'nominal'


def _nominal(factor):
    return 0 if factor == 'delay' else 1.0


def _fractional_factorial(generators):
    """Two-level design of the six factors: the first ones in full, the rest as products of columns.

    ``generators``: for each factor not in the base, the base factors whose signs multiply to its.
    Returns a list of {factor: +1 or -1}.
    """
    factors = list(LEVELS)
    base = [f for f in factors if f not in generators]
    rows = []
    for k in range(2 ** len(base)):
        signs = {f: (1 if (k >> i) & 1 else -1) for i, f in enumerate(base)}
        for f, of in generators.items():
            signs[f] = int(np.prod([signs[g] for g in of]))
        rows.append({f: signs[f] for f in factors})
    return rows


def mismatch_grid(quick=False):
    """The fixed grid: matched, nominal (+ the arm), each factor alone at its two levels (full run
    only), and corners.

    Corners: a two-level fractional factorial of the six factors at their LEVELS; in the full run 16
    (links, arm, friction, valve in full; delay = links x arm x friction, noise = arm x friction x
    valve: resolution IV), in the quick one 8 (links, arm, friction in full; valve = links x arm,
    delay = links x friction, noise = arm x friction: resolution III). 28 plants, or 10 quick.
    """
    grid = [Combination('matched', arm_kg=0.0), Combination('nominal')]
    if not quick:
        # One at a time: links, arm, friction and valve at both levels, delay and noise at their one
        # level away from nominal: 10 plants.
        for f, (lo, hi) in LEVELS.items():
            for v in (lo, hi):
                if v != _nominal(f):
                    grid.append(Combination(f'{f} x{v:g}' if f != 'delay' else f'delay +{v}', **{f: v}))
    gens = ({'valve': ('links', 'arm'), 'delay': ('links', 'friction'), 'noise': ('arm', 'friction')} if quick
            else {'delay': ('links', 'arm', 'friction'), 'noise': ('arm', 'friction', 'valve')})
    for i, signs in enumerate(_fractional_factorial(gens)):
        vals = {f: LEVELS[f][0 if s < 0 else 1] for f, s in signs.items()}
        grid.append(replace(Combination(f'corner {i + 1}'), **vals))
    return grid


# ---------------------------------------------------------------------------------------- the loop

def _safety(model, dt_s):
    import yaml

    from pneubot_common.safety import SafetyConfig, SafetySupervisor, make_float_voltage
    from pneubot_description.model import JOINT_NAMES
    from pneubot_description.paths import resource_path
    with open(resource_path('config', 'safety.yaml'), encoding='utf-8') as f:
        cfg = SafetyConfig.from_dict(yaml.safe_load(f) or {})
    # The float value from the nominal model, as the sim node builds it (sim_node.py).
    return SafetySupervisor(cfg, list(JOINT_NAMES), make_float_voltage(model.balance_voltage, cfg.damping_v_per_rad_s),
                            period_s=dt_s)


def run_supervised(model, plant, controller, duration_s, patient=None):
    """Run ``controller(t_s, sample) -> u`` on ``plant`` through the safety supervisor, lockstep.

    Sample 0: the supervisor (not started) outputs the float value, takes the first command and is
    reset, as ``./pneubot up`` does; from then on each command answering sample k goes to
    :meth:`SimCycle.on_command` and :meth:`SimCycle.decide` applies it from sample k+1. Returns a
    dict of arrays: t, endpoint (m), u (the commands, V), u_applied (V), force_sensor (N), ok
    (supervisor state OK after the sample), and stop_s / stop_reason (first latch, or None).
    """
    from pneubot_common.safety import SafetyState
    from pneubot_description.model import JOINT_NAMES
    from pneubot_sim.patient import Patient
    from pneubot_sim.sim_cycle import SimCycle
    dt = plant.dt_control
    core = SimCycle(model, plant, patient or Patient(), _safety(model, dt), JOINT_NAMES, dt, lockstep=True)
    names, ages = list(JOINT_NAMES), [0.0, 0.0, 0.0]
    n = int(round(duration_s / dt))
    out = {k: np.zeros((n, 3)) for k in ('u', 'u_applied', 'force_sensor')}
    out.update(t=np.zeros(n), endpoint=np.zeros((n, 2)), ok=np.zeros(n, dtype=bool), stop_s=None, stop_reason=None)
    now = 0.0
    for k in range(n):
        if k:
            now = core.integrate(now)
        s = core.sample(now)
        state = core.decide(now, s)
        u = np.asarray(controller(now, s), dtype=float)
        core.on_command(now, now, names, u.tolist(), ages)
        if k == 0:
            core.safety.reset(now)
        ok = core.safety.state == SafetyState.OK
        if not ok and out['stop_s'] is None and k:
            out['stop_s'], out['stop_reason'] = now, core.safety.reason
        out['t'][k], out['endpoint'][k], out['u'][k] = now, plant.end_point(), u
        out['u_applied'][k], out['force_sensor'][k], out['ok'][k] = state.u, s.force_sensor, ok
    return out


# ---------------------------------------------------------------------------------------- verdicts

def tracking_figures(out, ref, t0_s, u_limit_v, moves):
    """Worst and RMS error (mm), overshoot (mm), saturation and the instability verdict of one run.

    ``ref``: the reference end-point per sample (m); numbers from ``t0_s`` on. ``moves``: (t_end_s,
    y_target_m, direction) of each move of the trajectory; the overshoot is how far the end-point's
    y passes the move's target (direction +1: above it) in the second after the move ends, the
    largest over the moves. Unstable: an error beyond DIVERGED_MM or not finite, or joint2/3's
    command at the valve limit for PERSISTENT_SATURATION_S without a break, or in more than
    SATURATED_SHARE of the samples.
    """
    t = out['t']
    sel = t >= t0_s - 1e-9
    err = np.linalg.norm(out['endpoint'] - ref, axis=1)[sel]
    finite = bool(np.all(np.isfinite(err)))
    worst = 1e3 * float(np.max(err)) if finite else float('inf')
    sat = np.any(np.abs(out['u'][sel][:, 1:]) >= 0.999 * u_limit_v, axis=1)
    longest = run = 0
    for flag in sat.tolist():
        run = run + 1 if flag else 0
        longest = max(longest, run)
    dt = float(t[1] - t[0])
    over = 0.0
    for t_end, y_target, direction in moves:
        win = (t >= t_end) & (t < t_end + 1.0)
        if np.any(win):
            over = max(over, 1e3 * float(np.max(direction * (out['endpoint'][win, 1] - y_target))))
    reasons = []
    if not finite or worst > DIVERGED_MM:
        reasons.append(f'diverged (error {worst:.0f} mm > {DIVERGED_MM:g} mm)')
    if longest * dt >= PERSISTENT_SATURATION_S:
        reasons.append(f'saturated {longest * dt:.2f} s without a break')
    if float(np.mean(sat)) > SATURATED_SHARE:
        reasons.append(f'saturated {100 * float(np.mean(sat)):.0f} % of the samples')
    return {'worst_mm': worst, 'rms_mm': 1e3 * float(np.sqrt(np.mean(err ** 2))) if finite else float('inf'),
            'overshoot_mm': max(over, 0.0), 'saturated_pct': 100.0 * float(np.mean(sat)),
            'longest_saturation_s': longest * dt, 'unstable': bool(reasons), 'why': '; '.join(reasons),
            'stopped': out['stop_s'] is not None, 'stop_reason': out['stop_reason'] or ''}

