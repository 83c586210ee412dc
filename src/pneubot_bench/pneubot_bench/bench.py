"""./pneubot bench: the paper's experiments on the simulator, and the live graph's timing.

Eight experiments (bench/README.md), each a function returning an :class:`Experiment`
with its numbers, its floor checks and its figures:

1. linearising element (Richardson et al. 2005, Section 3, Fig. 4): joint3
   steps of +/-0.2 rad with ISTE-tuned PID, with and without the element;
2. identification (Section 4, Eq. (1)): PRBS and least squares on joint3;
3. demand filter H (Section 4, Fig. 7): pole placement at 0.3 +/- 0.05i,
   H off, first and second order, without and with integral action;
4. task space (Section 5, Fig. 9): the extend-and-retract trajectory with
   PID, pole placement and pole placement with anti-windup at faster poles;
5. impedance tests 1-5 (Section 6, Figs. 11-15), the closed loop of the
   admittance node's rule (admittance_rule.py) and the servo, sample by
   sample on the batch API;
6. timing of the live graph (realtime, every node its own process);
7. simulation speed (batch and lockstep graph real-time factors);
8. endurance: recorded lockstep sessions at 100 and 250 Hz with their counts
   per topic (full run only), and the protective-stop latency after ``kill -9``
   of the servo (both runs; measured on experiment 6's realtime graph).

Experiments 1-5 and the batch half of 7 run on :mod:`pneubot_sim.batch`
(deterministic from the seeds); 6, the lockstep half of 7 and 8 start the
real nodes through :class:`pneubot_session.launcher.Launcher`. Timings are
measured on a shared machine and are reported, with the load average, as
measured; only the floors (bench/README.md, "Floors") decide the exit code.

The figures of merit:

* overshoot (%): max(0, max(y) - 1) * 100 of the normalised step response
  y = (theta - theta0) / step;
* ISTE (rad^2 s^2): integral of t e(t)^2 dt (:func:`pneubot_control.tune.iste`);
* rise time (s): 10-90 % of the step, crossings interpolated between samples
  (:func:`pneubot_bench.joint_experiments.rise_time`; at 100 Hz a 20 ms rise is two
  samples, and the floors compare rise times to 10 %);
* control chatter (V): RMS of the valve command above 10 Hz (4th-order
  Butterworth high-pass, zero phase, ``scipy.signal.sosfiltfilt``);
* position response to noise (rad): RMS of theta(noisy run) - theta(noise-free
  run), same seed and demand: the second term of the paper's Eq. (2);
* impedance fidelity: RMS(actual - (reference + offset)) / RMS(offset), per
  task axis; a pure delay tau on a sinusoidal offset at f gives about 2 pi f tau;
* real-time factor: simulated seconds per wall-clock second.

Example
-------
>>> from pneubot_bench.bench import Check
>>> Check('worst error', 4.2, '<=', 5.0, 'mm').passed
True
"""
from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import sys
import tempfile
import time
from dataclasses import dataclass, field, fields, replace

import numpy as np

__all__ = [
    'BenchError', 'Check', 'Row', 'Experiment', 'Bench', 'PAPER', 'IMPEDANCE_TESTS',
    'hf_rms', 'percentiles', 'loop_stats', 'ImpedanceLoop', 'TrackingLoop',
    'exp_linearising', 'exp_identification', 'exp_demand_filter', 'exp_task_space',
    'exp_impedance', 'exp_timing', 'exp_speed', 'exp_endurance', 'EXPERIMENTS',
    'render_table', 'write_results', 'exit_code', 'main',
]

#: The paper's numbers the bench compares with (Richardson et al. 2005).
PAPER = {
    'a1': -1.76, 'a2': 0.76, 'b2': 0.0845,          # Eq. (1), joint3, rad per V, 100 Hz assumed
    'task_worst_mm': 5.0,                           # Section 5: worst tracking error about 5 mm
    'poles': (0.3, 0.05),                           # Section 4: 0.3 +/- 0.05i
    'demand_filter_hz': 6.0,                        # Section 4: first-order H at 6 Hz
}
#: Section 6 tests: K (N/m), C (N.s/m), force amplitude (N), M = 0 on both axes.
IMPEDANCE_TESTS = {1: (50.0, 50.0, 8.0), 2: (170.0, 50.0, 8.0), 3: (50.0, 170.0, 8.0),
                   4: (250.0, 250.0, 15.0), 5: (130.0, 130.0, 12.0)}

STEP_LIN_RAD = 0.2          # experiment 1: joint3 steps of +-0.2 rad
STEP_H_RAD = 0.02           # experiment 3: the largest step whose kick t0 * step fits the valve range
QUIET_AFTER_S = 1.5         # experiment 3: the noise figures are taken from here to the end
T_TARE_S = 0.5              # experiment 5: still window before the push for the tare, s
PUSH_HZ = 0.5               # the patient's circular push, Hz
FAST_POLES = (0.2, 0.05)    # experiment 4: faster poles than the paper's, with anti-windup
STOP_SPEC_MS = 100.0        # docs/design.md, "Safety": stop within limits.stop_time = 100 ms
DEFAULT_DOMAIN_ID = 77      # the bench's own ROS domain, away from ./pneubot's 42 and the tests' 101-230


class BenchError(ValueError):
    """A bench option out of range (the message names it, its value and what is allowed)."""


# ---------------------------------------------------------------------------------------- checks

@dataclass
class Check:
    """One floor (or specification) of the benchmark: ``value op limit``, e.g. 4.2 mm <= 5 mm.

    A NaN or missing value fails: a floor that could not be measured is not met.
    """

    name: str
    value: float
    op: str
    limit: float
    unit: str = ''
    kind: str = 'floor'       # 'floor' (bench/README.md, "Floors") or 'spec' (docs/design.md)
    timing: bool = False      # a wall-clock figure of this machine (CI checks the others only)

    _OPS = {'<=': lambda v, lim: v <= lim, '<': lambda v, lim: v < lim,
            '>=': lambda v, lim: v >= lim, '>': lambda v, lim: v > lim}

    def __post_init__(self):
        if self.op not in self._OPS:
            raise BenchError(f'check {self.name!r}: op = {self.op!r}; one of {", ".join(self._OPS)}')

    @property
    def passed(self):
        v = self.value
        if v is None or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            return False
        return bool(self._OPS[self.op](float(v), float(self.limit)))

    @property
    def verdict(self):
        return 'PASS' if self.passed else 'FAIL'

    def describe(self):
        """'4.20 mm <= 5 mm' with the measured value in front."""
        return f'{_fmt(self.value)} {self.unit} {self.op} {_fmt(self.limit)} {self.unit}'.replace('  ', ' ')

    def to_dict(self):
        return {'name': self.name, 'value': _jsonable(self.value), 'op': self.op, 'limit': self.limit,
                'unit': self.unit, 'kind': self.kind, 'timing': self.timing, 'passed': self.passed}


@dataclass
class Row:
    """One line of the summary table: a figure, ours, the paper's or reference value, its check."""

    label: str
    ours: str
    reference: str = ''
    check: Check | None = None


@dataclass
class Experiment:
    """What one experiment measured."""

    number: int
    title: str
    rows: list = field(default_factory=list)
    data: dict = field(default_factory=dict)
    figures: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    details: list = field(default_factory=list)     # markdown blocks for results.md
    wall_s: float = 0.0
    skipped: str = ''

    @property
    def checks(self):
        return [r.check for r in self.rows if r.check is not None]

    def to_dict(self):
        return {'number': self.number, 'title': self.title, 'wall_s': self.wall_s, 'skipped': self.skipped,
                'rows': [{'label': r.label, 'ours': r.ours, 'reference': r.reference,
                          'check': r.check.to_dict() if r.check else None} for r in self.rows],
                'data': _jsonable(self.data), 'figures': self.figures, 'notes': self.notes}


def _fmt(v, digits=3):
    if v is None:
        return 'n/a'
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    v = float(v)
    if not math.isfinite(v):
        return 'inf' if v > 0 else ('nan' if math.isnan(v) else '-inf')
    if v == 0:
        return '0'
    mag = abs(v)
    if mag >= 1000 or mag < 1e-3:
        return f'{v:.{digits}g}'
    return f'{v:.{max(0, digits - 1 - int(math.floor(math.log10(mag))))}f}'


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    return x


# ---------------------------------------------------------------------------------------- signals

def hf_rms(u, dt_s, cutoff_hz=10.0):
    """RMS (unit of u) of u above ``cutoff_hz``: 4th-order Butterworth high-pass, zero phase."""
    from scipy.signal import butter, sosfiltfilt
    sos = butter(4, cutoff_hz, btype='high', fs=1.0 / dt_s, output='sos')
    return float(np.sqrt(np.mean(sosfiltfilt(sos, np.asarray(u, dtype=float)) ** 2)))


def percentiles(x, scale=1.0):
    """p50, p99 and max of x (times ``scale``), NaN for an empty x."""
    x = np.asarray(x, dtype=float) * scale
    if x.size == 0:
        return {'p50': math.nan, 'p99': math.nan, 'max': math.nan, 'n': 0}
    return {'p50': float(np.percentile(x, 50)), 'p99': float(np.percentile(x, 99)),
            'max': float(np.max(x)), 'n': int(x.size)}


def _rms(x, axis=0):
    return np.sqrt(np.mean(np.asarray(x, dtype=float) ** 2, axis=axis))


# ---------------------------------------------------------------------------------------- context

class Bench:
    """Options, shared objects and the output folder of one run."""

    def __init__(self, quick=False, out=None, seed=0, domain_id=DEFAULT_DOMAIN_ID, endurance_s=None,
                 stop_trials=None, timing_s=None, stream=None, load_s=None):
        from pneubot_session.launcher import ROOT
        self.quick = bool(quick)
        self.seed = int(seed)
        self.root = ROOT
        self.started = datetime.datetime.now(datetime.timezone.utc)
        day = self.started.strftime('%Y-%m-%d')
        self.out = os.path.abspath(out or os.path.join(ROOT, 'bench', 'results',
                                                       day + ('-quick' if self.quick else '')))
        self.domain_id = int(domain_id)
        if not 0 <= self.domain_id <= 232:
            raise BenchError(f'--domain-id = {domain_id}: allowed [0, 232]')
        self.endurance_s = float(endurance_s) if endurance_s is not None else 60.0
        if not 5.0 <= self.endurance_s <= 3600.0:
            raise BenchError(f'--endurance-s = {endurance_s} s: allowed [5, 3600] s')
        self.timing_s = float(timing_s) if timing_s is not None else (10.0 if self.quick else 30.0)
        if not 2.0 <= self.timing_s <= 600.0:
            raise BenchError(f'--timing-s = {timing_s} s: allowed [2, 600] s')
        self.stop_trials = int(stop_trials) if stop_trials is not None else (1 if self.quick else 3)
        self.load_s = float(load_s) if load_s is not None else (30.0 if self.quick else 60.0)
        if not 10.0 <= self.load_s <= 3600.0:
            raise BenchError(f'--load-s = {load_s} s: allowed [10, 3600] s')
        self.stream = stream or sys.stdout
        self._model = None
        self._mapping = None
        self.shared = {}          # results one experiment leaves for another (e.g. stop latencies)

    # --------------------------------------------------------------- paths and output
    @property
    def figures_dir(self):
        return self.out

    @property
    def logs_dir(self):
        path = os.path.join(self.out, 'logs')
        os.makedirs(path, exist_ok=True)
        return path

    def say(self, text):
        print(f'pneubot bench: {text}', file=self.stream, flush=True)

    # --------------------------------------------------------------- shared objects
    @property
    def model(self):
        if self._model is None:
            from pneubot_description.model import RobotModel
            self._model = RobotModel.load()
        return self._model

    @property
    def mapping(self):
        if self._mapping is None:
            from pneubot_admittance.mapping import TaskMapping
            self._mapping = TaskMapping(self.model)
        return self._mapping

    def servo_params(self):
        """The ``ros__parameters`` of the shipped config/servo.yaml."""
        import yaml

        from pneubot_description.paths import resource_path
        with open(resource_path('config', 'servo.yaml'), encoding='utf-8') as f:
            return yaml.safe_load(f)['pneubot_servo']['ros__parameters']

    def servo_config(self, **overrides):
        """ServoConfig of the shipped config/servo.yaml (100 Hz), with ``overrides``."""
        from pneubot_control.pid import PidGains
        from pneubot_control.servo import RstSpec, ServoConfig
        p = self.servo_params()
        joints = self.model.joint_names
        pp = p['pole_placement']
        cfg = ServoConfig(
            dt_s=1.0 / float(p['rate_hz']), controller=p['controller'],
            pid={j: PidGains(**p['pid'][j]) for j in joints},
            rst={j: RstSpec(tuple(pp[j]['a']), tuple(pp[j]['b']), int(pp[j]['delay'])) for j in joints},
            model_dt_s=float(pp['sample_time']), pole_re=float(pp['pole_re']), pole_im=float(pp['pole_im']),
            integral=bool(pp['integral']), antiwindup=bool(pp['antiwindup']),
            demand_filter_hz=float(p['demand_filter_hz']), demand_filter_order=int(p['demand_filter_order']),
            linearise=bool(p['linearise']), feedforward=bool(p['feedforward']), u_limit_v=float(p['u_limit_v']),
            velocity_filter_hz=float(p['velocity_filter_hz']))
        known = {f.name for f in fields(ServoConfig)}
        later = {k: bool(p[k]) for k in ('gravity_compensation',) if k in p and k in known}  # newer options
        return replace(cfg, **{**later, **overrides})

    def plant(self, overrides=None, seed=None, q0=None):
        """A Plant of config/sim.yaml (with ``overrides``), at rest at q0 (default: home)."""
        from pneubot_description.paths import resource_path
        from pneubot_sim.plant import Plant, load_plant_config
        cfg = load_plant_config(resource_path('config', 'sim.yaml'), overrides)
        plant = Plant(cfg, self.model, seed=self.seed if seed is None else seed)
        plant.reset(self.model.ik(self.model.home_xy) if q0 is None else q0)
        return plant


