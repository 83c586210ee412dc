"""Experiment 11: the paper's tracking and impedance scenarios on plants that differ from the model.

The grid, the supervised loop and the verdicts: :mod:`pneubot_bench.mismatch_grid`; the method:
docs/method.md, "A plant that differs from its model".
"""
from __future__ import annotations

import numpy as np

from pneubot_bench.context import pyplot, save_figure
from pneubot_bench.loops import ImpedanceLoop, TrackingLoop, extend_retract
from pneubot_bench.mismatch_grid import (ARM_NOMINAL_KG, DIVERGED_MM, PERSISTENT_SATURATION_S, SATURATED_SHARE,
                                         mismatch_grid, run_supervised, tracking_figures)
from pneubot_bench.paper_experiments import IMPEDANCE_TESTS, PUSH_HZ, T_TARE_S, TASK_CONTROLLERS
from pneubot_bench.results import Check, Experiment, Row, fmt
from pneubot_bench.signals import rms

__all__ = ['MISMATCH_CONTROLLERS', 'INTEGRAL', 'ADAPTIVE', 'AUXILIARY_POLE', 'WORST_FLOOR_MM',
           'ADAPTIVE_RATIO', 'T0_S', 'servo_config', 'tracking_run', 'impedance_run', 'exp_mismatch']

#: The integral design's auxiliary observer pole (rst.py): the integrator's closed-loop pole, slow
#: enough that the loop stands two more samples of delay (docs/method.md).
AUXILIARY_POLE = 0.95
INTEGRAL = f'pole placement 0.5±0.1i, integral (auxiliary pole {AUXILIARY_POLE:g}), anti-windup'
ADAPTIVE = 'self-tuning pole placement 0.5±0.1i, integral'
_INTEGRAL_CFG = dict(controller='pole_placement', pole_re=0.5, pole_im=0.1, integral=True, antiwindup=True,
                     auxiliary_poles=(AUXILIARY_POLE,))
#: PID and the paper's pole placement as experiment 4 runs them; the integral design at the shipped
#: poles of config/servo.yaml (0.5 ± 0.1i) with integral action, anti-windup and the auxiliary pole;
#: the same design self-tuning on every joint (``adaptive``, selftune.py's defaults).
MISMATCH_CONTROLLERS = {
    'PID': TASK_CONTROLLERS['PID'],
    'pole placement 0.3±0.05i': TASK_CONTROLLERS['pole placement 0.3±0.05i'],
    INTEGRAL: _INTEGRAL_CFG,
    ADAPTIVE: dict(_INTEGRAL_CFG, adaptive=True),
}
WORST_FLOOR_MM = 10.0       # the floor on the worst tracking error anywhere on the grid
ADAPTIVE_RATIO = 1.5        # self-tuning: worst on the grid within this times its matched figure
T0_S = 0.5                  # s, the trajectory starts here (as in experiment 4)
IMPEDANCE_TEST = 1          # the held impedance test of each plant: K 50 N/m, C 50 N.s/m, ±8 N
AMPLITUDE_M, MOVE_S, DWELL_S = 0.20, 4.0, 1.0   # extend_retract's moves (loops.py)


def _moves(bench, reps):
    """(t_end_s, y_target_m, direction) of each move of ``reps`` cycles of extend_retract."""
    y0 = float(bench.model.home_xy[1])
    cycle = 2 * (MOVE_S + DWELL_S)
    out = []
    for r in range(reps):
        start = T0_S + r * cycle
        out += [(start + MOVE_S, y0 + AMPLITUDE_M, 1.0), (start + 2 * MOVE_S + DWELL_S, y0, -1.0)]
    return out


def servo_config(bench, controller):
    """ServoConfig of one of MISMATCH_CONTROLLERS (``adaptive``: every joint's RstSpec self-tunes)."""
    from dataclasses import replace
    over = dict(MISMATCH_CONTROLLERS[controller])
    adaptive = over.pop('adaptive', False)
    cfg = bench.servo_config(**over)
    if adaptive:
        cfg = replace(cfg, rst={j: replace(spec, adaptive=True) for j, spec in cfg.rst.items()})
    return cfg


