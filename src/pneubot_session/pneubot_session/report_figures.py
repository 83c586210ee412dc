"""The session report's figures, drawn with matplotlib (Agg, no display; no ROS).

:func:`draw_figures` writes into the report folder:

* ``task_x.png``, ``task_y.png``: per task axis, in the style of the paper's
  Figs. 11-15: reference, reference + impedance offset and the actual
  end-point; the task force; K and C over time (from ``/parameter_events``);
* ``joints.png``: per joint, demand against actual angle, and the control
  signal with the samples where the valve command was clamped marked;
* ``path.png``: the end-point path in the task plane;
* ``speed.png``: the end-point speed with the movements cut from the therapy
  reference marked (:func:`pneubot_session.movement_report.draw_speed_figure`).

Time spent in a protective stop is shaded: the arm floated then, so its motion is
not tracking.

Reference: Richardson et al., Control Engineering Practice 13 (2005) 291-303,
Figs. 11-15.

Example
-------
>>> draw_figures(data, compute_numbers(data), 'out')     # doctest: +SKIP
{'task_x.png': 'task x: reference, ...', ...}
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .report_data import AXES, JOINTS
from .report_numbers import (end_point, impedance_timeline, interpolate_at, load_model, saturation_flags,
                             task_force)

__all__ = ['FIGURES', 'AXIS_NAMES', 'draw_figures']

FIGURES = ('task_x.png', 'task_y.png', 'joints.png', 'path.png', 'speed.png')
AXIS_NAMES = {'x': 'x (vertical)', 'y': 'y (reach)'}


def _step(series, t_end):
    """x, y of a step plot through ``[(t, value, how)]`` up to ``t_end``."""
    if not series:
        return None
    ts = [s[0] for s in series] + [max(t_end, series[-1][0])]
    vs = [s[1] for s in series] + [series[-1][1]]
    return np.asarray(ts), np.asarray(vs)


def draw_figures(data, numbers, out_dir, model=None):
    """Write the report's PNG figures into ``out_dir``; returns ``{file name: what it shows}``."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    if model is None:
        model, _ = load_model()
    written = {}
    end = end_point(data, model)
    force = task_force(data, model)
    timeline, changes = impedance_timeline(data)
    t_last = numbers.get('duration_s', 0.0)
    actual_label = ('actual (ground truth)' if data.has('/sim/ground_truth') and end is not None
                    and 'ground_truth' in end[2] else 'actual (measured)')
    plt.rcParams.update({'font.size': 9})

    for j, axis in enumerate(AXES):
        fig, axes = plt.subplots(3, 1, figsize=(10, 8.5), sharex=True,
                                 gridspec_kw={'height_ratios': [2.2, 1.3, 1.0]})
        ax = axes[0]
        if data.has('/admittance/state'):
            a = data.topics['/admittance/state']
            t = data.t('/admittance/state')
            ax.plot(t, a['reference'][:, j] * 1e3, color='0.45', ls='--', lw=1.2, label='reference')
            ax.plot(t, (a['reference'][:, j] + a['offset'][:, j]) * 1e3, color='C0', lw=1.2,
                    label='reference + impedance offset')
        elif data.has('/therapy/reference'):
            ax.plot(data.t('/therapy/reference'), data.topics['/therapy/reference']['point'][:, j] * 1e3,
                    color='0.45', ls='--', lw=1.2, label='reference')
        if end is not None:
            ax.plot(end[0], end[1][:, j] * 1e3, color='C3', lw=0.9, label=actual_label)
        # A floating arm drifting with the patient's push is not tracking: shade the stops.
        for a_ in axes:
            _shade_stops(a_, numbers)
        ax.set_ylabel(f'task {AXIS_NAMES[axis]} position (mm)')
        _legend(ax, loc='upper right', fontsize=8)
        ax.grid(True, alpha=0.3)
        ax = axes[1]
        if force is not None:
            ax.plot(force[0], force[1][:, j], color='C2', lw=0.9, label=f'F{axis} (task frame)')
            ax.axhline(0.0, color='0.6', lw=0.6)
            _legend(ax, loc='upper right', fontsize=8)
        else:
            ax.text(0.5, 0.5, 'no force topic in the bag', transform=ax.transAxes, ha='center')
        ax.set_ylabel('force (N)')
        ax.grid(True, alpha=0.3)
        ax = axes[2]
        handles = []
        k_step = _step(timeline[f'stiffness.{axis}'], t_last)
        c_step = _step(timeline[f'damping.{axis}'], t_last)
        if k_step is not None:
            handles += ax.step(*k_step, where='post', color='C4', label=f'K{axis} stiffness (N/m)')
        ax.set_ylabel('K (N/m)')
        ax2 = ax.twinx()
        if c_step is not None:
            handles += ax2.step(*c_step, where='post', color='C1', ls='--', label=f'C{axis} damping (N·s/m)')
        ax2.set_ylabel('C (N·s/m)')
        for ch in changes:
            if ch['parameter'].endswith(f'.{axis}'):
                ax.axvline(ch['t_s'], color='0.5', lw=0.6, ls=':')
        if handles:
            ax.legend(handles=handles, loc='upper left', fontsize=8)
        else:
            ax.text(0.5, 0.5, 'no K/C in the bag (/parameter_events, /admittance/state)',
                    transform=ax.transAxes, ha='center')
        _pad_limits(ax, k_step)
        _pad_limits(ax2, c_step)
        ax.grid(True, alpha=0.3)
        ax.set_xlabel('time (s)')
        fig.suptitle(f'{data.name}: task {AXIS_NAMES[axis]}: position, force, impedance')
        fig.tight_layout()
        fname = f'task_{axis}.png'
        fig.savefig(out_dir / fname, dpi=120)
        plt.close(fig)
        written[fname] = f'task {axis}: reference, reference + offset, {actual_label}; force; K and C'

    fig, axes = plt.subplots(3, 2, figsize=(12, 8.5), sharex=True)
    ctrl = _control_signal(data)
    sat = saturation_flags(data)
    for ax in axes.ravel():
        _shade_stops(ax, numbers)
    for i, joint in enumerate(JOINTS):
        ax = axes[i, 0]
        if data.has('/joint_demand'):
            ax.plot(data.t('/joint_demand'), np.degrees(data.topics['/joint_demand']['position'][:, i]),
                    color='C0', lw=1.1, label='demand')
        if data.has('/joint_states'):
            ax.plot(data.t('/joint_states'), np.degrees(data.topics['/joint_states']['position'][:, i]),
                    color='C3', lw=0.8, label='actual (measured)')
        if data.has('/sim/ground_truth'):
            ax.plot(data.t('/sim/ground_truth'),
                    np.degrees(data.topics['/sim/ground_truth']['position'][:, i]),
                    color='k', lw=0.6, ls=':', label='actual (ground truth)')
        ax.set_ylabel(f'{joint} angle (deg)')
        ax.grid(True, alpha=0.3)
        _legend(ax, loc='upper right', fontsize=7)
        ax = axes[i, 1]
        if ctrl is not None:
            ax.plot(ctrl[0], ctrl[1][:, i], color='C0', lw=0.8, label=ctrl[2])
        if sat is not None and np.any(sat[1][:, i]):
            ts = sat[0][sat[1][:, i]]
            ys = interpolate_at(ctrl[0], ctrl[1][:, i], ts)[:, 0] if ctrl is not None else np.zeros(ts.size)
            ax.plot(ts, ys, 'x', color='C3', ms=3, label='saturated (clamped)')
        elif sat is not None:
            ax.plot([], [], 'x', color='C3', ms=3, label='saturated: never')
        ax.set_ylabel(f'{joint} control (V)')
        ax.grid(True, alpha=0.3)
        if ctrl is not None:
            _legend(ax, loc='upper right', fontsize=7)
    axes[-1, 0].set_xlabel('time (s)')
    axes[-1, 1].set_xlabel('time (s)')
    axes[0, 0].set_title('joint demand and actual angle')
    axes[0, 1].set_title('control signal, saturation marked')
    fig.suptitle(f'{data.name}: joint space')
    fig.tight_layout()
    fig.savefig(out_dir / 'joints.png', dpi=120)
    plt.close(fig)
    written['joints.png'] = 'per joint: demand vs actual angle; control signal with saturation marked'

    fig, ax = plt.subplots(figsize=(7, 6))
    if data.has('/admittance/state'):
        a = data.topics['/admittance/state']
        ax.plot(a['reference'][:, 1] * 1e3, a['reference'][:, 0] * 1e3, color='0.45', ls='--',
                label='reference')
        w = a['reference'] + a['offset']
        ax.plot(w[:, 1] * 1e3, w[:, 0] * 1e3, color='C0', lw=0.9, label='reference + impedance offset')
    if end is not None:
        ax.plot(end[1][:, 1] * 1e3, end[1][:, 0] * 1e3, color='C3', lw=0.8, label=actual_label)
    ax.set_xlabel('task y, reach (mm)')
    ax.set_ylabel('task x, vertical (mm)')
    ax.set_aspect('equal', adjustable='datalim')
    ax.grid(True, alpha=0.3)
    _legend(ax, loc='best', fontsize=8)
    ax.set_title(f'{data.name}: end-point path in the task plane')
    fig.tight_layout()
    fig.savefig(out_dir / 'path.png', dpi=120)
    plt.close(fig)
    written['path.png'] = 'end-point path in the task plane'
    from .movement_report import draw_speed_figure
    written.update(draw_speed_figure(data, numbers, out_dir, model, plt))
    return written


def _legend(ax, **kw):
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**kw)


def _pad_limits(ax, step):
    if step is None:
        return
    lo, hi = float(np.min(step[1])), float(np.max(step[1]))
    pad = max(0.1 * (hi - lo), 0.1 * abs(hi), 1.0)
    ax.set_ylim(lo - pad, hi + pad)


def _control_signal(data):
    if data.has('/valve_state'):
        return data.t('/valve_state'), data.topics['/valve_state']['applied'], 'applied (/valve_state)'
    if data.has('/valve_command'):
        return data.t('/valve_command'), data.topics['/valve_command']['voltage'], 'commanded (/valve_command)'
    if data.has('/servo/state'):
        return data.t('/servo/state'), data.topics['/servo/state']['output'], 'servo output'
    return None


def _shade_stops(ax, numbers):
    """Shade every interval spent in a protective stop on a time axis (s)."""
    for i, st in enumerate(numbers.get('stops', [])):
        ax.axvspan(st['start_s'], st['end_s'], color='C3', alpha=0.12, lw=0,
                   label='protective stop' if i == 0 else None)