def _plt():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _save(bench, fig, name):
    os.makedirs(bench.figures_dir, exist_ok=True)
    path = os.path.join(bench.figures_dir, name)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    _plt().close(fig)
    return name


# ---------------------------------------------------------------------------------------- 1 linearising

def exp_linearising(bench):
    """Experiment 1: ISTE-tuned PID on joint3, +/-0.2 rad steps, with and without the element.

    For each setting of the element the PID is tuned by Nelder-Mead on the ISTE of
    the +0.2 rad step (noise-free sim, kp bounded to 0.45 V/rad as ./pneubot tune
    does), then both steps run on the shipped sim (noise on).
    """
    from pneubot_bench.joint_experiments import step_response
    from pneubot_control.pid import PidGains
    from pneubot_control.tune import tune_pid

    model = bench.model
    exp = Experiment(1, 'Section 3: linearising element (Fig. 4)')
    quiet = {'pot_noise_rad': 0.0, 'pot_resolution_rad': 0.0}
    iters = 25 if bench.quick else 60

    def cfg(lin, gains):
        base = bench.servo_config(controller='pid', linearise=lin)
        pid = dict(base.pid)
        pid['joint3'] = gains
        return replace(base, pid=pid)

    res = {}
    for lin in (False, True):
        def simulate(gains, lin=lin):
            r = step_response(cfg(lin, gains), joint='joint3', step_rad=STEP_LIN_RAD, duration_s=1.5,
                              model=model, plant_overrides=quiet, seed=bench.seed)
            after = r.t >= 0.3
            return r.t[after] - 0.3, r.demand[after], r.theta[after]

        tuned = tune_pid(simulate, PidGains(kp=0.3, ki=0.5, kd=0.01), bounds=[(0, 0.45), (0, 10), (0, 0.1)],
                         seed=bench.seed, maxiter=iters)
        steps = {s: step_response(cfg(lin, tuned.gains), joint='joint3', step_rad=s, duration_s=2.0,
                                  model=model, seed=bench.seed) for s in (STEP_LIN_RAD, -STEP_LIN_RAD)}
        res[lin] = (tuned, steps)
    key = {False: 'without', True: 'with'}
    data = {}
    for lin, (tuned, steps) in res.items():
        up, down = steps[STEP_LIN_RAD], steps[-STEP_LIN_RAD]
        g = tuned.gains
        data[key[lin]] = {
            'gains': {'kp': g.kp, 'ki': g.ki, 'kd': g.kd}, 'tune_iste': tuned.cost, 'tune_nfev': tuned.nfev,
            'overshoot_pct': {'+0.2': up.overshoot_pct, '-0.2': down.overshoot_pct},
            'overshoot_difference_pts': abs(up.overshoot_pct - down.overshoot_pct),
            'iste': {'+0.2': up.iste, '-0.2': down.iste},
            'rise_s': {'+0.2': up.rise_time_s, '-0.2': down.rise_time_s}}
    w, wo = data['with'], data['without']
    exp.data = data
    exp.rows = [
        Row('overshoot +0.2 / -0.2 rad without element (%)',
            f'{_fmt(wo["overshoot_pct"]["+0.2"])} / {_fmt(wo["overshoot_pct"]["-0.2"])}',
            'unequal (Fig. 4)'),
        Row('overshoot +0.2 / -0.2 rad with element (%)',
            f'{_fmt(w["overshoot_pct"]["+0.2"])} / {_fmt(w["overshoot_pct"]["-0.2"])}',
            'almost equal (Fig. 4)'),
        Row('overshoot difference without element (points)', _fmt(wo['overshoot_difference_pts'])),
        Row('overshoot difference with element (points)', _fmt(w['overshoot_difference_pts']), '',
            Check('overshoot difference with the element', w['overshoot_difference_pts'], '<=', 2.0, 'points')),
        Row('ISTE +0.2 / -0.2 without element (rad²s²)',
            f'{_fmt(wo["iste"]["+0.2"])} / {_fmt(wo["iste"]["-0.2"])}'),
        Row('ISTE +0.2 / -0.2 with element, re-tuned (rad²s²)',
            f'{_fmt(w["iste"]["+0.2"])} / {_fmt(w["iste"]["-0.2"])}', 're-tuned PID performs better'),
    ]
    exp.details.append(
        '| element | tuned kp (V/rad) | ki (V/(rad s)) | kd (V s/rad) | tuning ISTE, noise-free (rad²s²) |\n'
        '|---|---|---|---|---|\n' + '\n'.join(
            f'| {k} | {_fmt(data[k]["gains"]["kp"])} | {_fmt(data[k]["gains"]["ki"])} | '
            f'{_fmt(data[k]["gains"]["kd"])} | {_fmt(data[k]["tune_iste"])} |' for k in ('without', 'with')))
    exp.notes.append('Tuning: Nelder-Mead on the ISTE of the +0.2 rad step about the linkage reference angle, '
                     'noise-free sim, bounds kp [0, 0.45] V/rad (the valve range), ki [0, 10], kd [0, 0.1]; '
                     'the steps then run on the shipped sim with potentiometer noise.')
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    for ax, lin in zip(axes, (False, True)):
        for s, steps in res[lin][1].items():
            r = steps
            after = r.t >= 0.3
            y = (r.theta[after] - r.theta[0]) / s
            ax.plot(r.t[after] - 0.3, y, label=f'{s:+.1f} rad step')
        ax.axhline(1.0, color='k', lw=0.6, ls=':')
        ax.set_title(f'PID {key[lin]} linearising element')
        ax.set_xlabel('time after the step (s)')
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylabel('normalised joint3 angle')
    exp.figures.append(_save(bench, fig, 'fig04_linearising.png'))
    return exp


# ---------------------------------------------------------------------------------------- 2 identification

def exp_identification(bench):
    """Experiment 2: joint3 PRBS in closed loop, least-squares ARX (na 2, nb 1, delay 2)."""
    from pneubot_bench.joint_experiments import identify_joint

    exp = Experiment(2, 'Section 4: identification (Eq. (1))')
    r = identify_joint('joint3', amplitude_v=0.04, duration_s=20.0, seed=bench.seed)
    a1, a2 = (float(v) for v in r.model.a)
    b2 = float(r.model.b[0])
    exp.data = {'a1': a1, 'a2': a2, 'b2': b2, 'npe': r.model.npe, 'residual_std_rad': r.model.residual_std,
                'paper': {k: PAPER[k] for k in ('a1', 'a2', 'b2')}, 'prbs_v': 0.04, 'duration_s': 20.0}
    rel_b = abs(b2 - PAPER['b2']) / PAPER['b2'] * 100.0
    exp.rows = [
        Row('a1', f'{a1:.4f}', f'{PAPER["a1"]}', Check('|a1 - paper|', abs(a1 - PAPER['a1']), '<=', 0.03)),
        Row('a2', f'{a2:.4f}', f'{PAPER["a2"]}', Check('|a2 - paper|', abs(a2 - PAPER['a2']), '<=', 0.03)),
        Row('b2 (rad/V)', f'{b2:.4f}', f'{PAPER["b2"]}',
            Check('|b2 - paper| / paper', rel_b, '<=', 10.0, '%')),
    ]
    exp.notes.append(f'PRBS ±0.04 V on the linearised input around a weak PI, 20 s at 100 Hz; one-step '
                     f'normalised prediction error {r.model.npe:.3f}.')
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 3.2))
    sel = (r.t >= 5.0) & (r.t <= 8.0)
    ax.plot(r.t[sel], r.theta[sel] * 1e3, label='measured joint3')
    ax.plot(r.t[sel], r.predicted[sel] * 1e3, '--', label='one-step prediction of the fitted model')
    ax.set_xlabel('time (s)')
    ax.set_ylabel('angle (mrad)')
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    ax.set_title(f'joint3 ARX: a1 {a1:.4f}, a2 {a2:.4f}, b2 {b2:.4f} (paper -1.76, 0.76, 0.0845)')
    exp.figures.append(_save(bench, fig, 'fig_identification.png'))
    return exp


# ---------------------------------------------------------------------------------------- 3 demand filter

def _design_rise_s(rst_spec, poles, dt_s, step_n=200):
    """Rise time of the designed demand response t0 q^-d B / A_m (model, linear)."""
    from scipy.signal import lfilter

    from pneubot_bench.joint_experiments import rise_time
    am = np.real(np.poly([complex(poles[0], poles[1]), complex(poles[0], -poles[1])]))
    b = np.asarray(rst_spec.b, dtype=float)
    t0 = float(np.sum(am)) / float(np.sum(b))
    num = np.concatenate((np.zeros(rst_spec.delay), t0 * b))
    y = lfilter(num, am, np.ones(step_n))
    return rise_time(np.arange(step_n) * dt_s, y, 0.0, 1.0)