def tracking_run(bench, combination, controller, reps):
    """The extend-and-retract trajectory on ``combination``'s plant, supervised: tracking_figures' dict."""
    cfg = servo_config(bench, controller)
    traj, ref_fn = extend_retract(bench, reps, T0_S)
    loop = TrackingLoop(bench.model, cfg, ref_fn)
    out = run_supervised(bench.model, bench.plant(combination.overrides()), loop, T0_S + traj.duration_s)
    figures = tracking_figures(out, np.array(loop.log_ref), T0_S, cfg.u_limit_v, _moves(bench, reps))
    tuners = [c for c in loop.servo._controllers if hasattr(c, 'redesigns')]
    if tuners:          # self-tuning: designs swapped in, and the redesigns refused by the safeguards
        figures['redesigns'] = int(sum(c.redesigns for c in tuners))
        figures['refusals'] = int(sum(sum(c.refusals.values()) for c in tuners))
    return figures


def impedance_run(bench, combination, controller):
    """Impedance test 1 with the reference held at home, cross-talk off, on ``combination``'s plant.

    Fidelity as experiment 5: RMS(actual - (reference + offset)) / RMS(offset), the worse axis,
    from 1 s after the push starts. Also whether the run was stopped (and why) or diverged.
    """
    from pneubot_sim.patient import Patient, PatientConfig
    k, c, amp = IMPEDANCE_TESTS[IMPEDANCE_TEST]
    cfg = servo_config(bench, controller)
    plant = bench.plant({**combination.overrides(), 'crosstalk_enabled': False})
    hold = np.asarray(bench.model.home_xy, dtype=float)
    loop = ImpedanceLoop(bench.model, cfg, k, c, plant.dt_control, lambda t: hold, T_TARE_S, bench.mapping)
    patient = Patient(PatientConfig(kind='circle', amplitude_n=amp, frequency_hz=PUSH_HZ, start_s=T_TARE_S,
                                    ramp_s=1.0))
    out = run_supervised(bench.model, plant, loop, T_TARE_S + 2 * (MOVE_S + DWELL_S), patient)
    ref, off = np.array(loop.log['ref']), np.array(loop.log['offset'])
    err = out['endpoint'] - (ref + off)
    sel = out['t'] >= T_TARE_S + 1.0
    worst = 1e3 * float(np.max(np.abs(err[sel]))) if np.all(np.isfinite(err[sel])) else float('inf')
    fidelity = float(np.max(rms(err[sel]) / np.maximum(rms(off[sel]), 1e-12)))
    return {'fidelity': fidelity, 'worst_mm': worst, 'diverged': not worst <= DIVERGED_MM,
            'stopped': out['stop_s'] is not None, 'stop_reason': out['stop_reason'] or ''}


def _integral_radius(bench):
    """Per joint and design (auxiliary pole or none): the integral design's linear closed-loop radius
    (all roots and the oscillating ones) nominal, +1 and +2 samples, valve x0.8 / x1.2 with +1, and its
    modulus and delay margins (rst.stability_margins)."""
    from pneubot_control.rst import closed_loop_radius, design_rst, stability_margins
    cfg = servo_config(bench, INTEGRAL)
    out = {}
    for label, aux in (('auxiliary pole', tuple(cfg.auxiliary_poles)), ('none', ())):
        for j in bench.model.joint_names:
            spec = cfg.rst[j]
            design = design_rst(list(spec.a), list(spec.b), int(spec.delay),
                                [complex(cfg.pole_re, cfg.pole_im), complex(cfg.pole_re, -cfg.pole_im)], cfg.dt_s,
                                demand_filter_hz=cfg.demand_filter_hz, demand_filter_order=cfg.demand_filter_order,
                                integral=True, auxiliary_poles=aux)
            modulus, delay = stability_margins(design)
            out[f'{j} | {label}'] = {
                'nominal': closed_loop_radius(design), 'delay +1': closed_loop_radius(design, 1),
                'delay +2': closed_loop_radius(design, 2),
                'oscillating +1': closed_loop_radius(design, 1, oscillatory=True),
                'valve x0.8 +1': closed_loop_radius(design, 1, 0.8),
                'valve x1.2 +1': closed_loop_radius(design, 1, 1.2),
                'modulus_margin': modulus, 'delay_margin_samples': delay}
    return out


