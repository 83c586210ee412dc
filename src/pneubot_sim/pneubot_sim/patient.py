"""The simulated patient: the force applied at the end-point, in the task frame.

The force is the sum of a scripted part (none, constant, the paper's circular
push, steps, or a recorded CSV) and an optional arm model, a spring-damper
attached to the end-point that pulls toward the arm's own target. Everything
is deterministic (the scripted part has no randomness).

Task frame: x vertical up, y horizontal reach (docs/design.md). The force is the
one the patient applies **to** the robot.

Three patients who follow the therapy reference, for the assistance-as-needed
layer (``improving``, ``slacking``, ``tiring``), share one arm: a viscous
resistance to motion (an impaired arm's tone) and a voluntary pull toward the
reference whose strength is the patient's *effort* a in [0, 1], per task axis:

.. math:: F = -b \\dot p + a k_t (r - p)

(b = ``damping_n_s_per_m``, k_t = ``track_stiffness_n_per_m``, p the
end-point, r the reference). With the robot's admittance of stiffness K the
tracking error of a slow movement is about b |v| / (K + a k_t): effort and K
both reduce it, which is what the adaptation learns from. The effort is

* ``improving``: a = a_1 - (a_1 - a_0) exp(-T / tau), T = session * session_s + t:
  it grows with practice, within a session and from session to session
  (defaults a_0 = 0, a_1 = 1, tau = 60 s);
* ``tiring``: a = a_1 + (a_0 - a_1) exp(-t / tau): it falls within a session,
  rested again at the next (defaults a_0 = 1, a_1 = 0, tau = 20 s);
* ``slacking``: a = a_0 clip((K_none - K) / (K_none - K_full), 0, 1) per axis:
  full effort while the robot's K is at most K_full (``slack_k_full_n_per_m``),
  none from K_none (``slack_k_none_n_per_m``) on: it stops trying when helped
  (Wolbrecht et al. 2008); K unknown counts as no help.

Until a reference is known the pull is zero; the session time t counts from
the first reference (the therapy's start). Everything is deterministic.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field

import numpy as np

from pneubot_common.checks import check_range
from pneubot_sim.plant import SimConfigError

__all__ = ['PatientConfig', 'Patient', 'PATIENT_KINDS', 'TRACKING_KINDS', 'EFFORT_DEFAULTS']

PATIENT_KINDS = ('none', 'constant', 'circle', 'steps', 'csv', 'improving', 'slacking', 'tiring')
TRACKING_KINDS = ('improving', 'slacking', 'tiring')
"""Kinds that follow the therapy reference (the sim gives them the reference; slacking also K)."""
EFFORT_DEFAULTS = {'improving': (0.0, 1.0, 60.0), 'tiring': (1.0, 0.0, 20.0), 'slacking': (1.0, 1.0, 60.0)}
"""kind -> (effort_start, effort_end, effort_time_s) when the config leaves them None."""


@dataclass
class PatientConfig:
    """Scripted force and arm model; units in the names."""

    kind: str = 'none'
    amplitude_n: float = 8.0            # circle: amplitude of Fx and Fy
    frequency_hz: float = 0.5           # circle: frequency of the push
    force_xy_n: tuple = (0.0, 0.0)      # constant: (Fx, Fy)
    steps: list = field(default_factory=list)   # steps: [(t_s, fx_n, fy_n), ...] held from t_s
    csv_path: str = ''                  # csv: columns t_s, fx_n, fy_n (linear interpolation)
    ramp_s: float = 1.0                 # s, smooth fade-in of the scripted force (no step at t=0)
    start_s: float = 0.0                # s, scripted force starts here
    arm_enabled: bool = False
    arm_stiffness_n_per_m: float = 100.0
    arm_damping_n_s_per_m: float = 20.0
    arm_target_xy_m: tuple = (-0.10, 0.45)
    # the tracking patients (TRACKING_KINDS)
    damping_n_s_per_m: float = 20.0     # b: the arm's viscous resistance to motion
    track_stiffness_n_per_m: float = 300.0  # k_t: the voluntary pull toward the reference at full effort
    effort_start: float | None = None   # a_0, [0, 1]; None: EFFORT_DEFAULTS of the kind
    effort_end: float | None = None     # a_1, [0, 1]; None: EFFORT_DEFAULTS of the kind
    effort_time_s: float | None = None  # tau, s; None: EFFORT_DEFAULTS of the kind
    session: int = 0                    # improving: sessions of practice before this one
    session_s: float = 120.0            # improving: s of practice per earlier session
    slack_k_full_n_per_m: float = 60.0  # slacking: full effort at or below this K
    slack_k_none_n_per_m: float = 150.0  # slacking: no effort at or above this K

    def effort_settings(self):
        """(a_0, a_1, tau_s) in force: the config's, or the kind's defaults."""
        d = EFFORT_DEFAULTS.get(self.kind, (0.0, 0.0, 1.0))
        return tuple(d[i] if v is None else float(v)
                     for i, v in enumerate((self.effort_start, self.effort_end, self.effort_time_s)))

    def validate(self):
        if self.kind not in PATIENT_KINDS:
            raise SimConfigError(f'patient kind = {self.kind!r}: one of {", ".join(PATIENT_KINDS)}')
        for name, lo, hi, unit in (('amplitude_n', 0.0, 100.0, 'N'), ('frequency_hz', 0.0, 20.0, 'Hz'),
                                   ('ramp_s', 0.0, 60.0, 's'), ('start_s', 0.0, 1e6, 's'),
                                   ('arm_stiffness_n_per_m', 0.0, 5000.0, 'N/m'),
                                   ('arm_damping_n_s_per_m', 0.0, 1000.0, 'N·s/m')):
            check_range(f'patient {name}', getattr(self, name), unit, lo, hi, error=SimConfigError)
        a0, a1, tau = self.effort_settings()
        for name, v, lo, hi, unit in (('damping_n_s_per_m', self.damping_n_s_per_m, 0.0, 1000.0, 'N·s/m'),
                                      ('track_stiffness_n_per_m', self.track_stiffness_n_per_m, 0.0, 5000.0, 'N/m'),
                                      ('effort_start', a0, 0.0, 1.0, '(dimensionless)'),
                                      ('effort_end', a1, 0.0, 1.0, '(dimensionless)'),
                                      ('effort_time_s', tau, 1e-3, 1e6, 's'),
                                      ('session', self.session, 0, 100000, '(count)'),
                                      ('session_s', self.session_s, 0.0, 1e6, 's'),
                                      ('slack_k_full_n_per_m', self.slack_k_full_n_per_m, 0.0, 500.0, 'N/m'),
                                      ('slack_k_none_n_per_m', self.slack_k_none_n_per_m, 0.0, 500.0, 'N/m')):
            check_range(f'patient {name}', v, unit, lo, hi, error=SimConfigError)
        if self.slack_k_none_n_per_m <= self.slack_k_full_n_per_m:
            raise SimConfigError(f'patient slack_k_none_n_per_m = {self.slack_k_none_n_per_m!r} N/m must be above '
                                 f'slack_k_full_n_per_m = {self.slack_k_full_n_per_m!r} N/m')
        f = np.asarray(self.force_xy_n, dtype=float)
        if f.shape != (2,) or not np.all(np.isfinite(f)) or np.any(np.abs(f) > 100):
            raise SimConfigError(f'patient force_xy_n = {self.force_xy_n!r} N: two values in [-100, 100]')
        return self


class Patient:
    """Force (N, task frame, 3-vector with lateral z = 0) at time t."""

    def __init__(self, config: PatientConfig | None = None):
        self.cfg = (config or PatientConfig()).validate()
        self._effort = self.cfg.effort_settings()
        self._session_t0 = None      # s, when the first reference came (the session's start)
        self._table = None
        self._arm_target = np.asarray(self.cfg.arm_target_xy_m, dtype=float)
        # Whether force() reads the end-point and its velocity (else the caller may pass None).
        self.uses_end_point = self.cfg.kind in TRACKING_KINDS or bool(self.cfg.arm_enabled)
        if self.cfg.kind == 'csv':
            self._table = self._load_csv(self.cfg.csv_path)
        if self.cfg.kind == 'steps':
            try:
                self._steps = sorted((float(t), float(fx), float(fy)) for t, fx, fy in self.cfg.steps)
            except (TypeError, ValueError) as exc:
                raise SimConfigError(f'patient steps: each entry is [t_s, fx_n, fy_n] ({exc})') from exc

    @staticmethod
    def _load_csv(path):
        try:
            with open(path, newline='', encoding='utf-8') as f:
                rows = [r for r in csv.reader(f) if r and not r[0].lstrip().startswith('#')]
        except OSError as exc:
            raise SimConfigError(f'patient csv_path {path!r}: cannot read ({exc.strerror})') from exc
        if rows and not _is_number(rows[0][0]):
            rows = rows[1:]
        try:
            table = np.array([[float(c) for c in r[:3]] for r in rows])
        except ValueError as exc:
            raise SimConfigError(f'patient csv {path}: columns t_s, fx_n, fy_n must be numbers ({exc})') from exc
        if table.ndim != 2 or table.shape[0] < 2 or table.shape[1] != 3:
            raise SimConfigError(f'patient csv {path}: need at least two rows of t_s, fx_n, fy_n')
        if np.any(np.diff(table[:, 0]) <= 0):
            raise SimConfigError(f'patient csv {path}: t_s must increase')
        return table

    def scripted(self, t_s):
        """The scripted force (Fx, Fy) in N at time t_s."""
        return np.array(self._scripted_xy(t_s))

    def _scripted_xy(self, t_s):
        # The scripted force as two floats: force() runs once per control period, and numpy on
        # two-element arrays costs more than the arithmetic.
        c = self.cfg
        tau = t_s - c.start_s
        if c.kind == 'none' or c.kind in TRACKING_KINDS or tau < 0:
            return 0.0, 0.0
        if c.kind == 'constant':
            fx, fy = (float(v) for v in c.force_xy_n)
        elif c.kind == 'circle':
            w = 2.0 * math.pi * c.frequency_hz * tau
            fx, fy = c.amplitude_n * math.sin(w), c.amplitude_n * math.cos(w)
        elif c.kind == 'steps':
            fx = fy = 0.0
            for t0, sx, sy in self._steps:
                if tau >= t0:
                    fx, fy = sx, sy
            return fx, fy  # steps are steps: no fade-in
        else:
            tab = self._table
            fx, fy = float(np.interp(tau, tab[:, 0], tab[:, 1])), float(np.interp(tau, tab[:, 0], tab[:, 2]))
        if c.ramp_s > 0 and tau < c.ramp_s:
            s = tau / c.ramp_s
            fade = s * s * (3.0 - 2.0 * s)      # smoothstep from 0 to 1 over ramp_s
            fx, fy = fx * fade, fy * fade
        return fx, fy

    def effort(self, t_s, stiffness_xy=None):
        """The tracking patient's effort a per task axis (x, y), in [0, 1], at session time t_s (s).

        In ``force`` the session time counts from the first reference the patient saw (the
        therapy's start), not from the simulation's.

        ``stiffness_xy``: the robot's K per axis (N/m), for ``slacking``; None when unknown.
        """
        c = self.cfg
        a0, a1, tau = self._effort
        if c.kind == 'improving':
            a = a1 - (a1 - a0) * math.exp(-(c.session * c.session_s + max(t_s, 0.0)) / tau)
            return np.array([a, a])
        if c.kind == 'tiring':
            a = a1 + (a0 - a1) * math.exp(-max(t_s, 0.0) / tau)
            return np.array([a, a])
        if c.kind == 'slacking':
            if stiffness_xy is None:
                return np.array([a0, a0])
            k = np.asarray(stiffness_xy, dtype=float)
            span = c.slack_k_none_n_per_m - c.slack_k_full_n_per_m
            return a0 * np.clip((c.slack_k_none_n_per_m - k) / span, 0.0, 1.0)
        return np.zeros(2)

    def force(self, t_s, endpoint_xy, endpoint_vel_xy, reference_xy=None, stiffness_xy=None):
        """Total force on the robot (task frame, N): scripted, the arm model, the tracking patient.

        ``reference_xy`` (m) and ``stiffness_xy`` (N/m) are what a tracking patient follows and
        feels; the other kinds ignore them.
        """
        fx, fy = self._scripted_xy(t_s)
        c = self.cfg
        if c.kind in TRACKING_KINDS:
            f = -c.damping_n_s_per_m * np.asarray(endpoint_vel_xy, dtype=float)
            if reference_xy is not None:
                if self._session_t0 is None:
                    self._session_t0 = t_s
                pull = c.track_stiffness_n_per_m * (np.asarray(reference_xy, dtype=float)
                                                    - np.asarray(endpoint_xy, dtype=float))
                f = f + self.effort(t_s - self._session_t0, stiffness_xy) * pull
            fx, fy = fx + float(f[0]), fy + float(f[1])
        if c.arm_enabled:
            f = (np.array([fx, fy]) + c.arm_stiffness_n_per_m * (self._arm_target - endpoint_xy)
                 - c.arm_damping_n_s_per_m * endpoint_vel_xy)
            fx, fy = f.tolist()
        return np.array([fx, fy, 0.0])


def _is_number(s):
    try:
        float(s)
        return True
    except ValueError:
        return False