def exp_demand_filter(bench):
    """Experiment 3: pole placement at the paper's poles, H off / first / second order, integral off / on.

    Each configuration runs twice on the same seed and demand: with the shipped
    potentiometer noise and quantisation, and without. The noise-free run gives the
    demand response (rise time, overshoot); the difference of the true angles is the
    position's response to the noise; the noisy run's valve command gives the chatter.
    """
    from pneubot_bench.joint_experiments import rise_time, step_response

    model = bench.model
    exp = Experiment(3, 'Section 4: demand filter H (Fig. 7)')
    quiet = {'pot_noise_rad': 0.0, 'pot_resolution_rad': 0.0}
    duration = 3.0 if bench.quick else 4.0
    variants = (('no H', 0.0, 1), ('H 1st order 6 Hz', 6.0, 1), ('H 2nd order 6 Hz', 6.0, 2))
    results = {}
    traces = {}
    for integral in (False, True):
        for label, hz, order in variants:
            cfg = bench.servo_config(controller='pole_placement', pole_re=PAPER['poles'][0],
                                     pole_im=PAPER['poles'][1], integral=integral, demand_filter_hz=hz,
                                     demand_filter_order=order)
            noisy = step_response(cfg, joint='joint3', step_rad=STEP_H_RAD, duration_s=duration, model=model,
                                  seed=bench.seed)
            clean = step_response(cfg, joint='joint3', step_rad=STEP_H_RAD, duration_s=duration, model=model,
                                  seed=bench.seed, plant_overrides=quiet)
            after = clean.t >= 0.3
            quiet_sel = noisy.t >= QUIET_AFTER_S
            th0 = clean.theta[0]
            results[(integral, label)] = {
                'rise_ms': 1e3 * rise_time(clean.t[after], clean.theta[after], th0, th0 + STEP_H_RAD),
                'overshoot_pct': clean.overshoot_pct,
                'chatter_mv': 1e3 * hf_rms(noisy.u[quiet_sel], cfg.dt_s),
                'noise_position_mrad': 1e3 * float(_rms(noisy.theta[quiet_sel] - clean.theta[quiet_sel])),
                'saturated_pct': 100.0 * noisy.saturated_share,
            }
            traces[(integral, label)] = noisy
    for integral in (False, True):
        ref = results[(integral, 'no H')]
        for label, _, _ in variants:
            r = results[(integral, label)]
            r['chatter_ratio'] = ref['chatter_mv'] / max(r['chatter_mv'], 1e-12)
            r['noise_ratio'] = ref['noise_position_mrad'] / max(r['noise_position_mrad'], 1e-12)
            r['rise_change_pct'] = 100.0 * (r['rise_ms'] - ref['rise_ms']) / ref['rise_ms']
    spec = bench.servo_config().rst['joint3']
    design_ms = 1e3 * _design_rise_s(spec, PAPER['poles'], 0.01)
    exp.data = {'step_rad': STEP_H_RAD, 'design_rise_ms': design_ms,
                'results': {f'{"integral" if i else "no integral"}, {lab}': v for (i, lab), v in results.items()}}
    h1, h2 = results[(False, 'H 1st order 6 Hz')], results[(False, 'H 2nd order 6 Hz')]
    none = results[(False, 'no H')]
    exp.rows = [
        Row('rise time no H / H1 / H2, no integral (ms)',
            f'{_fmt(none["rise_ms"])} / {_fmt(h1["rise_ms"])} / {_fmt(h2["rise_ms"])}',
            f'the same (design {_fmt(design_ms)})'),
        Row('overshoot no H / H1 / H2, no integral (%)',
            f'{_fmt(none["overshoot_pct"])} / {_fmt(h1["overshoot_pct"])} / {_fmt(h2["overshoot_pct"])}', 'the same'),
        Row('control chatter >10 Hz no H / H1 / H2 (mV)',
            f'{_fmt(none["chatter_mv"])} / {_fmt(h1["chatter_mv"])} / {_fmt(h2["chatter_mv"])}', 'almost vanishes'),
        Row('chatter ratio, first-order H', _fmt(h1['chatter_ratio']), '',
            Check('control-noise ratio, first-order H', h1['chatter_ratio'], '>=', 3.0)),
        Row('chatter ratio, second-order H', _fmt(h2['chatter_ratio']), '',
            Check('control-noise ratio, second-order H', h2['chatter_ratio'], '>=', 10.0)),
        Row('rise-time change, first-order H (%)', _fmt(h1['rise_change_pct']), '',
            Check('|rise-time change|, first-order H', abs(h1['rise_change_pct']), '<=', 10.0, '%')),
        Row('rise-time change, second-order H (%)', _fmt(h2['rise_change_pct']), '',
            Check('|rise-time change|, second-order H', abs(h2['rise_change_pct']), '<=', 10.0, '%')),
        Row('rise-time change against the design, H1 / H2 (%)',
            f'{_fmt(100 * (h1["rise_ms"] - design_ms) / design_ms)} / '
            f'{_fmt(100 * (h2["rise_ms"] - design_ms) / design_ms)}', 'design: t0 q^-2 B / A_m'),
        Row('position noise no H / H1 / H2 (mrad RMS)',
            f'{_fmt(none["noise_position_mrad"])} / {_fmt(h1["noise_position_mrad"])} / '
            f'{_fmt(h2["noise_position_mrad"])}', 'almost vanishes'),
    ]
    lines = ['| integral | H | rise (ms) | overshoot (%) | chatter >10 Hz (mV) | ratio | position noise (mrad) '
             '| ratio | rise change (%) | saturated (%) |', '|---|---|---|---|---|---|---|---|---|---|']
    for (integral, label), r in results.items():
        lines.append(f'| {"yes" if integral else "no"} | {label} | {_fmt(r["rise_ms"])} | {_fmt(r["overshoot_pct"])} '
                     f'| {_fmt(r["chatter_mv"])} | {_fmt(r["chatter_ratio"])} | {_fmt(r["noise_position_mrad"])} '
                     f'| {_fmt(r["noise_ratio"])} | {_fmt(r["rise_change_pct"])} | {_fmt(r["saturated_pct"])} |')
    exp.details.append('\n'.join(lines))
    exp.notes.append(f'Step {STEP_H_RAD} rad on joint3 (t0 · step = 0.115 V: the largest step whose kick fits '
                     f'the ±0.12 V valve range, so the claim "the demand response is unchanged" is tested where '
                     f'the design is linear). Rise time and overshoot from the noise-free run; chatter and '
                     f'position noise from t = {QUIET_AFTER_S} s to the end of the noisy run.')
    exp.notes.append('Without H the controller polynomial R has its root at -1.16 (outside the unit circle): '
                     'on the simulator it chatters between the valve limits even without sensor noise. With '
                     'integral action and the paper\'s poles R also has an unstable root (config/servo.yaml), '
                     'so the integral rows show chatter with every H.')
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for label, _, _ in variants:
        r = traces[(False, label)]
        sel = (r.t >= 0.2) & (r.t <= 1.2)
        axes[0].plot(r.t[sel], (r.theta[sel] - r.theta[0]) * 1e3, label=label, lw=0.9)
        axes[1].plot(r.t[sel], r.u[sel] * 1e3, label=label, lw=0.8)
    axes[0].set_ylabel('joint3 - start (mrad)')
    axes[1].set_ylabel('valve command (mV)')
    axes[1].set_xlabel('time (s)')
    axes[0].set_title(f'pole placement 0.3 ± 0.05i, {STEP_H_RAD} rad step, potentiometer noise on')
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc='upper right')
    exp.figures.append(_save(bench, fig, 'fig07_demand_filter.png'))
    return exp


# ---------------------------------------------------------------------------------------- loops on the batch API

class TrackingLoop:
    """Batch controller: the reference end-point through inverse kinematics into the servo.

    ``controller(t, sample)`` for :func:`pneubot_sim.batch.run_scenario`; ``reference(t)``
    gives the task-frame end-point (m). Logs the reference of every sample.
    """

    def __init__(self, model, servo_config, reference):
        from pneubot_control.servo import Servo
        self.model = model
        self.reference = reference
        self.servo = Servo(servo_config, model)
        q0 = model.ik(reference(0.0))
        self.servo.reset(q0, self.servo.holding_feedback(q0))
        self.log_ref = []

    def __call__(self, t_s, sample):
        ref = np.asarray(self.reference(t_s), dtype=float)
        self.log_ref.append(ref)
        return self.servo.update(sample.q_meas, self.model.ik(ref)).output


class ImpedanceLoop:
    """Batch controller: the admittance node's rule and the servo, one control period per call.

    Per sample, the admittance's cycle is :class:`~pneubot_admittance.admittance_rule.AdmittanceRule`,
    the code ``admittance_node`` runs (docs/design.md, "One control cycle"): the sensor force,
    its bias removed in the sensor frame, rotated into the task frame at the measured pose,
    run through x_i/F = 1/(C s + K) per axis, added to the reference and limited to the
    reachable workspace; tau_ex = J^T F feeds the servo's feed-forward. As ``./pneubot up``
    starts the graph (docs/design.md, "Start and reset"): until ``t_start_s`` the rule is
    latched and the sensor only watched while the servo holds the home pose; at
    ``t_start_s`` the sensor is tared over that still window and the safety status turns
    OK, and the filter starts.

    Parameters
    ----------
    model, servo_config
        Robot model and :class:`~pneubot_control.servo.ServoConfig`.
    stiffness, damping : float
        K (N/m) and C (N·s/m), the same on both task axes, M = 0.
    dt_s : float
        Control period, s.
    reference : callable
        reference(t_s) -> task (x, y) in m, for t_s >= t_start_s.
    t_start_s : float
        End of the tare window, s.
    mapping : TaskMapping, optional
        Shared workspace mapping (its construction takes a moment).
    """

    def __init__(self, model, servo_config, stiffness, damping, dt_s, reference, t_start_s, mapping=None):
        from pneubot_admittance.admittance_rule import AdmittanceRule
        from pneubot_admittance.impedance import AxisImpedance
        from pneubot_admittance.mapping import TaskMapping
        from pneubot_control.servo import Servo
        self.model = model
        self.reference = reference
        self.t_start_s = float(t_start_s)
        self.rule = AdmittanceRule(model, dt_s, {a: AxisImpedance(stiffness, damping) for a in ('x', 'y')},
                                   tare_window_s=self.t_start_s, mapping=mapping or TaskMapping(model))
        self.rule.on_safety(False)          # latched until t_start_s, as the graph starts
        self.servo = Servo(servo_config, model)
        self.hold_xy = np.asarray(model.home_xy, dtype=float)
        self.q_hold = model.ik(self.hold_xy)
        self.servo.reset(self.q_hold, self.servo.holding_feedback(self.q_hold))
        self.tare = None
        self.log = {'ref': [], 'offset': [], 'force': []}

    def __call__(self, t_s, sample):
        q = sample.q_meas
        if t_s < self.t_start_s - 1e-9:
            step = self.rule.update(q, sample.force_sensor)      # latched: the tare window fills
            ref, q_d, tau = self.hold_xy, self.q_hold, None
        else:
            if self.tare is None:
                self.tare = self.rule.tare()       # ./pneubot up: /admittance/tare, then /safety/reset
                self.rule.on_safety(True)
            step = self.rule.update(q, sample.force_sensor, self.reference(t_s))
            ref, q_d, tau = step.reference_xy, step.q_demand, step.tau_ex
        self.log['ref'].append(ref)
        self.log['offset'].append(step.offset_xy)
        self.log['force'].append(step.force_task)
        return self.servo.update(q, q_d, tau).output


def _extend_retract(bench, repetitions, t0_s):
    """The common scenario: 0.20 m in +y over 4 s (minimum jerk), 1 s dwell, back, 1 s dwell."""
    from pneubot_admittance.trajectory import ExtendRetract, Trajectory
    traj = Trajectory([ExtendRetract(amplitude_m=0.20, axis='y', duration_s=4.0, dwell_s=1.0)],
                      repetitions=repetitions, start_xy=bench.model.home_xy)
    return traj, (lambda t: traj.evaluate(max(t - t0_s, 0.0))[0])


# ---------------------------------------------------------------------------------------- 4 task space

TASK_CONTROLLERS = {
    'PID': dict(controller='pid'),
    'pole placement 0.3±0.05i': dict(controller='pole_placement', pole_re=0.3, pole_im=0.05, antiwindup=False),
    'pole placement 0.2±0.05i, anti-windup': dict(controller='pole_placement', pole_re=FAST_POLES[0],
                                                   pole_im=FAST_POLES[1], antiwindup=True),
}


def exp_task_space(bench):
    """Experiment 4: the extend-and-retract trajectory with three joint controllers, no patient."""
    from pneubot_sim.batch import run_scenario

    exp = Experiment(4, 'Section 5: task space (Fig. 9)')
    reps = 1 if bench.quick else 3
    t0 = 0.5
    traj, ref_fn = _extend_retract(bench, reps, t0)
    duration = t0 + traj.duration_s
    results, runs = {}, {}
    for name, over in TASK_CONTROLLERS.items():
        loop = TrackingLoop(bench.model, bench.servo_config(**over), ref_fn)
        out = run_scenario(bench.plant(), loop, duration)
        ref = np.array(loop.log_ref)
        err = out['endpoint'] - ref
        sel = out['t'] >= t0
        norm = np.linalg.norm(err[sel], axis=1)
        lim = bench.servo_config().u_limit_v * 0.999
        results[name] = {
            'worst_mm': 1e3 * float(norm.max()), 'rms_mm': 1e3 * float(_rms(norm)),
            'worst_x_mm': 1e3 * float(np.abs(err[sel, 0]).max()), 'worst_y_mm': 1e3 * float(np.abs(err[sel, 1]).max()),
            'saturated_pct': 100.0 * float(np.mean(np.any(np.abs(out['u'][sel][:, 1:]) >= lim, axis=1))),
            'rtf': duration / out['wall_s'],
        }
        runs[name] = (out, ref)
    best = min(results, key=lambda n: results[n]['worst_mm'])
    exp.data = {'repetitions': reps, 'results': results, 'best': best}
    for name, r in results.items():
        exp.rows.append(Row(f'{name}: worst / RMS error (mm), saturated (%)',
                            f'{_fmt(r["worst_mm"])} / {_fmt(r["rms_mm"])}, {_fmt(r["saturated_pct"])}',
                            'worst about 5 mm' if name.startswith('pole placement 0.3') else ''))
    exp.rows.append(Row(f'best controller worst error (mm): {best}', _fmt(results[best]['worst_mm']),
                        f'{PAPER["task_worst_mm"]:g}',
                        Check('worst task-space error, best controller', results[best]['worst_mm'], '<=', 5.0,
                              'mm')))
    exp.details.append('| controller | worst (mm) | RMS (mm) | worst x (mm) | worst y (mm) | saturated (%) |\n'
                       '|---|---|---|---|---|---|\n' + '\n'.join(
                           f'| {n} | {_fmt(r["worst_mm"])} | {_fmt(r["rms_mm"])} | {_fmt(r["worst_x_mm"])} | '
                           f'{_fmt(r["worst_y_mm"])} | {_fmt(r["saturated_pct"])} |' for n, r in results.items()))
    exp.notes.append(f'{reps} cycle(s) of the common trajectory from the home end-point (-0.10, 0.45) m, no '
                     'patient force; error = ground-truth end-point minus reference (Euclidean); saturated = '
                     'share of samples with joint2 or joint3 at the ±0.12 V valve limit. Integral action off '
                     '(config/servo.yaml); the PID has its shipped small integral gain.')
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    out_b, ref_b = runs[best]
    t = out_b['t']
    for i, axis in enumerate(('x (vertical)', 'y (reach)')):
        axes[i].plot(t, ref_b[:, i] * 1e3, 'k--', lw=1.0, label='reference')
        for name, (out, _) in runs.items():
            axes[i].plot(out['t'], out['endpoint'][:, i] * 1e3, lw=0.8, label=name)
        axes[i].set_ylabel(f'task {axis} (mm)')
    for name, (out, ref) in runs.items():
        axes[2].plot(out['t'], np.linalg.norm(out['endpoint'] - ref, axis=1) * 1e3, lw=0.8, label=name)
    axes[2].set_ylabel('|error| (mm)')
    axes[2].set_xlabel('time (s)')
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc='upper right')
    axes[0].set_title('extend and retract 0.20 m in y: reference and actual end-point')
    exp.figures.append(_save(bench, fig, 'fig09_task_space.png'))
    return exp