def exp_mismatch(bench):
    """Experiment 11: robustness to a mismatched plant, tracking and held impedance on a fixed grid.

    Each plant of :func:`~pneubot_bench.mismatch_grid.mismatch_grid` (10 quick, 28 full) runs the
    extend-and-retract trajectory (1 cycle quick, 3 full) and impedance test 1 held, with each of
    MISMATCH_CONTROLLERS, the safety supervisor deciding every valve output.
    """
    exp = Experiment(11, 'robustness to a mismatched plant (grid)')
    reps = 1 if bench.quick else 3
    grid = mismatch_grid(bench.quick)
    results = {}
    for comb in grid:
        for name in MISMATCH_CONTROLLERS:
            r = tracking_run(bench, comb, name, reps)
            r['impedance'] = impedance_run(bench, comb, name)
            results[(comb.name, name)] = r
    radius = _integral_radius(bench)
    exp.data = {'repetitions': reps, 'arm_nominal_kg': ARM_NOMINAL_KG,
                'grid': [{'name': c.name, 'label': c.label, **c.overrides()} for c in grid],
                'results': {f'{c} | {n}': v for (c, n), v in results.items()}, 'integral_radius': radius}
    labels = {c.name: c.label for c in grid}
    for name in MISMATCH_CONTROLLERS:
        rs = {c.name: results[(c.name, name)] for c in grid}
        worst_at = max(rs, key=lambda c: rs[c]['worst_mm'])
        over_at = max(rs, key=lambda c: rs[c]['overshoot_mm'])
        fid_at = max(rs, key=lambda c: rs[c]['impedance']['fidelity'])
        unstable = [c for c in rs if rs[c]['unstable'] or rs[c]['impedance']['diverged']]   # either scenario
        stopped = [c for c in rs if rs[c]['stopped'] or rs[c]['impedance']['stopped']]
        worst = rs[worst_at]['worst_mm']
        exp.rows.append(Row(f'{name}: worst tracking error on the grid (mm), at; matched plant',
                            f'{fmt(worst)} at {labels[worst_at]}; matched {fmt(rs["matched"]["worst_mm"])}',
                            'matched = experiment 4'))
        exp.rows.append(Row(f'{name}: largest overshoot (mm), at; worst held impedance fidelity, at',
                            f'{fmt(rs[over_at]["overshoot_mm"])} at {labels[over_at]}; '
                            f'{fmt(rs[fid_at]["impedance"]["fidelity"])} at {labels[fid_at]}'))
        flags = (f'{len(unstable)} / {len(stopped)} of {len(grid)}'
                 + (f': unstable {", ".join(labels[c] for c in unstable)}' if unstable else '')
                 + (f'; stopped {", ".join(labels[c] for c in stopped)}' if stopped else ''))
        if name == ADAPTIVE:
            matched = rs['matched']['worst_mm']
            exp.rows.append(Row(f'{name}: plants with an unstable / stopped run', flags))
            exp.rows.append(Row(f'{name}: redesigns swapped in / refused, all plants (tracking)',
                                f'{sum(r.get("redesigns", 0) for r in rs.values())} / '
                                f'{sum(r.get("refusals", 0) for r in rs.values())}',
                                'none while the excitation safeguard holds the estimate'))
            exp.rows.append(Row(f'{name}: worst tracking error on the grid / on the matched plant',
                                fmt(worst / matched), f'{fmt(worst)} / {fmt(matched)} mm',
                                Check('mismatch grid: self-tuning worst error over its matched-plant figure',
                                      worst / matched, '<=', ADAPTIVE_RATIO, 'x')))
            continue
        if name != INTEGRAL:
            exp.rows.append(Row(f'{name}: plants with an unstable / stopped run', flags))
            continue
        exp.rows.append(Row(f'{name}: plants with an unstable run', flags, '',
                            Check('mismatch grid: plants with an unstable run, integral pole placement',
                                  len(unstable), '<=', 0, 'plants')))
        exp.rows.append(Row(f'{name}: plants with a protective stop', str(len(stopped)), '',
                            Check('mismatch grid: plants with a protective stop, integral pole placement',
                                  len(stopped), '<=', 0, 'plants')))
        exp.rows.append(Row(f'{name}: worst tracking error on the grid (mm)', fmt(worst), '',
                            Check('mismatch grid: worst tracking error, integral pole placement', worst, '<=',
                                  WORST_FLOOR_MM, 'mm')))
    exp.rows.append(Row(f'integral design, auxiliary pole {AUXILIARY_POLE:g} / none: oscillating closed-loop '
                        'radius with +1 sample delay, per joint',
                        ', '.join(f'{j} {fmt(radius[f"{j} | auxiliary pole"]["oscillating +1"])} / '
                                  f'{fmt(radius[f"{j} | none"]["oscillating +1"])}' for j in bench.model.joint_names),
                        '< 1 is stable'))
    short = {'PID': 'PID', 'pole placement 0.3±0.05i': 'PP', INTEGRAL: 'PP+I', ADAPTIVE: 'PP+I ST'}
    head = ' | '.join(f'{short[n]} worst / overshoot (mm), fidelity' for n in MISMATCH_CONTROLLERS)
    lines = [f'| plant | factors | {head} | unstable or stopped |', '|---|---|' + '---|' * (len(short) + 1)]
    for comb in grid:
        cells, flags = [], []
        for name in MISMATCH_CONTROLLERS:
            r = results[(comb.name, name)]
            cells.append(f'{fmt(r["worst_mm"])} / {fmt(r["overshoot_mm"])}, {fmt(r["impedance"]["fidelity"])}')
            why = [r['why']] if r['unstable'] else []
            why += ['impedance diverged'] if r['impedance']['diverged'] else []
            why += [f'stop: {s}' for s in (r['stop_reason'], r['impedance']['stop_reason']) if s]
            if why:
                flags.append(f'{short[name]}: {"; ".join(why)}')
        lines.append(f'| {comb.name} | {comb.label} | ' + ' | '.join(cells) + f' | {"; ".join(flags) or "-"} |')
    exp.details.append('\n'.join(lines))
    exp.details.append(
        'Linear closed loop of the integral design (largest |root| of A R + g q^-(d+e) B S on the identified joint '
        'model, above 1 unstable before any saturation; "oscillating": the complex roots only), and its modulus '
        'and delay margins on the model (rst.stability_margins):\n\n'
        '| joint, auxiliary pole | nominal | +1 sample | +1, oscillating | +2 samples | valve x0.8, +1 '
        '| valve x1.2, +1 | modulus margin | delay margin (samples) |\n|---|---|---|---|---|---|---|---|---|\n'
        + '\n'.join(f'| {k} | {fmt(r["nominal"])} | {fmt(r["delay +1"])} | {fmt(r["oscillating +1"])} | '
                    f'{fmt(r["delay +2"])} | {fmt(r["valve x0.8 +1"])} | {fmt(r["valve x1.2 +1"])} | '
                    f'{fmt(r["modulus_margin"])} | {fmt(r["delay_margin_samples"])} |' for k, r in radius.items()))
    exp.notes.append(
        f'Factors: m = every link body\'s mass and inertia (link, counterweight and parts fixed to it), a = the '
        f'patient\'s arm, a point mass of {ARM_NOMINAL_KG:g} kg at the handle that no controller models (every '
        f'plant but "matched" carries it), f = seal friction, v = valve pressure gain, d = extra samples of '
        f'transport delay, n = potentiometer noise; unlisted factors nominal. Grid: matched (experiment 4\'s '
        f'plant), nominal (+ the arm), ' + ('' if bench.quick else 'each factor alone at its two levels, ')
        + f'and the corners of a two-level fractional factorial ({8 if bench.quick else 16}); fixed, the noise '
        'seeded by --seed.')
    exp.notes.append(
        f'{reps} cycle(s) of the extend-and-retract trajectory from t = {T0_S} s, and impedance test '
        f'{IMPEDANCE_TEST} (K, C, ±F = {", ".join(f"{v:g}" for v in IMPEDANCE_TESTS[IMPEDANCE_TEST])}) with the '
        'reference held, cross-talk off; each controller its own servo (config/servo.yaml otherwise). The safety '
        'supervisor of config/safety.yaml decides every valve output, as the sim node does. Overshoot: how far '
        'the end-point passes a move\'s target in y in the second after the move. Unstable: an error over '
        f'{DIVERGED_MM:g} mm, or joint2/3 at the valve limit for {PERSISTENT_SATURATION_S:g} s without a break '
        f'or in more than {100 * SATURATED_SHARE:g} % of the samples.')
    exp.notes.append(
        f'The integral design carries one auxiliary observer pole at {AUXILIARY_POLE:g} (rst.design_rst): the '
        'demand response is unchanged, the integrator\'s closed-loop pole is slow, and the loop stands two extra '
        'samples of delay on the identified models (the radius table; without it one extra sample nearly undamps '
        f'joint2 and every d1 plant diverged). Self-tuning: the same design with adaptive on every joint '
        f'(selftune.py, its default safeguards), its floor: worst error on the grid within {ADAPTIVE_RATIO:g} times '
        'its own matched-plant figure.')
    _figure(bench, exp, grid, results)
    return exp


