"""The sim node's own parameters as data, ROS-free: the patient's and the fault injections (docs/design.md).

sim_node.py declares every row of :data:`PATIENT_PARAMETERS` (read-only) and of
:data:`INJECTION_PARAMETERS` (settable while running), builds the Patient with
:func:`patient_config` and checks a live change with :func:`check_injection`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

from pneubot_common.checks import check_range
from pneubot_common.errors import ConfigError
from pneubot_sim.patient import PatientConfig

__all__ = ['ParameterRow', 'PATIENT_PARAMETERS', 'INJECTION_PARAMETERS', 'patient_config', 'check_injection']


@dataclass(frozen=True)
class ParameterRow:
    """One parameter: name, default, description (unit first), allowed [lo, hi]."""

    name: str
    default: object
    text: str
    lo: Optional[float] = None
    hi: Optional[float] = None
    integer: bool = False


PATIENT_PARAMETERS = (
    ParameterRow('patient.kind', 'none', 'patient: none, constant, circle, steps (scripted force); improving, '
                 'slacking, tiring (follow therapy/reference, pneubot_sim/patient.py)'),
    ParameterRow('patient.amplitude_n', 8.0, 'N, amplitude of the circular push', 0.0, 100.0),
    ParameterRow('patient.frequency_hz', 0.5, 'Hz, frequency of the circular push', 0.0, 20.0),
    ParameterRow('patient.force_x_n', 0.0, 'N, constant force along task x', -100.0, 100.0),
    ParameterRow('patient.force_y_n', 0.0, 'N, constant force along task y', -100.0, 100.0),
    ParameterRow('patient.start_s', 0.0, 's, simulated time the scripted force starts', 0.0, 1e6),
    ParameterRow('patient.damping_n_s_per_m', 20.0, "N·s/m, the tracking patient arm's viscous resistance",
                 0.0, 1000.0),
    ParameterRow('patient.track_stiffness_n_per_m', 300.0, 'N/m, its pull toward the reference at full effort',
                 0.0, 5000.0),
    ParameterRow('patient.effort_start', -1.0, "effort a_0 in [0, 1]; -1: the kind's default", -1.0, 1.0),
    ParameterRow('patient.effort_end', -1.0, "effort a_1 in [0, 1]; -1: the kind's default", -1.0, 1.0),
    ParameterRow('patient.effort_time_s', -1.0, "s, effort time constant tau; -1: the kind's default", -1.0, 1e6),
    ParameterRow('patient.session_s', 120.0, 's, improving: practice per earlier session', 0.0, 1e6),
    ParameterRow('patient.slack_k_full_n_per_m', 60.0, 'N/m, slacking: full effort at or below this K', 0.0, 500.0),
    ParameterRow('patient.slack_k_none_n_per_m', 150.0, 'N/m, slacking: no effort from this K on', 0.0, 500.0),
    ParameterRow('patient.session', 0, 'improving: sessions of practice before this one', 0, 100000, integer=True),
)

INJECTION_PARAMETERS = (
    ParameterRow('inject_sensor_gap_s', 0.0, 's, set to silence the sensors for this long (fault injection)',
                 0.0, 60.0),
    ParameterRow('inject_cycle_delay_s', 0.0, 's, realtime only: each control cycle takes this much longer (fault '
                 'injection: above half a period every cycle is late); 0 = off', 0.0, 0.5),
)


def patient_config(value: Callable[[str], object]) -> PatientConfig:
    """The PatientConfig of the ``patient.*`` parameters, ``value(name)`` giving each (-1: the kind's default)."""
    def default_if_negative(name):
        v = value(f'patient.{name}')
        return None if v < 0 else v
    return PatientConfig(
        kind=value('patient.kind'), amplitude_n=value('patient.amplitude_n'),
        frequency_hz=value('patient.frequency_hz'),
        force_xy_n=(value('patient.force_x_n'), value('patient.force_y_n')), start_s=value('patient.start_s'),
        damping_n_s_per_m=value('patient.damping_n_s_per_m'),
        track_stiffness_n_per_m=value('patient.track_stiffness_n_per_m'),
        **{n: default_if_negative(n) for n in ('effort_start', 'effort_end', 'effort_time_s')},
        session=value('patient.session'), session_s=value('patient.session_s'),
        slack_k_full_n_per_m=value('patient.slack_k_full_n_per_m'),
        slack_k_none_n_per_m=value('patient.slack_k_none_n_per_m'))


def check_injection(name, value):
    """None if a fault injection parameter may take ``value``, else the reason (name, value, range)."""
    for row in INJECTION_PARAMETERS:
        if row.name == name:
            try:
                check_range(name, value, 's', row.lo, row.hi)
            except ConfigError as exc:      # the message every setting's check gives (pneubot_common.checks)
                return str(exc)
    return None