# ---------------------------------------------------------------------------------------- 5 impedance

def _impedance_run(bench, stiffness, damping, amplitude_n, crosstalk, moving, reps, servo_config):
    from pneubot_admittance.impedance import AxisImpedance, ImpedanceFilter
    from pneubot_sim.batch import run_scenario
    from pneubot_sim.patient import Patient, PatientConfig

    traj, ref_fn = _extend_retract(bench, reps, T_TARE_S)
    hold = np.asarray(bench.model.home_xy, dtype=float)
    plant = bench.plant({'crosstalk_enabled': bool(crosstalk)})
    loop = ImpedanceLoop(bench.model, servo_config, stiffness, damping, plant.dt_control,
                         ref_fn if moving else (lambda t: hold), T_TARE_S, bench.mapping)
    patient = Patient(PatientConfig(kind='circle', amplitude_n=amplitude_n, frequency_hz=PUSH_HZ,
                                    start_s=T_TARE_S, ramp_s=1.0))
    duration = T_TARE_S + traj.duration_s
    out = run_scenario(plant, loop, duration, patient=patient)
    ref, off = np.array(loop.log['ref']), np.array(loop.log['offset'])
    want = ref + off
    err = out['endpoint'] - want
    sel = out['t'] >= T_TARE_S + 1.0        # after the push's 1 s fade-in
    # The offset an ideal sensor would give: the same filter on the patient's true force.
    ideal = ImpedanceFilter(plant.dt_control, {a: AxisImpedance(stiffness, damping) for a in ('x', 'y')})
    off_true = np.array([ideal.update(f[0], f[1]) if t >= T_TARE_S - 1e-9 else (0.0, 0.0)
                         for t, f in zip(out['t'], out['force_task'])])
    rms_err, rms_off = _rms(err[sel]), _rms(off[sel])
    return {
        'rms_mm': (1e3 * rms_err).tolist(), 'worst_mm': (1e3 * np.abs(err[sel]).max(axis=0)).tolist(),
        'offset_rms_mm': (1e3 * rms_off).tolist(), 'fidelity': (rms_err / np.maximum(rms_off, 1e-12)).tolist(),
        'offset_vs_ideal': (_rms(off[sel] - off_true[sel]) / np.maximum(_rms(off_true[sel]), 1e-12)).tolist(),
        'tared': bool(loop.tare.ok) if loop.tare is not None else False,
        'sim_s': duration, 'wall_s': out['wall_s'],
    }, (out, ref, off)


def exp_impedance(bench):
    """Experiment 5: the paper's five (K, C, force) tests, reference held and moving, cross-talk off and on.

    The joint servo is the paper's: pole placement at 0.3 ± 0.05i with the 6 Hz
    demand filter and the feed-forward of tau_ex (config/servo.yaml otherwise).
    """
    exp = Experiment(5, 'Section 6: impedance tests 1-5 (Figs. 11-15)')
    reps = 1 if bench.quick else 3
    servo_cfg = bench.servo_config(controller='pole_placement', pole_re=PAPER['poles'][0], pole_im=PAPER['poles'][1],
                                   demand_filter_hz=PAPER['demand_filter_hz'], demand_filter_order=1)
    results = {}
    traces = {}
    sim_s = wall_s = 0.0
    for test, (k, c, amp) in IMPEDANCE_TESTS.items():
        for crosstalk in (False, True):
            for moving in (False, True):
                r, tr = _impedance_run(bench, k, c, amp, crosstalk, moving, reps, servo_cfg)
                results[(test, crosstalk, moving)] = r
                sim_s += r['sim_s']
                wall_s += r['wall_s']
                if crosstalk and moving:
                    traces[test] = tr
    exp.data = {'repetitions': reps, 'servo': 'pole placement 0.3±0.05i, first-order H at 6 Hz (the paper\'s), '
                                            'feed-forward',
                'batch_rtf': sim_s / wall_s,
                'results': {f'test{t} crosstalk {"on" if x else "off"} {"moving" if m else "held"}': v
                            for (t, x, m), v in results.items()}}
    fid_held = max(max(results[(t, False, False)]['fidelity']) for t in IMPEDANCE_TESTS)
    worst_moving = max(max(results[(t, False, True)]['worst_mm']) for t in IMPEDANCE_TESTS)
    for test in IMPEDANCE_TESTS:
        h, m = results[(test, False, False)], results[(test, False, True)]
        hx, mx = results[(test, True, False)], results[(test, True, True)]
        exp.rows.append(Row(
            f'test {test}: fidelity x / y, held, cross-talk off / on',
            f'{_fmt(h["fidelity"][0])} / {_fmt(h["fidelity"][1])}; {_fmt(hx["fidelity"][0])} / '
            f'{_fmt(hx["fidelity"][1])}', '≈0.09 (joint loop alone)'))
        exp.rows.append(Row(
            f'test {test}: worst error x / y, moving, cross-talk off / on (mm)',
            f'{_fmt(m["worst_mm"][0])} / {_fmt(m["worst_mm"][1])}; {_fmt(mx["worst_mm"][0])} / '
            f'{_fmt(mx["worst_mm"][1])}'))
    exp.rows.append(Row('worst fidelity, tests 1-5, held, cross-talk off', _fmt(fid_held), '',
                        Check('impedance fidelity, held reference, cross-talk off', fid_held, '<=', 0.20)))
    exp.rows.append(Row('worst error, tests 1-5, moving, cross-talk off (mm)', _fmt(worst_moving), '',
                        Check('worst error against reference + offset, moving, cross-talk off', worst_moving,
                              '<=', 10.0, 'mm')))
    lines = ['| test | K, C, ±F | cross-talk | reference | RMS x / y (mm) | worst x / y (mm) | offset RMS x / y (mm) '
             '| fidelity x / y | offset vs ideal sensor x / y |', '|---|---|---|---|---|---|---|---|---|']
    for (test, crosstalk, moving), r in results.items():
        k, c, amp = IMPEDANCE_TESTS[test]
        lines.append(
            f'| {test} | {k:g}, {c:g}, {amp:g} N | {"on" if crosstalk else "off"} | {"moving" if moving else "held"} '
            f'| {_fmt(r["rms_mm"][0])} / {_fmt(r["rms_mm"][1])} | {_fmt(r["worst_mm"][0])} / {_fmt(r["worst_mm"][1])} '
            f'| {_fmt(r["offset_rms_mm"][0])} / {_fmt(r["offset_rms_mm"][1])} '
            f'| {_fmt(r["fidelity"][0])} / {_fmt(r["fidelity"][1])} '
            f'| {_fmt(r["offset_vs_ideal"][0])} / {_fmt(r["offset_vs_ideal"][1])} |')
    exp.details.append('\n'.join(lines))
    exp.notes.append(f'{reps} cycle(s) of the common trajectory (or the reference held at home), the patient '
                     f'pushing Fx = A sin(2π·{PUSH_HZ:g}t), Fy = A cos(2π·{PUSH_HZ:g}t) from t = {T_TARE_S} s '
                     f'(1 s fade-in) after a {T_TARE_S} s tare; numbers from 1 s after the push starts. Actual = '
                     'the plant\'s ground-truth end-point; offset = what the filter computed from the force it '
                     'received; "offset vs ideal sensor" = RMS(offset - offset from the true force) / RMS of the '
                     'latter: the cross-talk\'s (and noise\'s) share.')
    exp.notes.append('Cross-talk does not enter the error against reference + offset directly (the offset is '
                     'computed from the corrupted force): it changes the offset itself, and the feed-forward '
                     'then opposes a wrong torque. Its effect on the rendered impedance is the last column.')
    plt = _plt()
    for test, (out, ref, off) in traces.items():
        k, c, amp = IMPEDANCE_TESTS[test]
        fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
        t = out['t']
        for i, axis in enumerate(('x (vertical)', 'y (reach)')):
            axes[i].plot(t, ref[:, i] * 1e3, 'k--', lw=0.9, label='trajectory, no force')
            axes[i].plot(t, (ref[:, i] + off[:, i]) * 1e3, lw=1.0, label='trajectory + impedance offset')
            axes[i].plot(t, out['endpoint'][:, i] * 1e3, lw=0.8, label='actual (ground truth)')
            axes[i].set_ylabel(f'task {axis} (mm)')
        axes[2].plot(t, out['force_task'][:, 0], label='Fx applied')
        axes[2].plot(t, out['force_task'][:, 1], label='Fy applied')
        axes[2].set_ylabel('force (N)')
        axes[2].set_xlabel('time (s)')
        for ax in axes:
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7, loc='upper right')
        axes[0].set_title(f'impedance test {test}: K = {k:g} N/m, C = {c:g} N·s/m, ±{amp:g} N, cross-talk on')
        exp.figures.append(_save(bench, fig, f'fig{10 + test}_impedance_test{test}.png'))
    return exp


# ---------------------------------------------------------------------------------------- the live graph