def _flagged(r):
    """Whether a plant's tracking or impedance run went unstable or was stopped."""
    return r['unstable'] or r['stopped'] or r['impedance']['diverged'] or r['impedance']['stopped']


def _figure(bench, exp, grid, results):
    from matplotlib.ticker import ScalarFormatter
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(11, 4.2))
    x = np.arange(len(grid))
    for i, name in enumerate(MISMATCH_CONTROLLERS):
        worst = np.array([min(results[(c.name, name)]['worst_mm'], 1e3) for c in grid])
        bad = np.array([_flagged(results[(c.name, name)]) for c in grid])
        shift = (i - 0.5 * (len(MISMATCH_CONTROLLERS) - 1)) * 0.18
        line = ax.plot(x + shift, worst, 'o', ms=5, label=name)[0]
        if np.any(bad):
            ax.plot(x[bad] + shift, worst[bad], 'x', ms=10, color=line.get_color(), mew=2)
    ax.axhline(WORST_FLOOR_MM, color='k', ls='--', lw=0.8, label=f'floor {WORST_FLOOR_MM:g} mm (integral)')
    ax.set_yscale('log')
    ax.yaxis.set_major_formatter(ScalarFormatter())
    ax.set_xticks(x)
    ax.set_xticklabels([c.label for c in grid], rotation=60, ha='right', fontsize=7)
    ax.set_ylabel('worst tracking error (mm)')
    ax.set_title('extend and retract on mismatched plants: worst error per plant (x: unstable or stopped)')
    ax.grid(True, alpha=0.3, which='both')
    ax.legend(fontsize=7, loc='upper left')
    exp.figures.append(save_figure(bench, fig, 'fig_mismatch_grid.png'))
