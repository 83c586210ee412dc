"""config/identify.yaml: the settings each joint model is identified with, ROS-free.

``paper`` is the paper's form of Eq. (1) (``./pneubot identify``'s defaults, bench
experiment 2); ``shipped`` holds, per joint, the settings behind the model of that joint in
config/servo.yaml (``./pneubot identify --shipped``; the bench, identifying a joint at
another control rate). Every value is checked on loading: an error names the field, its
value and what is allowed.
"""
from __future__ import annotations

from dataclasses import dataclass

import yaml

from pneubot_control.errors import ControlConfigError, check_choice, check_int_range, check_range

__all__ = ['IdentifySettings', 'IdentifyConfig', 'load_identify_config', 'JOINTS']

JOINTS = ('joint1', 'joint2', 'joint3')
_KEYS = ('hold', 'amplitude_v', 'na', 'nb', 'delay')


@dataclass(frozen=True)
class IdentifySettings:
    """One identification run: the PRBS (V, samples), its length and seed, the ARX orders."""

    hold: int               # samples, the PRBS's shortest level (1: white)
    amplitude_v: float      # V on the linearised input, within the valve range (0, 0.12]
    na: int                 # A coefficients
    nb: int                 # B coefficients
    delay: int              # samples before the first B coefficient
    duration_s: float = 20.0
    seed: int = 0


@dataclass(frozen=True)
class IdentifyConfig:
    paper_joint: str
    paper: IdentifySettings
    shipped: dict           # joint name -> IdentifySettings


def _settings(where, entry, duration_s, seed):
    if not isinstance(entry, dict):
        raise ControlConfigError(f'{where} = {entry!r}: allowed a mapping with {", ".join(_KEYS)}')
    missing = [k for k in _KEYS if k not in entry]
    if missing:
        raise ControlConfigError(f'{where}: {", ".join(missing)} missing; each entry needs {", ".join(_KEYS)}')
    return IdentifySettings(
        hold=check_int_range(f'{where}.hold', entry['hold'], 'samples', 1, 50),
        amplitude_v=check_range(f'{where}.amplitude_v', entry['amplitude_v'], 'V', 0.0, 0.12, low_inclusive=False),
        na=check_int_range(f'{where}.na', entry['na'], '', 1, 6),
        nb=check_int_range(f'{where}.nb', entry['nb'], '', 1, 6),
        delay=check_int_range(f'{where}.delay', entry['delay'], 'samples', 1, 20),
        duration_s=duration_s, seed=seed)


def load_identify_config(path=None):
    """:class:`IdentifyConfig` of ``path`` (default: the installed config/identify.yaml)."""
    if path is None:
        from pneubot_description.paths import resource_path
        path = resource_path('config', 'identify.yaml')
    with open(path, encoding='utf-8') as f:
        doc = yaml.safe_load(f) or {}
    top = doc.get('pneubot_identify') if isinstance(doc, dict) else None
    if not isinstance(top, dict):
        raise ControlConfigError(f'{path}: pneubot_identify missing; it holds duration_s, seed, paper and shipped')
    duration_s = check_range('pneubot_identify.duration_s', top.get('duration_s', 20.0), 's', 1.0, 600.0)
    seed = check_int_range('pneubot_identify.seed', top.get('seed', 0), '', 0)
    paper = top.get('paper')
    if not isinstance(paper, dict):
        raise ControlConfigError(f'pneubot_identify.paper = {paper!r}: allowed a mapping with joint, '
                                 f'{", ".join(_KEYS)}')
    paper_joint = check_choice('pneubot_identify.paper.joint', paper.get('joint', 'joint3'), JOINTS)
    shipped = top.get('shipped')
    if not isinstance(shipped, dict) or sorted(shipped) != list(JOINTS):
        raise ControlConfigError(f'pneubot_identify.shipped = {shipped!r}: allowed a mapping with one entry '
                                 f'per joint, {", ".join(JOINTS)}')
    return IdentifyConfig(
        paper_joint=paper_joint,
        paper=_settings('pneubot_identify.paper', paper, duration_s, seed),
        shipped={j: _settings(f'pneubot_identify.shipped.{j}', shipped[j], duration_s, seed) for j in JOINTS})