def _stamp_ns(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class LiveGraph:
    """The real nodes as child processes, and a watcher node in the bench process.

    ``nodes`` maps node name -> argv. Every child and the watcher run in the bench's
    ROS domain (``ROS_DOMAIN_ID`` of the bench process, set by :func:`main`).
    """

    def __init__(self, bench, label, nodes, realtime=True, executor=None):
        self.bench = bench
        self.label = label
        self.nodes = dict(nodes)
        self.realtime = realtime    # the control processes at SCHED_FIFO (docs/design.md, "Runtime")
        self.executor = executor    # None: the nodes' default (events); 'default': rclpy's SingleThreadedExecutor
        self.safety = []            # (arrival wall s, state, reason, stamp s)
        self.notes = []

    def __enter__(self):
        import rclpy
        from rclpy.context import Context

        from pneubot_msgs.msg import SafetyStatus
        from pneubot_session.graph import LATCHED, GraphWatcher
        from pneubot_session.launcher import Launcher
        self.log = open(os.path.join(self.bench.logs_dir, f'{self.label}.log'), 'w', encoding='utf-8')
        self.launch = Launcher(prefix_output=True, out=self.log, realtime=self.realtime, executor=self.executor)
        for name, argv in self.nodes.items():
            self.launch.start(name, argv)
        self.context = Context()
        rclpy.init(context=self.context, args=['--ros-args', '--disable-rosout-logs'])
        self.watcher = GraphWatcher('bench_watcher', context=self.context)
        self.node = self.watcher.node
        self.node.create_subscription(SafetyStatus, 'safety/status', self._on_safety, LATCHED)
        return self

    def __exit__(self, *exc):
        import rclpy
        try:
            self.watcher.close()
        finally:
            rclpy.try_shutdown(context=self.context)
            self.launch.stop_all(grace_s=3.0)
            self.log.close()
        return False

    def _on_safety(self, msg):
        self.safety.append((time.time(), int(msg.state), msg.reason, _stamp_ns(msg.header.stamp) * 1e-9))

    @property
    def safety_state(self):
        return self.safety[-1][1] if self.safety else None

    def fail(self, text):
        raise RuntimeError(f'{self.label}: {text} (node output: {self.log.name})')

    def bring_up(self, therapy=True, join_timeout_s=90.0):
        """Wait until every node joined and commands flow, reset the latch, start the therapy."""
        from pneubot_msgs.msg import ValveCommand
        dead = []
        missing = self.watcher.wait_for_nodes(set(self.nodes), join_timeout_s,
                                              alive=lambda: dead.extend(self.launch.dead()) or dead)
        if missing:
            self.fail(f'{", ".join(sorted(missing))} did not join within {join_timeout_s:g} s'
                      + (f'; exited: {dead}' if dead else ''))
        if self.watcher.wait_for_message(ValveCommand, 'valve_command', 30.0) is None:
            self.fail('no valve command within 30 s')
        on_time, why = self.watcher.wait_chain_on_time(1.0, 60.0)
        if not on_time:
            self.notes.append(f'reset without the chain on time for 1 s: {why}')
        self.reset()
        if therapy:
            msg = ''
            for _ in range(10):        # the trajectory node needs a joint state first, and an OK latch
                if not self.stay_ok(hold_s=0.5):
                    continue
                ok, msg = self.watcher.trigger('therapy/start')
                if ok:
                    break
                self.watcher.spin_for(0.5)
            else:
                self.notes.append(f'therapy/start refused: {msg}; the reference held still')
        return self

    def reset(self, attempts=8):
        """Call /safety/reset until the latch reads OK (a refused reset is retried)."""
        from pneubot_msgs.msg import SafetyStatus
        msg = ''
        for _ in range(attempts):
            ok, msg = self.watcher.trigger('safety/reset', timeout_s=10.0)
            if ok and self.watcher.spin_until(lambda: self.safety_state == SafetyStatus.OK, 3.0):
                return
            self.watcher.spin_for(0.5)
        self.fail(f'/safety/reset did not reach OK: {msg}')

    def stay_ok(self, hold_s=1.5, attempts=5):
        """Reset as needed until the latch stays OK for ``hold_s``; False (and a note) if it never does."""
        from pneubot_msgs.msg import SafetyStatus
        for _ in range(attempts):
            if self.safety_state != SafetyStatus.OK:
                try:
                    self.reset(attempts=2)
                except RuntimeError:
                    continue
            n = len(self.safety)
            self.watcher.spin_for(hold_s)
            if self.safety_state == SafetyStatus.OK and len(self.safety) == n:
                return True
        reason = self.safety[-1][2] if self.safety else 'no /safety/status'
        self.notes.append(f'the safety latch did not stay OK for {hold_s:g} s: {reason}')
        return False

    def cpu_seconds(self):
        """CPU seconds (user + system) so far of each child process, by node name."""
        import psutil
        out = {}
        for name, child in self.launch.children.items():
            try:
                t = psutil.Process(child.pid).cpu_times()
                out[name] = t.user + t.system
            except psutil.Error:
                out[name] = math.nan
        t = psutil.Process().cpu_times()
        out['bench (this process)'] = t.user + t.system
        return out


def _identify_at(bench, joint, rate_hz, model):
    """``joint``'s ARX model (the orders of ``model``) identified on the sim at ``rate_hz``.

    The PRBS as for config/servo.yaml: joint3 white at 0.02 V, the others held three samples
    at 0.04 V.
    """
    from pneubot_bench.joint_experiments import identify_joint
    hold, amp = (1, 0.02) if joint == 'joint3' else (3, 0.04)
    return identify_joint(joint, amplitude_v=amp, duration_s=20.0, seed=bench.seed, na=len(model.a),
                          nb=len(model.b), delay=int(model.delay), min_hold=hold,
                          plant_overrides={'control_rate_hz': float(rate_hz)}).model


def _graph_params_file(bench, rate_hz):
    """A params file (and a sim config) for ``rate_hz`` != 100: every node's rate, the 250 Hz models."""
    if abs(rate_hz - 100.0) < 1e-9:
        return None
    import yaml

    from pneubot_control.sysid import ArxModel, resample_model
    from pneubot_description.paths import resource_path
    dt = 1.0 / rate_hz
    folder = tempfile.mkdtemp(prefix=f'pneubot-bench-{rate_hz:g}hz-')
    with open(resource_path('config', 'sim.yaml'), encoding='utf-8') as f:
        sim = yaml.safe_load(f)
    sim['plant']['control_rate_hz'] = float(rate_hz)
    sim_path = os.path.join(folder, 'sim.yaml')
    with open(sim_path, 'w', encoding='utf-8') as f:
        yaml.safe_dump(sim, f)
    p = bench.servo_params()
    pp = p['pole_placement']
    models = {}
    for j in bench.model.joint_names:
        model = ArxModel(np.array(pp[j]['a'], float), np.array(pp[j]['b'], float), int(pp[j]['delay']),
                         dt_s=float(pp['sample_time']))
        try:
            m, how = resample_model(model, dt), 'converted'
        except ValueError as err:
            # A B polynomial with a root on the negative real axis (the hold's half sample on
            # joint1's model) has no continuous equivalent to convert: identify at this rate.
            m, how = _identify_at(bench, j, rate_hz, model), f'identified at {rate_hz:g} Hz ({err})'
        models[j] = {'a': [float(v) for v in m.a], 'b': [float(v) for v in m.b], 'delay': int(m.delay),
                     'how': how}
    models_params = {j: {k: v for k, v in mdl.items() if k != 'how'} for j, mdl in models.items()}
    params = {
        'pneubot_sim': {'ros__parameters': {'sim_config_file': sim_path}},
        'pneubot_servo': {'ros__parameters': {'rate_hz': float(rate_hz),
                                              'pole_placement': {'sample_time': dt, **models_params}}},
        'pneubot_admittance': {'ros__parameters': {'rate_hz': float(rate_hz)}},
        'pneubot_trajectory': {'ros__parameters': {'rate_hz': float(rate_hz)}},
    }
    path = os.path.join(folder, 'params.yaml')
    with open(path, 'w', encoding='utf-8') as f:
        yaml.safe_dump(params, f)
    bench.shared.setdefault('models', {})[rate_hz] = models
    return path


def _graph_nodes(bench, rate_hz, lockstep, recorder_dir=None, amplitude_n=8.0):
    """argv per node: sim (patient circle), servo, admittance, trajectory (and the recorder)."""
    from pneubot_session.launcher import runner_command
    params = _graph_params_file(bench, rate_hz)
    extra = ['--params-file', params] if params else []
    sim_time = ['-p', 'use_sim_time:=true'] if lockstep else []
    nodes = {
        'pneubot_sim': runner_command('run_sim.py', '--ros-args', *extra, '-p', 'patient.kind:=circle',
                                      '-p', f'patient.amplitude_n:={amplitude_n}', '-p', f'seed:={bench.seed}',
                                      *(['-p', 'clock_mode:=lockstep'] if lockstep else [])),
        'pneubot_servo': runner_command('run_servo.py', '--ros-args', *extra, *sim_time),
        'pneubot_admittance': runner_command('run_admittance.py', '--ros-args', *extra, *sim_time),
        'pneubot_trajectory': runner_command('run_trajectory.py', '--ros-args', *extra, *sim_time,
                                             '-p', 'repetitions:=10000'),
    }
    if recorder_dir is not None:
        nodes['pneubot_recorder'] = runner_command(
            'run_recorder.py', '--ros-args', *sim_time, '-p', f'out_dir:={recorder_dir}', '-p', 'preset:=test1',
            '-p', 'trajectory:=extend_retract')
    return nodes


class _StampLog:
    """Arrival times (wall ns) of /joint_states and /valve_command, keyed by their stamps."""

    def __init__(self, node):
        from pneubot_msgs.msg import ValveCommand
        from sensor_msgs.msg import JointState
        self.active = False
        self.js = []            # (stamp ns, arrival ns)
        self.cmd = {}           # stamp ns -> first arrival ns
        node.create_subscription(JointState, 'joint_states', self._on_js, 200)
        node.create_subscription(ValveCommand, 'valve_command', self._on_cmd, 200)

    def _on_js(self, msg):
        if self.active:
            self.js.append((_stamp_ns(msg.header.stamp), time.time_ns()))

    def _on_cmd(self, msg):
        if self.active:
            self.cmd.setdefault(_stamp_ns(msg.header.stamp), time.time_ns())

    def stats(self, dt_s):
        """See :func:`loop_stats`."""
        return loop_stats(self.js, self.cmd, dt_s)


class _SimTiming:
    """The loop as the sim measures it: each /valve_state's stamp, round trip and demand age."""

    def __init__(self, node):
        from pneubot_msgs.msg import ValveState
        self.active = False
        self.rows = []          # (stamp s, round trip s, demand age s)
        node.create_subscription(ValveState, 'valve_state', self._on_valve, 1000)

    def _on_valve(self, msg):
        if self.active:
            self.rows.append((_stamp_ns(msg.header.stamp) * 1e-9, msg.round_trip, msg.demand_age))

    def stats(self, dt_s):
        """See :func:`sim_loop_stats`."""
        return sim_loop_stats(self.rows, dt_s)


def sim_loop_stats(rows, dt_s):
    """Timing figures from the sim's own /valve_state: a sample's command came before the next, or not.

    ``rows``: (stamp s, round trip s, demand age s) per sample, round trip NaN when the command
    answering the previous sample had not arrived by this one. ``expected`` samples of the
    timer's schedule over the window, ``skipped`` the ones never taken, ``missed`` = skipped +
    samples whose command came after the next sample (``unanswered``), as % of expected;
    ``round_trip_ms`` over the answered ones (publication of a sample to the arrival of its
    command, at the sim); ``period_ms`` between consecutive stamps.
    """
    a = np.array(rows, dtype=float).reshape(-1, 3)
    if len(a) < 5:
        return {'samples': int(len(a))}
    stamps = a[:, 0]
    expected = int(round((stamps[-1] - stamps[0]) / dt_s)) + 1
    skipped = max(expected - len(a), 0)
    answered = np.isfinite(a[1:, 1])
    unanswered = int(np.sum(~answered))
    rt = a[1:, 1][answered]
    return {'samples': int(len(a)), 'expected': expected, 'skipped': skipped, 'unanswered': unanswered,
            'missed_pct': 100.0 * (skipped + unanswered) / max(expected, 1),
            'round_trip_ms': percentiles(rt, 1e3), 'period_ms': percentiles(np.diff(stamps), 1e3),
            'demand_age_ms': percentiles(a[1:, 2][answered], 1e3),
            'round_trip_all_ms': (rt * 1e3).tolist(), 'period_all_ms': (np.diff(stamps) * 1e3).tolist()}


def _relay_cpu(bench, seconds):
    """CPU (% of one core) of a bare rclpy JointState relay pair at 100 Hz (pneubot_session.relay)."""
    import psutil

    from pneubot_session.launcher import Launcher
    log = open(os.path.join(bench.logs_dir, 'relay.log'), 'w', encoding='utf-8')
    with Launcher(prefix_output=True, out=log, realtime=False) as launch:
        procs = [launch.start(f'relay_{r}', [sys.executable, '-m', 'pneubot_session.relay', r])
                 for r in ('sub', 'pub')]
        time.sleep(4.0)                 # start-up and discovery, not part of the figure
        ps = [psutil.Process(c.pid) for c in procs]
        c0, w0 = [sum(p.cpu_times()[:2]) for p in ps], time.monotonic()
        time.sleep(seconds)
        c1, w1 = [sum(p.cpu_times()[:2]) for p in ps], time.monotonic()
    log.close()
    return 100.0 * (sum(c1) - sum(c0)) / (w1 - w0)


def loop_stats(samples, commands, dt_s, tail=5):
    """Timing figures of a control loop from sample stamps and command arrivals.

    Parameters
    ----------
    samples : sequence of (stamp_ns, arrival_ns)
        Each sensor sample's stamp and its arrival at the observer (ns, one clock).
    commands : dict
        stamp_ns -> arrival_ns of the command answering that sample (the stamp rule).
    dt_s : float
        Nominal period, s.
    tail : int
        Last samples left out of the answered / latency count (their commands may be in flight).

    Returns
    -------
    dict
        ``expected`` = round((last - first stamp) / dt) + 1 samples of the schedule;
        ``skipped`` = expected - received (jitter, a late sample followed by an early
        one, skips nothing); ``unanswered`` = samples without a command; ``missed_pct``
        = (skipped + unanswered) / expected; ``late`` = commands arriving more than dt
        after their sample; ``period_ms``, ``latency_ms`` (command arrival - stamp) and
        ``one_way_ms`` (sample arrival - stamp) as p50 / p99 / max.
    """
    js = np.array(list(samples), dtype=np.int64).reshape(-1, 2)
    if len(js) < tail + 5:
        return {'samples': int(len(js))}
    stamps, arrivals = js[:, 0], js[:, 1]
    period = np.diff(stamps) * 1e-9
    expected = int(round((stamps[-1] - stamps[0]) * 1e-9 / dt_s)) + 1
    skipped = max(expected - len(stamps), 0)
    body = stamps[:-tail] if tail else stamps
    answered = np.array([int(k) in commands for k in body])
    latency = np.array([(commands[int(k)] - k) * 1e-9 for k in body if int(k) in commands])
    unanswered = int(np.sum(~answered))
    late = int(np.sum(latency > dt_s))
    return {
        'samples': int(len(stamps)), 'expected': expected, 'skipped': skipped, 'unanswered': unanswered,
        'late': late, 'missed_pct': 100.0 * (skipped + unanswered) / max(expected, 1),
        'late_pct': 100.0 * late / max(len(latency), 1),
        'period_ms': percentiles(period, 1e3), 'latency_ms': percentiles(latency, 1e3),
        'one_way_ms': percentiles((arrivals - stamps) * 1e-9, 1e3),
        'latency_all_ms': (latency * 1e3).tolist(), 'period_all_ms': (period * 1e3).tolist(),
    }


def _kill_trials(bench, graph, trials):
    """kill -9 of the servo, ``trials`` times: wall time from the kill to PROTECTIVE_STOP arriving."""
    import signal

    from pneubot_msgs.msg import SafetyStatus, ValveCommand
    out = []
    argv = graph.nodes['pneubot_servo']
    for i in range(trials):
        if not graph.stay_ok(hold_s=1.5):
            out.append({'arrival_ms': math.nan, 'latched_ms': math.nan,
                        'reason': f'not run: {graph.notes[-1]}'})
            bench.say(f'  stop trial {i + 1}/{trials}: {out[-1]["reason"]}')
            continue
        t_kill = time.time()
        graph.launch.kill('pneubot_servo', signal.SIGKILL)
        got = graph.watcher.spin_until(
            lambda: any(a > t_kill and s == SafetyStatus.PROTECTIVE_STOP for a, s, _, _ in graph.safety), 5.0)
        graph.launch.children['pneubot_servo'].proc.wait(timeout=5.0)
        if got:
            arr, _, reason, stamp = next(e for e in graph.safety
                                         if e[0] > t_kill and e[1] == SafetyStatus.PROTECTIVE_STOP)
            out.append({'arrival_ms': 1e3 * (arr - t_kill), 'latched_ms': 1e3 * (stamp - t_kill), 'reason': reason})
        else:
            out.append({'arrival_ms': math.nan, 'latched_ms': math.nan, 'reason': 'no PROTECTIVE_STOP within 5 s'})
        bench.say(f'  stop trial {i + 1}/{trials}: {_fmt(out[-1]["arrival_ms"])} ms ({out[-1]["reason"]})')
        if i + 1 < trials:
            graph.launch.dead()
            graph.launch.start('pneubot_servo', argv)
            if graph.watcher.wait_for_nodes({'pneubot_servo'}, 60.0):
                graph.fail('the restarted servo did not join')
            if graph.watcher.wait_for_message(ValveCommand, 'valve_command', 30.0) is None:
                graph.fail('no valve command from the restarted servo')
            graph.reset()
    return out


def _timing_run(bench, rate_hz, duration_s, stop_trials=0, realtime=True, executor=None, tag=''):
    label = f'timing-{rate_hz:g}hz{tag}'
    with LiveGraph(bench, label, _graph_nodes(bench, rate_hz, lockstep=False), realtime=realtime,
                   executor=executor) as g:
        t_up = time.monotonic()
        g.bring_up()
        up_s = time.monotonic() - t_up
        log = _StampLog(g.node)
        sim = _SimTiming(g.node)
        ok_at_start = g.stay_ok(hold_s=1.0)
        cpu0, w0 = g.cpu_seconds(), time.monotonic()
        log.active = sim.active = True
        states_before = len(g.safety)
        g.watcher.spin_for(duration_s)
        log.active = sim.active = False
        cpu1, w1 = g.cpu_seconds(), time.monotonic()
        g.watcher.spin_for(0.2)
        stats = log.stats(1.0 / rate_hz)
        stats['sim'] = sim.stats(1.0 / rate_hz)
        stats['cpu_pct'] = {n: 100.0 * (cpu1[n] - cpu0[n]) / (w1 - w0) for n in cpu0}
        stats['safety_events'] = [{'state': s, 'reason': r} for _, s, r, _ in g.safety[states_before:]]
        stats['bring_up_s'] = up_s
        stats['ok_at_start'] = ok_at_start
        stats['graph_notes'] = list(g.notes)
        stats['window_s'] = w1 - w0
        if stop_trials:
            stats['stop_trials'] = _kill_trials(bench, g, stop_trials)
    return stats


RT_P99_FLOOR_MS = 4.0        # round trip at the sim, 100 Hz (docs/design.md, "Runtime")
CPU_RATIO_FLOOR = 2.2        # the four graph nodes' CPU against a bare relay pair's, 100 Hz
TIMING_250_S = 60.0          # s of the 250 Hz window in the full run


def _timing_rows(exp, tag, s, rate, floors):
    """The rows of one timing run; ``floors``: this run is the one the floors judge."""
    sim = s.get('sim', {})
    if sim.get('samples', 0) < 10:
        exp.rows.append(Row(f'{tag}: samples received', str(sim.get('samples', 0)), '',
                            Check(f'{tag} samples received', 0, '>', 0) if floors else None))
        return
    per, rt = sim['period_ms'], sim['round_trip_ms']
    exp.rows.append(Row(f'{tag}: sim loop period p50 / p99 / max (ms)',
                        f'{_fmt(per["p50"])} / {_fmt(per["p99"])} / {_fmt(per["max"])}', f'{1e3 / rate:g}'))
    exp.rows.append(Row(f'{tag}: missed samples, at the sim (skipped + command after the next sample) (%)',
                        f'{_fmt(sim["missed_pct"])} ({sim["skipped"]} + {sim["unanswered"]} of {sim["expected"]})',
                        '0', Check(f'missed samples, {tag}', sim['skipped'] + sim['unanswered'], '<=', 0, '',
                                   timing=True) if floors else None))
    exp.rows.append(Row(f'{tag}: round trip at the sim, sample → command p50 / p99 / max (ms)',
                        f'{_fmt(rt["p50"])} / {_fmt(rt["p99"])} / {_fmt(rt["max"])}',
                        f'≤ {RT_P99_FLOOR_MS:g} (p99)',
                        Check(f'round trip p99 at the sim, {tag}', rt['p99'], '<=', RT_P99_FLOOR_MS, 'ms',
                              timing=True) if floors and rate == 100.0 else None))
    lat = s.get('latency_ms')
    if lat:
        exp.rows.append(Row(f'{tag}: round trip through the bench process p50 / p99 (ms)',
                            f'{_fmt(lat["p50"])} / {_fmt(lat["p99"])}'))
    cpu = s['cpu_pct']
    graph = sum(v for n, v in cpu.items() if n.startswith('pneubot_'))
    exp.rows.append(Row(f'{tag}: CPU per node (% of one core)',
                        ', '.join(f'{n.replace("pneubot_", "")} {_fmt(v, 2)}' for n, v in cpu.items())
                        + f'; graph {_fmt(graph, 3)}'))
    stops = [e['reason'] for e in s['safety_events'] if e['state'] == 2]
    exp.rows.append(Row(f'{tag}: protective stops during the window', str(len(stops)) + (
        f' ({"; ".join(sorted(set(stops)))})' if stops else '')
        + ('' if s.get('ok_at_start') else '; latched at its start'), '0',
        Check(f'protective stops, {tag}', len(stops) + (0 if s.get('ok_at_start') else 1), '<=', 0, '',
              timing=True) if floors else None))
    for note in s.get('graph_notes', []):
        exp.notes.append(f'{tag}: {note}')


def exp_timing(bench):
    """Experiment 6: realtime graph timing at 100 Hz (and 250 Hz in the full run), each node its own process."""
    exp = Experiment(6, 'Timing of the live graph (realtime, one process per node)')
    bench.say(f'  bare relay pair (default executor) at 100 Hz for {bench.timing_s:g} s')
    relay = _relay_cpu(bench, bench.timing_s)
    runs = [('100 Hz', 100.0, bench.timing_s, True, None)]
    if not bench.quick:
        runs += [('250 Hz', 250.0, TIMING_250_S, True, None),
                 ('100 Hz, old settings', 100.0, bench.timing_s, False, 'default')]
    res = {}
    for tag, rate, secs, rt, executor in runs:
        how = 'events executor, SCHED_FIFO' if rt else 'default executor, normal priority'
        bench.say(f'  realtime graph at {rate:g} Hz for {secs:g} s ({how})')
        res[tag] = _timing_run(bench, rate, secs, stop_trials=bench.stop_trials if tag == '100 Hz' else 0,
                               realtime=rt, executor=executor, tag='' if rt else '-old')
        if 'stop_trials' in res[tag]:
            bench.shared['stop_trials'] = res[tag].pop('stop_trials')
    strip = lambda d: {k: (strip(v) if isinstance(v, dict) else v) for k, v in d.items()  # noqa: E731
                       if not k.endswith('_all_ms')}
    exp.data = {tag: strip(s) for tag, s in res.items()}
    exp.data['relay_pair_cpu_pct'] = relay
    if 250.0 in bench.shared.get('models', {}):
        exp.data['models_250hz'] = bench.shared['models'][250.0]
    for tag, rate, _, rt, _ in runs:
        _timing_rows(exp, tag, res[tag], rate, floors=rt)
    graph = {tag: sum(v for n, v in s['cpu_pct'].items() if n.startswith('pneubot_')) for tag, s in res.items()}
    ratio = graph['100 Hz'] / relay if relay > 0 else math.inf
    exp.rows.append(Row('100 Hz: CPU of the four graph nodes / a bare relay pair (same run)',
                        f'{_fmt(ratio)} ({_fmt(graph["100 Hz"], 3)} % / {_fmt(relay, 3)} %)'
                        + (f'; old settings {_fmt(graph["100 Hz, old settings"] / relay)}'
                           if '100 Hz, old settings' in graph and relay > 0 else ''),
                        f'≤ {CPU_RATIO_FLOOR:g}', Check('graph CPU / relay pair CPU, 100 Hz', ratio, '<=',
                                                      CPU_RATIO_FLOOR, 'x', timing=True)))
    sp = bench.servo_params()
    shipped = sp['controller'] + (f' {sp["pole_placement"]["pole_re"]}±{sp["pole_placement"]["pole_im"]}i'
                                  if sp['controller'] == 'pole_placement' else '')
    exp.notes.append(
        f'Nodes: sim (patient pushing in a circle, ±8 N), servo (shipped config: {shipped}), admittance '
        '(K = C = 50), trajectory (extend and retract, started), each from its runner script, the control '
        'processes (sim, servo, admittance) at SCHED_FIFO on the events executor unless "old settings" '
        '(rclpy\'s default executor, normal priority, as before this change). Missed samples and the '
        'round trip are the sim\'s own: each /valve_state carries the time from publishing the previous '
        'sample to the arrival of its command, NaN when it came after the next sample. The bench process '
        'also times the commands it receives (its own executor delay included).')
    exp.notes.append('The relay pair: pneubot_session.relay, a timer publisher and a subscriber that republishes '
                     'each JointState, rclpy.spin on the default executor, 100 Hz, measured just before the graph.')
    exp.notes.append('At 250 Hz the sim runs a temporary copy of config/sim.yaml with control_rate_hz 250, and the '
                     'servo the pole-placement models of config/servo.yaml converted to 0.004 s by '
                     'pneubot_control.sysid.resample_model (pole_placement.sample_time 0.004), or, where a model '
                     'has no continuous equivalent (a B root on the negative real axis), identified on the sim '
                     'at 250 Hz (data: models_250hz, "how").')
    exp.notes.append('Timings were taken on a 2-core machine shared with other work: compare the ratios within '
                     'one run; the absolute figures move from day to day.')
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for tag, s in res.items():
        sim = s.get('sim', {})
        if sim.get('round_trip_all_ms'):
            axes[0].hist(sim['round_trip_all_ms'], bins=80, histtype='step', label=tag, density=True)
            axes[1].hist(sim['period_all_ms'], bins=80, histtype='step', label=tag, density=True)
    axes[0].set_xlabel('sample → valve command round trip at the sim (ms)')
    axes[1].set_xlabel('sim loop period (ms)')
    for ax in axes:
        ax.set_yscale('log')
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    exp.figures.append(_save(bench, fig, 'fig_timing.png'))
    return exp


# ---------------------------------------------------------------------------------------- 7 speed

def _batch_rtf(bench, repeats=3, duration_s=10.0):
    """Real-time factor of the batch API: plant + servo (PID) + IK of the moving reference."""
    from pneubot_sim.batch import run_scenario
    _, ref_fn = _extend_retract(bench, 1, 0.0)
    rtf, cpu_rtf = [], []
    for _ in range(repeats):
        loop = TrackingLoop(bench.model, bench.servo_config(controller='pid'), ref_fn)
        plant = bench.plant()
        c0 = time.process_time()
        out = run_scenario(plant, loop, duration_s)
        cpu = time.process_time() - c0
        rtf.append(duration_s / out['wall_s'])
        cpu_rtf.append(duration_s / max(cpu, 1e-9))
    return rtf, cpu_rtf


def _lockstep_rtf(bench, rate_hz, window_s):
    from sensor_msgs.msg import JointState
    with LiveGraph(bench, f'lockstep-{rate_hz:g}hz', _graph_nodes(bench, rate_hz, lockstep=True)) as g:
        g.bring_up()
        stamps = []
        g.node.create_subscription(JointState, 'joint_states',
                                   lambda m: stamps.append((_stamp_ns(m.header.stamp) * 1e-9, time.monotonic())), 200)
        g.watcher.spin_for(1.0)
        n0 = len(stamps)
        g.watcher.spin_for(window_s)
        sel = stamps[n0:]
    if len(sel) < 2:
        return math.nan
    return (sel[-1][0] - sel[0][0]) / (sel[-1][1] - sel[0][1])


def exp_speed(bench):
    """Experiment 7: batch real-time factor (best of three) and the lockstep graph's."""
    exp = Experiment(7, 'Simulation speed')
    rtf, cpu_rtf = _batch_rtf(bench, repeats=3, duration_s=5.0 if bench.quick else 10.0)
    window = 8.0 if bench.quick else 15.0
    bench.say(f'  lockstep graph at 100 Hz for {window:g} s')
    lock = _lockstep_rtf(bench, 100.0, window)
    exp.data = {'batch_rtf_wall': rtf, 'batch_rtf_cpu': cpu_rtf, 'lockstep_rtf_100hz': lock,
                'load_average': os.getloadavg()}
    best = max(rtf)
    exp.rows = [
        Row('batch real-time factor, best / median of 3 (wall)', f'{_fmt(best)} / {_fmt(float(np.median(rtf)))}',
            'README: 26-33 (calibration runs)',
            Check('batch real-time factor (best of 3)', best, '>=', 20.0, timing=True)),
        Row('batch real-time factor, CPU time (median)', _fmt(float(np.median(cpu_rtf)))),
        Row('lockstep graph real-time factor, 100 Hz (4 node processes)', _fmt(lock)),
    ]
    exp.notes.append('Batch scenario: plant (1 kHz physics, 100 Hz control) + servo (PID) + inverse kinematics of the '
                     'moving reference each sample, one core; best of three runs (the others measure the '
                     'machine\'s other load as much as the code). Lockstep: sim, servo, admittance, trajectory, '
                     'each its own process, simulated seconds per wall second.')
    if 'impedance_rtf' in bench.shared:
        exp.rows.append(Row('batch real-time factor, impedance loop of experiment 5 (mean)',
                            _fmt(bench.shared['impedance_rtf'])))
    return exp


# ---------------------------------------------------------------------------------------- 8 endurance

def _read_back(session_dir):
    """Messages per topic in the session's complete splits, read message by message (rosbags)."""
    from rosbags.rosbag2 import Reader

    from pneubot_session.sessionmeta import split_dirs
    counts = {}
    for d in split_dirs(session_dir, complete_only=True):
        with Reader(d) as r:
            for conn, _, _ in r.messages():
                counts[conn.topic] = counts.get(conn.topic, 0) + 1
    return counts


def _endurance_run(bench, rate_hz, sim_s):
    import shutil

    import yaml
    from sensor_msgs.msg import JointState
    folder = tempfile.mkdtemp(prefix=f'pneubot-bench-session-{rate_hz:g}hz-')
    session = os.path.join(folder, 'session')
    res = {'rate_hz': rate_hz, 'sim_s_target': sim_s}
    try:
        with LiveGraph(bench, f'endurance-{rate_hz:g}hz',
                       _graph_nodes(bench, rate_hz, lockstep=True, recorder_dir=session)) as g:
            g.bring_up()
            stamps = []
            g.node.create_subscription(JointState, 'joint_states',
                                       lambda m: stamps.append(_stamp_ns(m.header.stamp) * 1e-9), 200)
            g.watcher.spin_until(lambda: bool(stamps), 10.0)
            s0, w0 = (stamps[0] if stamps else 0.0), time.monotonic()
            wall_limit = max(60.0, 20.0 * sim_s)
            next_say = w0 + 30.0
            while stamps and stamps[-1] - s0 < sim_s and time.monotonic() - w0 < wall_limit:
                g.watcher.spin_for(0.5)
                if time.monotonic() >= next_say:
                    next_say += 30.0
                    bench.say(f'    {rate_hz:g} Hz session: {stamps[-1] - s0:.0f} of {sim_s:g} s simulated')
                gone = g.launch.dead()
                if gone:
                    g.fail(f'{gone[0][0]} exited with code {gone[0][1]} during the session')
            res['sim_s'] = (stamps[-1] - s0) if stamps else 0.0
            res['wall_s'] = time.monotonic() - w0
            res['rtf'] = res['sim_s'] / res['wall_s']
            ok, text = g.watcher.trigger('recorder/stop', timeout_s=120.0)
            res['recorder_stop'] = text
            res['safety_events'] = [{'state': s, 'reason': r} for _, s, r, _ in g.safety]
        meta = yaml.safe_load(open(os.path.join(session, 'session.yaml'), encoding='utf-8'))['pneubot_session']
        read = _read_back(session)
        topics = {}
        for t, v in sorted(meta.get('topics', {}).items()):
            topics[t] = {'received': int(v['received']), 'written': int(v['written']), 'read': int(read.get(t, 0))}
        for t, n in read.items():
            topics.setdefault(t, {'received': 0, 'written': 0, 'read': n})
        res['topics'] = topics
        res['mismatched'] = [t for t, v in topics.items() if not v['received'] == v['written'] == v['read']]
        res['messages'] = sum(v['read'] for v in topics.values())
        res['lost'] = int(meta.get('lost', 0))
        res['closed_cleanly'] = bool(meta.get('closed_cleanly', False))
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return res


def exp_endurance(bench):
    """Experiment 8: recorded lockstep sessions at 100 and 250 Hz (full run only), and the stop latency."""
    exp = Experiment(8, 'Endurance: recorded lockstep sessions, protective stop')
    sessions = {}
    trials = bench.shared.get('stop_trials')
    if bench.quick and trials is None:
        exp.skipped = 'full run only (the quick run reports the stop latency when experiment 6 ran)'
        return exp
    for rate in (() if bench.quick else (100.0, 250.0)):
        bench.say(f'  recorded lockstep session at {rate:g} Hz, {bench.endurance_s:g} s simulated')
        sessions[rate] = _endurance_run(bench, rate, bench.endurance_s)
    if trials is None:
        bench.say('  protective-stop trials on a realtime graph at 100 Hz')
        s = _timing_run(bench, 100.0, 2.0, stop_trials=bench.stop_trials)
        trials = s.get('stop_trials', [])
    exp.data = {'sessions': {f'{r:g}hz': s for r, s in sessions.items()}, 'stop_trials': trials,
                'session_sim_s': bench.endurance_s}
    for rate, s in sessions.items():
        tag = f'{rate:g} Hz'
        exp.rows.append(Row(f'{tag} session: simulated / wall (s), real-time factor',
                            f'{_fmt(s.get("sim_s"))} / {_fmt(s.get("wall_s"))}, {_fmt(s.get("rtf"))}',
                            '600 s (endurance spec)'))
        exp.rows.append(Row(f'{tag} session: messages read back, topics with received ≠ written ≠ read',
                            f'{s.get("messages", 0)}, {len(s.get("mismatched", []))} of {len(s.get("topics", {}))}',
                            'must be equal',
                            Check(f'topics whose counts differ, {tag} session', len(s.get('mismatched', [1])), '<=', 0,
                                  '', kind='spec')))
        lines = ['| topic | received | written | read back |', '|---|---|---|---|']
        lines += [f'| {t} | {v["received"]} | {v["written"]} | {v["read"]} |' for t, v in s.get('topics', {}).items()]
        exp.details.append(f'{tag} session ({_fmt(s.get("sim_s"))} s simulated, closed cleanly '
                           f'{s.get("closed_cleanly")}, lost {s.get("lost")}):\n\n' + '\n'.join(lines))
    worst = max((t['arrival_ms'] for t in trials), default=math.nan)
    if any(not math.isfinite(t['arrival_ms']) for t in trials):
        worst = math.nan
    exp.rows.append(Row(f'protective stop after kill -9 of the servo, {len(trials)} trial(s), worst (ms)',
                        f'{_fmt(worst)} (latched {", ".join(_fmt(t["latched_ms"]) for t in trials)})',
                        f'≤ {STOP_SPEC_MS:g}',
                        Check('protective-stop latency after kill -9 of the servo (worst)', worst, '<=',
                              STOP_SPEC_MS, 'ms', kind='spec', timing=True)))
    if bench.quick:
        exp.notes.append('Quick run: the recorded sessions are left out; the stop latency comes from experiment 6\'s '
                         'realtime graph.')
    else:
        exp.notes.append(f'The endurance spec asks for 10-minute sessions at 100 and 250 Hz inside a 10-minute '
                         f'benchmark: the two cannot both hold. The full run records {bench.endurance_s:g} s of '
                         f'simulated time per rate (--endurance-s 600 runs the 10-minute sessions, far over the '
                         f'budget).')
    exp.notes.append('Sessions: sim (lockstep), servo, admittance, trajectory, recorder (use_sim_time), the recorder '
                     'stopped through /recorder/stop; counts: received and written from its session.yaml, read back '
                     'message by message from the complete splits with rosbags.')
    exp.notes.append('Stop latency: realtime graph at 100 Hz; wall time from os.kill(servo, SIGKILL) to the '
                     'PROTECTIVE_STOP arriving on /safety/status in the bench process ("latched" = its stamp, the '
                     'sim\'s clock when it latched). It is the command timeout (timeouts.command = 50 ms) plus '
                     'detection and delivery; the valves then ramp to the safe state within limits.stop_time.')
    return exp


# ---------------------------------------------------------------------------------------- 9 load

LOAD_TOOLS = 10              # tool invocations during the load test
LOAD_PERIOD_P99_MS = 12.0    # reported against this (a wall-clock figure)
_TOOL = """
import sys, rclpy
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
rclpy.init()
node = rclpy.create_node('pneubot_load_tool')
client = AsyncParameterClient(node, 'pneubot_admittance')
if not client.wait_for_services(timeout_sec=20.0):
    sys.exit('no parameter services within 20 s')
future = client.list_parameters([], 10)
rclpy.spin_until_future_complete(node, future, timeout_sec=20.0)
names = future.result().result.names if future.result() else []
future = client.set_parameters([Parameter('stiffness.y', Parameter.Type.DOUBLE, float(sys.argv[1]))])
rclpy.spin_until_future_complete(node, future, timeout_sec=20.0)
ok = future.result() is not None and future.result().results[0].successful
print(f'{len(names)} parameters listed; stiffness.y = {sys.argv[1]}: {"accepted" if ok else "refused"}')
sys.exit(0 if ok and names else 1)
"""


def exp_load(bench):
    """Experiment 9: the graph at 100 Hz with the recorder, beside two CPU hogs and ten tool invocations."""
    import shutil
    import subprocess

    from pneubot_session.bags import PER_SAMPLE_TOPICS, missing_samples, read_stamps
    exp = Experiment(9, 'Load: two CPU hogs and ten tools beside the recorded graph')
    secs = bench.load_s
    folder = tempfile.mkdtemp(prefix='pneubot-bench-load-')
    session = os.path.join(folder, 'session')
    tools, hogs = [], []
    try:
        with LiveGraph(bench, 'load-100hz', _graph_nodes(bench, 100.0, lockstep=False,
                                                         recorder_dir=session)) as g:
            g.bring_up()
            missing = g.watcher.wait_for_recorder(PER_SAMPLE_TOPICS, 60.0)
            if missing:
                g.fail(f'the recorder is not recording every per-sample topic: {missing}')
            from sensor_msgs.msg import JointState
            first = []
            sub = g.node.create_subscription(JointState, 'joint_states',
                                             lambda m: first or first.append(_stamp_ns(m.header.stamp)), 10)
            g.watcher.spin_until(lambda: bool(first), 5.0)
            g.node.destroy_subscription(sub)
            sim = _SimTiming(g.node)
            sim.active = True
            n0 = len(g.safety)
            ok_at_start = g.safety_state == 1
            bench.say(f'  {secs:g} s: two busy loops (one per core), {LOAD_TOOLS} tool processes')
            hogs = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(2)]
            t0 = time.monotonic()
            for i in range(LOAD_TOOLS):
                t_next = t0 + (i + 0.5) * secs / LOAD_TOOLS
                while time.monotonic() < t_next:
                    g.watcher.spin_for(0.1)
                k = 60.0 + 10.0 * i
                t_tool = time.monotonic()
                proc = subprocess.Popen([sys.executable, '-c', _TOOL, str(k)], stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, text=True)
                while proc.poll() is None:
                    g.watcher.spin_for(0.1)
                tools.append({'k': k, 'rc': proc.returncode, 'seconds': time.monotonic() - t_tool,
                              'output': (proc.stdout.read() or '').strip().splitlines()[-1:]})
            while time.monotonic() < t0 + secs:
                g.watcher.spin_for(0.1)
            for h in hogs:
                h.kill()
                h.wait()
            sim.active = False
            stops = [r for _, st, r, _ in g.safety[n0:] if st == 2]
            ok, text = g.watcher.trigger('recorder/stop', timeout_s=120.0)
        stamps = read_stamps(session, PER_SAMPLE_TOPICS)
        gone = missing_samples(stamps, first_ns=first[0] if first else None)
    finally:
        for h in hogs:
            if h.poll() is None:
                h.kill()
                h.wait()
        shutil.rmtree(folder, ignore_errors=True)
    timing = sim.stats(0.01)
    exp.data = {'seconds': secs, 'stops': stops, 'ok_at_start': ok_at_start, 'tools': tools,
                'missing_samples': {t: len(v) for t, v in gone.items()}, 'recorder_stop': text,
                'sim': {k: v for k, v in timing.items() if not k.endswith('_all_ms')},
                'samples_recorded': {t: len(v) for t, v in stamps.items()}}
    exp.rows.append(Row('protective stops during the load', str(len(stops)) + (
        f' ({"; ".join(sorted(set(stops)))})' if stops else '') + ('' if ok_at_start else '; not OK at its start'),
        '0', Check('protective stops under load', len(stops) + (0 if ok_at_start else 1), '<=', 0, '', kind='spec')))
    n_missing = sum(len(v) for v in gone.values())
    exp.rows.append(Row('samples missing from the bag, per-sample topics',
                        f'{n_missing}' + (f' ({", ".join(f"{t} {len(v)}" for t, v in gone.items())})' if gone else '')
                        + f'; {sum(len(v) for v in stamps.values())} messages on {len(stamps)} topics', '0',
                        Check('samples missing from the bag under load', n_missing, '<=', 0, '', kind='spec')))
    good = [t for t in tools if t['rc'] == 0]
    secs_t = [t['seconds'] for t in tools]
    exp.rows.append(Row('tool invocations (join, list parameters, set K) that succeeded; time p50 / max (s)',
                        f'{len(good)} of {len(tools)}; {_fmt(float(np.median(secs_t)) if secs_t else math.nan)} / '
                        f'{_fmt(max(secs_t) if secs_t else math.nan)}', f'{LOAD_TOOLS}',
                        Check('tool invocations that succeeded under load', len(good), '>=', LOAD_TOOLS, '',
                              kind='spec')))
    if timing.get('samples', 0) >= 10:
        per, rt = timing['period_ms'], timing['round_trip_ms']
        exp.rows.append(Row('sim loop period p50 / p99 / max (ms)',
                            f'{_fmt(per["p50"])} / {_fmt(per["p99"])} / {_fmt(per["max"])}',
                            f'≤ {LOAD_PERIOD_P99_MS:g} (p99)',
                            Check('period p99 under load', per['p99'], '<=', LOAD_PERIOD_P99_MS, 'ms', timing=True)))
        exp.rows.append(Row('missed samples at the sim (skipped + command after the next sample) (%); round trip '
                            'p99 / max (ms)',
                            f'{_fmt(timing["missed_pct"])} ({timing["skipped"]} + {timing["unanswered"]}); '
                            f'{_fmt(rt["p99"])} / {_fmt(rt["max"])}'))
    exp.notes.append(f'The graph of experiment 6 at 100 Hz plus the recorder (SCHED_FIFO 20, below the control '
                     f'processes), {secs:g} s with two '
                     'Python busy loops (normal priority, one per core) and, spread over the window, ten new rclpy '
                     'processes that each join the graph, list the admittance node\'s parameters and set '
                     'stiffness.y (60 to 150 N/m), one after the other. The bag is read back after recorder/stop: '
                     'every sample any per-sample topic holds must be on every other from its first recorded one '
                     '(from the first joint state after the recorder matched every publisher).')
    return exp


