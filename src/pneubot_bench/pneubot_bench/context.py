"""One bench run: its options, the objects the experiments share, its output folder and figures."""
from __future__ import annotations

import datetime
import os
import sys
from dataclasses import fields, replace

from pneubot_bench.results import BenchError

__all__ = ['DEFAULT_DOMAIN_ID', 'Bench', 'pyplot', 'save_figure']


DEFAULT_DOMAIN_ID = 77      # the bench's own ROS domain, away from ./pneubot's 42 and the tests' 101-230


class Bench:
    """Options, shared objects and the output folder of one run."""

    def __init__(self, quick=False, out=None, seed=0, domain_id=DEFAULT_DOMAIN_ID, endurance_s=None,
                 stop_trials=None, timing_s=None, stream=None, load_s=None, profile=False):
        from pneubot_session.launcher import ROOT
        self.quick = bool(quick)
        self.profile = bool(profile)    # experiment 6 adds a profiled run: where each node's CPU goes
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
        self._identify_config = None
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

    @property
    def identify_config(self):
        """config/identify.yaml (:class:`~pneubot_bench.identify_config.IdentifyConfig`)."""
        if self._identify_config is None:
            from pneubot_bench.identify_config import load_identify_config
            self._identify_config = load_identify_config()
        return self._identify_config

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
            rst={j: RstSpec(tuple(pp[j]['a']), tuple(pp[j]['b']), int(pp[j]['delay']),
                            bool(pp[j].get('adaptive', False))) for j in joints},
            auxiliary_poles=(float(pp['auxiliary_pole']),) if float(pp.get('auxiliary_pole', 0.0)) > 0 else (),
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


def pyplot():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def save_figure(bench, fig, name):
    os.makedirs(bench.figures_dir, exist_ok=True)
    path = os.path.join(bench.figures_dir, name)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    pyplot().close(fig)
    return name