# ---------------------------------------------------------------------------------------- report

EXPERIMENTS = {1: exp_linearising, 2: exp_identification, 3: exp_demand_filter, 4: exp_task_space,
               5: exp_impedance, 6: exp_timing, 7: exp_speed, 8: exp_endurance, 9: exp_load}


def render_table(experiments, markdown=True):
    """The one table: experiment, figure, ours, paper or reference, floor, verdict."""
    rows = []
    for e in experiments:
        if e.skipped:
            rows.append((str(e.number), e.title, f'skipped: {e.skipped}', '', '', ''))
            continue
        for r in e.rows:
            rows.append((str(e.number), r.label, r.ours, r.reference,
                         f'{r.check.op} {_fmt(r.check.limit)} {r.check.unit}'.strip() if r.check else '',
                         r.check.verdict if r.check else ''))
    head = ('#', 'figure', 'ours', 'paper / reference', 'floor', 'result')
    if markdown:
        esc = [tuple(c.replace('|', '\\|') for c in row) for row in rows]
        return '\n'.join(['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
                         + ['| ' + ' | '.join(row) + ' |' for row in esc])
    widths = [min(max(len(h), *(len(row[i]) for row in rows)) if rows else len(h), 60) for i, h in enumerate(head)]

    def line(cells):
        return '  '.join(c.ljust(w) if len(c) <= w else c for c, w in zip(cells, widths))
    return '\n'.join([line(head), line(tuple('-' * w for w in widths))] + [line(row) for row in rows])


def exit_code(experiments):
    """0 when every check passed, 1 otherwise."""
    return 0 if all(c.passed for e in experiments for c in e.checks) else 1


def _machine():
    cpu = platform.processor() or ''
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as f:
            for line in f:
                if line.startswith('model name'):
                    cpu = line.split(':', 1)[1].strip()
                    break
    except OSError:
        pass
    return {'cores': os.cpu_count(), 'cpu': cpu, 'python': platform.python_version(),
            'platform': platform.platform()}


def write_results(bench, experiments, total_s, load_start):
    """results.md and results.json in ``bench.out``; returns their paths."""
    os.makedirs(bench.out, exist_ok=True)
    mach = _machine()
    failed = [c for e in experiments for c in e.checks if not c.passed]
    meta = {'date_utc': bench.started.strftime('%Y-%m-%d %H:%M UTC'), 'mode': 'quick' if bench.quick else 'full',
            'machine': mach, 'load_average_start': load_start, 'load_average_end': os.getloadavg(),
            'total_wall_s': total_s, 'seed': bench.seed, 'checks_failed': len(failed),
            'checks_total': sum(len(e.checks) for e in experiments)}
    with open(os.path.join(bench.out, 'results.json'), 'w', encoding='utf-8') as f:
        json.dump({'meta': _jsonable(meta), 'experiments': [e.to_dict() for e in experiments]}, f, indent=1)
    md = [f'# pneubot bench results, {meta["date_utc"]} ({meta["mode"]} run)', '',
          f'Machine: {mach["cores"]} cores ({mach["cpu"]}), Python {mach["python"]}; load average at the start '
          f'{", ".join(f"{v:.2f}" for v in load_start)}, at the end '
          f'{", ".join(f"{v:.2f}" for v in meta["load_average_end"])} (the machine is shared: timings are noisy). '
          f'Total {total_s:.0f} s. Seed {bench.seed}. Regenerate with `./pneubot bench'
          f'{" --quick" if bench.quick else ""}`.', '',
          f'**{meta["checks_total"] - len(failed)} of {meta["checks_total"]} checks passed'
          + (f'; FAILED: {"; ".join(c.name + " (" + c.describe() + ")" for c in failed)}**' if failed else '**'),
          '', render_table(experiments), '']
    for e in experiments:
        md += [f'## {e.number}. {e.title}', '']
        if e.skipped:
            md += [f'Skipped: {e.skipped}.', '']
            continue
        md += [f'Wall time {e.wall_s:.1f} s.', '']
        for block in e.details:
            md += [block, '']
        for n in e.notes:
            md += [f'- {n}']
        if e.notes:
            md.append('')
        for fig in e.figures:
            md += [f'![{fig}]({fig})', '']
    path_md = os.path.join(bench.out, 'results.md')
    with open(path_md, 'w', encoding='utf-8') as f:
        f.write('\n'.join(md))
    return path_md, os.path.join(bench.out, 'results.json')


# ---------------------------------------------------------------------------------------- main

def _parse(argv):
    p = argparse.ArgumentParser(prog='pneubot bench', description=__doc__.split('\n')[0])
    p.add_argument('--quick', action='store_true',
                   help='the short run (under 2 minutes; 100 Hz timing only, no recorded sessions)')
    p.add_argument('--out', default=None, help='results folder (default bench/results/<date>[-quick])')
    p.add_argument('--only', default=None, help='comma-separated experiment numbers, e.g. 1,2,5')
    p.add_argument('--seed', type=int, default=0, help='seed of the sensor noise and the PRBS (default 0)')
    p.add_argument('--endurance-s', type=float, default=None,
                   help='simulated s per recorded session of experiment 8 (default 60; the endurance spec says 600)')
    p.add_argument('--timing-s', type=float, default=None, help='s of the timing window (default 30, quick 10)')
    p.add_argument('--stop-trials', type=int, default=None, help='kill -9 trials of the servo (default 3, quick 1)')
    p.add_argument('--load-s', type=float, default=None, help='s of the load test, experiment 9 (default 60, quick 30)')
    p.add_argument('--domain-id', type=int, default=DEFAULT_DOMAIN_ID,
                   help=f'ROS_DOMAIN_ID of the bench\'s graphs (default {DEFAULT_DOMAIN_ID})')
    return p.parse_args(argv)


def _choose(only, quick):
    if not only:
        return list(EXPERIMENTS)
    try:
        chosen = sorted({int(x) for x in only.split(',') if x.strip()})
    except ValueError:
        raise BenchError(f'--only = {only!r}: comma-separated numbers from 1 to {max(EXPERIMENTS)}') from None
    bad = [n for n in chosen if n not in EXPERIMENTS]
    if bad or not chosen:
        raise BenchError(f'--only = {only!r}: experiments are numbered 1 to {max(EXPERIMENTS)}')
    return chosen


def main(argv=None):
    """``./pneubot bench [--quick] [--out DIR] [--only N,..]``: run, print the table, write the results."""
    args = _parse(sys.argv[1:] if argv is None else argv)
    try:
        chosen = _choose(args.only, args.quick)
        bench = Bench(quick=args.quick, out=args.out, seed=args.seed, domain_id=args.domain_id,
                      endurance_s=args.endurance_s, timing_s=args.timing_s, stop_trials=args.stop_trials,
                      load_s=args.load_s)
    except BenchError as err:
        print(f'pneubot bench: {err}', file=sys.stderr)
        return 2
    os.environ['ROS_DOMAIN_ID'] = str(bench.domain_id)
    from pneubot_common.node_support import use_graph_environment
    use_graph_environment()
    os.makedirs(bench.out, exist_ok=True)
    load_start = os.getloadavg()
    bench.say(f'{"quick" if bench.quick else "full"} run of experiments {", ".join(map(str, chosen))}; '
              f'{os.cpu_count()} cores, load average {load_start[0]:.2f}; results in {bench.out}')
    t_all = time.monotonic()
    done = []
    for i, n in enumerate(chosen, 1):
        fn = EXPERIMENTS[n]
        bench.say(f'[{i}/{len(chosen)}] experiment {n}: {fn.__doc__.split(chr(10))[0].split(": ", 1)[-1].rstrip(".")}')
        t0 = time.monotonic()
        try:
            exp = fn(bench)
        except Exception as exc:        # noqa: BLE001 - one failed experiment must not hide the others
            exp = Experiment(n, fn.__doc__.split('\n')[0])
            exp.rows.append(Row('experiment ran', f'error: {type(exc).__name__}: {exc}', '',
                                Check(f'experiment {n} ran', 0, '>', 0)))
            exp.notes.append(f'error: {type(exc).__name__}: {exc}')
        exp.wall_s = time.monotonic() - t0
        if n == 5 and 'batch_rtf' in exp.data:
            bench.shared['impedance_rtf'] = exp.data['batch_rtf']
        failed = [c for c in exp.checks if not c.passed]
        bench.say(f'    done in {exp.wall_s:.1f} s' + (f' ({exp.skipped})' if exp.skipped else '')
                  + (f'; FAIL: {", ".join(c.name + " " + c.describe() for c in failed)}' if failed else ''))
        done.append(exp)
    total = time.monotonic() - t_all
    path_md, path_json = write_results(bench, done, total, load_start)
    print()
    print(render_table(done, markdown=False))
    print()
    code = exit_code(done)
    n_checks = sum(len(e.checks) for e in done)
    n_fail = sum(1 for e in done for c in e.checks if not c.passed)
    bench.say(f'{n_checks - n_fail} of {n_checks} checks passed in {total:.0f} s; {path_md}, {path_json}')
    return code


if __name__ == '__main__':
    sys.exit(main())
