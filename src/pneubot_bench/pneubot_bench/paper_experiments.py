"""Experiments 1-5: the paper's Sections 3-6 on the simulator's batch API (deterministic from the seed).

1. linearising element (Richardson et al. 2005, Section 3, Fig. 4);
2. identification (Section 4, Eq. (1));
3. demand filter H (Section 4, Fig. 7);
4. task space (Section 5, Fig. 9);
5. impedance tests 1-5 (Section 6, Figs. 11-15), the admittance node's rule and the servo.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from pneubot_bench.context import pyplot, save_figure
from pneubot_bench.loops import ImpedanceLoop, TrackingLoop, extend_retract
from pneubot_bench.results import Check, Experiment, Row, fmt
from pneubot_bench.signals import hf_rms, rms

__all__ = ['PAPER', 'IMPEDANCE_TESTS', 'exp_linearising', 'exp_identification', 'exp_demand_filter',
           'exp_task_space', 'exp_impedance']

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
            f'{fmt(wo["overshoot_pct"]["+0.2"])} / {fmt(wo["overshoot_pct"]["-0.2"])}',
            'unequal (Fig. 4)'),
        Row('overshoot +0.2 / -0.2 rad with element (%)',
            f'{fmt(w["overshoot_pct"]["+0.2"])} / {fmt(w["overshoot_pct"]["-0.2"])}',
            'almost equal (Fig. 4)'),
        Row('overshoot difference without element (points)', fmt(wo['overshoot_difference_pts'])),
        Row('overshoot difference with element (points)', fmt(w['overshoot_difference_pts']), '',
            Check('overshoot difference with the element', w['overshoot_difference_pts'], '<=', 2.0, 'points')),
        Row('ISTE +0.2 / -0.2 without element (rad²s²)',
            f'{fmt(wo["iste"]["+0.2"])} / {fmt(wo["iste"]["-0.2"])}'),
        Row('ISTE +0.2 / -0.2 with element, re-tuned (rad²s²)',
            f'{fmt(w["iste"]["+0.2"])} / {fmt(w["iste"]["-0.2"])}', 're-tuned PID performs better'),
    ]
    exp.details.append(
        '| element | tuned kp (V/rad) | ki (V/(rad s)) | kd (V s/rad) | tuning ISTE, noise-free (rad²s²) |\n'
        '|---|---|---|---|---|\n' + '\n'.join(
            f'| {k} | {fmt(data[k]["gains"]["kp"])} | {fmt(data[k]["gains"]["ki"])} | '
            f'{fmt(data[k]["gains"]["kd"])} | {fmt(data[k]["tune_iste"])} |' for k in ('without', 'with')))
    exp.notes.append('Tuning: Nelder-Mead on the ISTE of the +0.2 rad step about the linkage reference angle, '
                     'noise-free sim, bounds kp [0, 0.45] V/rad (the valve range), ki [0, 10], kd [0, 0.1]; '
                     'the steps then run on the shipped sim with potentiometer noise.')
    plt = pyplot()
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
    exp.figures.append(save_figure(bench, fig, 'fig04_linearising.png'))
    return exp


# ---------------------------------------------------------------------------------------- 2 identification

def exp_identification(bench):
    """Experiment 2: joint3 PRBS in closed loop, least-squares ARX (na 2, nb 1, delay 2).

    The settings are config/identify.yaml's ``paper`` entry, the seed the bench's.
    """
    from pneubot_bench.joint_experiments import identify_joint

    exp = Experiment(2, 'Section 4: identification (Eq. (1))')
    s = bench.identify_config.paper
    r = identify_joint('joint3', amplitude_v=s.amplitude_v, duration_s=s.duration_s, seed=bench.seed, na=s.na,
                       nb=s.nb, delay=s.delay, min_hold=s.hold)
    a1, a2 = (float(v) for v in r.model.a)
    b2 = float(r.model.b[0])
    exp.data = {'a1': a1, 'a2': a2, 'b2': b2, 'npe': r.model.npe, 'residual_std_rad': r.model.residual_std,
                'paper': {k: PAPER[k] for k in ('a1', 'a2', 'b2')}, 'prbs_v': s.amplitude_v, 'duration_s': s.duration_s}
    rel_b = abs(b2 - PAPER['b2']) / PAPER['b2'] * 100.0
    exp.rows = [
        Row('a1', f'{a1:.4f}', f'{PAPER["a1"]}', Check('|a1 - paper|', abs(a1 - PAPER['a1']), '<=', 0.03)),
        Row('a2', f'{a2:.4f}', f'{PAPER["a2"]}', Check('|a2 - paper|', abs(a2 - PAPER['a2']), '<=', 0.03)),
        Row('b2 (rad/V)', f'{b2:.4f}', f'{PAPER["b2"]}',
            Check('|b2 - paper| / paper', rel_b, '<=', 10.0, '%')),
    ]
    exp.notes.append(f'PRBS ±{s.amplitude_v:g} V on the linearised input around a weak PI, {s.duration_s:g} s at '
                     f'100 Hz; one-step '
                     f'normalised prediction error {r.model.npe:.3f}.')
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(9, 3.2))
    sel = (r.t >= 5.0) & (r.t <= 8.0)
    ax.plot(r.t[sel], r.theta[sel] * 1e3, label='measured joint3')
    ax.plot(r.t[sel], r.predicted[sel] * 1e3, '--', label='one-step prediction of the fitted model')
    ax.set_xlabel('time (s)')
    ax.set_ylabel('angle (mrad)')
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    ax.set_title(f'joint3 ARX: a1 {a1:.4f}, a2 {a2:.4f}, b2 {b2:.4f} (paper -1.76, 0.76, 0.0845)')
    exp.figures.append(save_figure(bench, fig, 'fig_identification.png'))
    return exp


# ---------------------------------------------------------------------------------------- 3 demand filter

def _design_rise_s(rst_spec, poles, dt_s, step_n=200):
    """Rise time of the designed demand response t0 q^-d B / A_m (model, linear)."""
    from scipy.signal import lfilter

    from pneubot_control.step_metrics import rise_time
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
    from pneubot_bench.joint_experiments import step_response
    from pneubot_control.step_metrics import rise_time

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
                'noise_position_mrad': 1e3 * float(rms(noisy.theta[quiet_sel] - clean.theta[quiet_sel])),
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
            f'{fmt(none["rise_ms"])} / {fmt(h1["rise_ms"])} / {fmt(h2["rise_ms"])}',
            f'the same (design {fmt(design_ms)})'),
        Row('overshoot no H / H1 / H2, no integral (%)',
            f'{fmt(none["overshoot_pct"])} / {fmt(h1["overshoot_pct"])} / {fmt(h2["overshoot_pct"])}', 'the same'),
        Row('control chatter >10 Hz no H / H1 / H2 (mV)',
            f'{fmt(none["chatter_mv"])} / {fmt(h1["chatter_mv"])} / {fmt(h2["chatter_mv"])}', 'almost vanishes'),
        Row('chatter ratio, first-order H', fmt(h1['chatter_ratio']), '',
            Check('control-noise ratio, first-order H', h1['chatter_ratio'], '>=', 3.0)),
        Row('chatter ratio, second-order H', fmt(h2['chatter_ratio']), '',
            Check('control-noise ratio, second-order H', h2['chatter_ratio'], '>=', 10.0)),
        Row('rise-time change, first-order H (%)', fmt(h1['rise_change_pct']), '',
            Check('|rise-time change|, first-order H', abs(h1['rise_change_pct']), '<=', 10.0, '%')),
        Row('rise-time change, second-order H (%)', fmt(h2['rise_change_pct']), '',
            Check('|rise-time change|, second-order H', abs(h2['rise_change_pct']), '<=', 10.0, '%')),
        Row('rise-time change against the design, H1 / H2 (%)',
            f'{fmt(100 * (h1["rise_ms"] - design_ms) / design_ms)} / '
            f'{fmt(100 * (h2["rise_ms"] - design_ms) / design_ms)}', 'design: t0 q^-2 B / A_m'),
        Row('position noise no H / H1 / H2 (mrad RMS)',
            f'{fmt(none["noise_position_mrad"])} / {fmt(h1["noise_position_mrad"])} / '
            f'{fmt(h2["noise_position_mrad"])}', 'almost vanishes'),
    ]
    lines = ['| integral | H | rise (ms) | overshoot (%) | chatter >10 Hz (mV) | ratio | position noise (mrad) '
             '| ratio | rise change (%) | saturated (%) |', '|---|---|---|---|---|---|---|---|---|---|']
    for (integral, label), r in results.items():
        lines.append(f'| {"yes" if integral else "no"} | {label} | {fmt(r["rise_ms"])} | {fmt(r["overshoot_pct"])} '
                     f'| {fmt(r["chatter_mv"])} | {fmt(r["chatter_ratio"])} | {fmt(r["noise_position_mrad"])} '
                     f'| {fmt(r["noise_ratio"])} | {fmt(r["rise_change_pct"])} | {fmt(r["saturated_pct"])} |')
    exp.details.append('\n'.join(lines))
    exp.notes.append(f'Step {STEP_H_RAD} rad on joint3 (t0 · step = 0.115 V: the largest step whose kick fits '
                     f'the ±0.12 V valve range, so the claim "the demand response is unchanged" is tested where '
                     f'the design is linear). Rise time and overshoot from the noise-free run; chatter and '
                     f'position noise from t = {QUIET_AFTER_S} s to the end of the noisy run.')
    exp.notes.append('Without H the controller polynomial R has its root at -1.16 (outside the unit circle): '
                     'on the simulator it chatters between the valve limits even without sensor noise. With '
                     'integral action and the paper\'s poles R also has an unstable root (config/servo.yaml), '
                     'so the integral rows show chatter with every H.')
    plt = pyplot()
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
    exp.figures.append(save_figure(bench, fig, 'fig07_demand_filter.png'))
    return exp


# ---------------------------------------------------------------------------------------- 4 task space

TASK_CONTROLLERS = {
    'PID': dict(controller='pid'),
    'pole placement 0.3±0.05i': dict(controller='pole_placement', pole_re=0.3, pole_im=0.05, antiwindup=False),
    'pole placement 0.2±0.05i, anti-windup': dict(controller='pole_placement', pole_re=FAST_POLES[0],
                                                   pole_im=FAST_POLES[1], antiwindup=True),
}
#: The same controllers, and the integral design of experiment 11, with the inverse-dynamics feed-forward
#: of the trajectory's velocity and acceleration (feedforward.py; pole placement then as error feedback).
FF = ' + inverse dynamics'
MOTION_CONTROLLERS = {
    **{name + FF: dict(over, dynamics_feedforward=True) for name, over in TASK_CONTROLLERS.items()},
    'pole placement 0.5±0.1i, integral (auxiliary pole 0.95), anti-windup' + FF: dict(
        controller='pole_placement', pole_re=0.5, pole_im=0.1, integral=True, antiwindup=True,
        auxiliary_poles=(0.95,), dynamics_feedforward=True),
}
MOTION_FLOOR_MM = 2.0       # the floor on every feed-forward controller's worst error (issue: <= 2 mm)


def model_damping(bench):
    """Per joint, the damping (N·m·s/rad) of the identified model (config/servo.yaml; feedforward.damping_from_arx).

    The joint's velocity term for the feed-forward, from the robot's own identification rather than the
    simulator's true flow damping and friction.
    """
    from pneubot_control.feedforward import damping_from_arx
    cfg = bench.servo_config()
    return tuple(damping_from_arx(cfg.rst[j].a, cfg.rst[j].b, cfg.dt_s, bench.model.torque_per_volt(j))
                 for j in bench.model.joint_names)


def exp_task_space(bench):
    """Experiment 4: the extend-and-retract trajectory with three joint controllers, no patient."""
    from pneubot_sim.batch import run_scenario

    exp = Experiment(4, 'Section 5: task space (Fig. 9)')
    reps = 1 if bench.quick else 3
    t0 = 0.5
    traj, ref_fn = extend_retract(bench, reps, t0)
    duration = t0 + traj.duration_s
    results, runs = {}, {}
    damping = model_damping(bench)
    for name, over in {**TASK_CONTROLLERS, **MOTION_CONTROLLERS}.items():
        if over.get('dynamics_feedforward'):
            over = dict(over, dynamics_damping_nm_s_per_rad=damping)
        loop = TrackingLoop(bench.model, bench.servo_config(**over), ref_fn)
        out = run_scenario(bench.plant(), loop, duration)
        ref = np.array(loop.log_ref)
        err = out['endpoint'] - ref
        sel = out['t'] >= t0
        norm = np.linalg.norm(err[sel], axis=1)
        lim = bench.servo_config().u_limit_v * 0.999
        results[name] = {
            'worst_mm': 1e3 * float(norm.max()), 'rms_mm': 1e3 * float(rms(norm)),
            'worst_x_mm': 1e3 * float(np.abs(err[sel, 0]).max()), 'worst_y_mm': 1e3 * float(np.abs(err[sel, 1]).max()),
            'saturated_pct': 100.0 * float(np.mean(np.any(np.abs(out['u'][sel][:, 1:]) >= lim, axis=1))),
            'rtf': duration / out['wall_s'],
        }
        runs[name] = (out, ref)
    best = min(TASK_CONTROLLERS, key=lambda n: results[n]['worst_mm'])
    worst_ff = max(MOTION_CONTROLLERS, key=lambda n: results[n]['worst_mm'])
    exp.data = {'repetitions': reps, 'results': results, 'best': best, 'model_damping_nm_s_per_rad': damping}
    for name, r in results.items():
        exp.rows.append(Row(f'{name}: worst / RMS error (mm), saturated (%)',
                            f'{fmt(r["worst_mm"])} / {fmt(r["rms_mm"])}, {fmt(r["saturated_pct"])}',
                            f'worst about {PAPER["task_worst_mm"]:g} mm'))
    exp.rows.append(Row(f'best controller worst error (mm): {best}', fmt(results[best]['worst_mm']),
                        f'{PAPER["task_worst_mm"]:g}',
                        Check('worst task-space error, best controller', results[best]['worst_mm'], '<=', 5.0,
                              'mm')))
    exp.rows.append(Row(f'with the inverse-dynamics feed-forward, the largest worst error (mm): {worst_ff}',
                        fmt(results[worst_ff]['worst_mm']), f'{PAPER["task_worst_mm"]:g}',
                        Check('worst task-space error, every controller with the inverse-dynamics feed-forward',
                              results[worst_ff]['worst_mm'], '<=', MOTION_FLOOR_MM, 'mm')))
    exp.details.append('| controller | worst (mm) | RMS (mm) | worst x (mm) | worst y (mm) | saturated (%) |\n'
                       '|---|---|---|---|---|---|\n' + '\n'.join(
                           f'| {n} | {fmt(r["worst_mm"])} | {fmt(r["rms_mm"])} | {fmt(r["worst_x_mm"])} | '
                           f'{fmt(r["worst_y_mm"])} | {fmt(r["saturated_pct"])} |' for n, r in results.items()))
    exp.notes.append(f'{reps} cycle(s) of the common trajectory from the home end-point (-0.10, 0.45) m, no '
                     'patient force; error = ground-truth end-point minus reference (Euclidean); saturated = '
                     'share of samples with joint2 or joint3 at the ±0.12 V valve limit. Integral action off '
                     '(config/servo.yaml) but in the last row; the PID has its shipped small integral gain.')
    exp.notes.append('"+ inverse dynamics": the servo adds the torque of the trajectory\'s joint velocity and '
                     'acceleration (pinocchio RNEA of the robot model, plus a viscous damping per joint, '
                     f'{", ".join(f"{d:.1f}" for d in damping)} N·m·s/rad, from the identified joint models of '
                     'config/servo.yaml: feedforward.damping_from_arx), through the torque per volt and the '
                     'linearising element, to its gravity feed-forward; pole placement then runs as error '
                     'feedback, T = S (rst.py), so that the feedback does not push the demand a second time.')
    plt = pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    out_b, ref_b = runs[best]
    t = out_b['t']
    for i, axis in enumerate(('x (vertical)', 'y (reach)')):
        axes[i].plot(t, ref_b[:, i] * 1e3, 'k--', lw=1.0, label='reference')
        for name, (out, _) in runs.items():
            axes[i].plot(out['t'], out['endpoint'][:, i] * 1e3, ':' if FF in name else '-', lw=0.8, label=name)
        axes[i].set_ylabel(f'task {axis} (mm)')
    for name, (out, ref) in runs.items():
        axes[2].plot(out['t'], np.linalg.norm(out['endpoint'] - ref, axis=1) * 1e3, ':' if FF in name else '-',
                     lw=0.8, label=name)
    axes[2].set_ylabel('|error| (mm)')
    axes[2].set_xlabel('time (s)')
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc='upper right')
    axes[0].set_title('extend and retract 0.20 m in y: reference and actual end-point')
    exp.figures.append(save_figure(bench, fig, 'fig09_task_space.png'))
    return exp


# ---------------------------------------------------------------------------------------- 5 impedance

def _impedance_run(bench, stiffness, damping, amplitude_n, crosstalk, moving, reps, servo_config, force_model=None):
    from pneubot_admittance.impedance import AxisImpedance, ImpedanceFilter
    from pneubot_sim.batch import run_scenario
    from pneubot_sim.patient import Patient, PatientConfig

    traj, ref_fn = extend_retract(bench, reps, T_TARE_S)
    hold = np.asarray(bench.model.home_xy, dtype=float)
    plant = bench.plant({'crosstalk_enabled': bool(crosstalk)})
    loop = ImpedanceLoop(bench.model, servo_config, stiffness, damping, plant.dt_control,
                         ref_fn if moving else (lambda t: hold), T_TARE_S, bench.mapping, force_model)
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
    rms_err, rms_off = rms(err[sel]), rms(off[sel])
    return {
        'rms_mm': (1e3 * rms_err).tolist(), 'worst_mm': (1e3 * np.abs(err[sel]).max(axis=0)).tolist(),
        'offset_rms_mm': (1e3 * rms_off).tolist(), 'fidelity': (rms_err / np.maximum(rms_off, 1e-12)).tolist(),
        'offset_vs_ideal': (rms(off[sel] - off_true[sel]) / np.maximum(rms(off_true[sel]), 1e-12)).tolist(),
        'tared': bool(loop.tare.ok) if loop.tare is not None else False,
        'sim_s': duration, 'wall_s': out['wall_s'],
    }, (out, ref, off)


def _xt_label(crosstalk):
    return 'calibrated' if crosstalk == 'calibrated' else ('on' if crosstalk else 'off')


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
    # The force calibration procedure on the same plant (./pneubot calibrate force --loads --sim), its
    # handle as config/sim.yaml has it; the calibrated runs give its model to the admittance.
    from pneubot_bench.calibrate_sim import run as calibrate
    cal, _truth, cal_check = calibrate(seed=bench.seed + 1, handle_mass_kg=0.0, say=lambda _s: None)
    for test, (k, c, amp) in IMPEDANCE_TESTS.items():
        for crosstalk in (False, True, 'calibrated'):
            for moving in (False, True):
                r, tr = _impedance_run(bench, k, c, amp, bool(crosstalk), moving, reps, servo_cfg,
                                       cal.model if crosstalk == 'calibrated' else None)
                results[(test, crosstalk, moving)] = r
                sim_s += r['sim_s']
                wall_s += r['wall_s']
                if crosstalk is True and moving:
                    traces[test] = tr
    exp.data = {'repetitions': reps, 'servo': 'pole placement 0.3±0.05i, first-order H at 6 Hz (the paper\'s), '
                                            'feed-forward',
                'batch_rtf': sim_s / wall_s,
                'calibration': {'worst_entry_pct': cal_check['worst_entry_pct'],
                                'crosstalk': cal.crosstalk.tolist()},
                'results': {f'test{t} crosstalk {_xt_label(x)} {"moving" if m else "held"}': v
                            for (t, x, m), v in results.items()}}
    fid_held = max(max(results[(t, False, False)]['fidelity']) for t in IMPEDANCE_TESTS)
    worst_moving = max(max(results[(t, False, True)]['worst_mm']) for t in IMPEDANCE_TESTS)
    for test in IMPEDANCE_TESTS:
        h, m = results[(test, False, False)], results[(test, False, True)]
        hx, mx = results[(test, True, False)], results[(test, True, True)]
        exp.rows.append(Row(
            f'test {test}: fidelity x / y, held, cross-talk off / on',
            f'{fmt(h["fidelity"][0])} / {fmt(h["fidelity"][1])}; {fmt(hx["fidelity"][0])} / '
            f'{fmt(hx["fidelity"][1])}', '≈0.09 (joint loop alone)'))
        exp.rows.append(Row(
            f'test {test}: worst error x / y, moving, cross-talk off / on (mm)',
            f'{fmt(m["worst_mm"][0])} / {fmt(m["worst_mm"][1])}; {fmt(mx["worst_mm"][0])} / '
            f'{fmt(mx["worst_mm"][1])}'))
    ratios = [results[(t, 'calibrated', m)]['offset_vs_ideal'][a]
              / max(results[(t, False, m)]['offset_vs_ideal'][a], 1e-12)
              for t in IMPEDANCE_TESTS for m in (False, True) for a in (0, 1)]
    worst_on = max(max(results[(t, True, m)]['offset_vs_ideal']) for t in IMPEDANCE_TESTS for m in (False, True))
    worst_cal = max(max(results[(t, 'calibrated', m)]['offset_vs_ideal'])
                    for t in IMPEDANCE_TESTS for m in (False, True))
    exp.rows.append(Row('offset vs ideal sensor, worst of tests 1-5 held and moving: cross-talk on / calibrated',
                        f'{fmt(worst_on)} / {fmt(worst_cal)}', ''))
    exp.rows.append(Row('calibrated / cross-talk off, offset vs ideal sensor, worst test, reference and axis',
                        fmt(max(ratios)), '',
                        Check('offset vs ideal sensor after calibration, times the cross-talk-off figure of the '
                              'same test', max(ratios), '<=', 1.2)))
    exp.rows.append(Row('worst fidelity, tests 1-5, held, cross-talk off', fmt(fid_held), '',
                        Check('impedance fidelity, held reference, cross-talk off', fid_held, '<=', 0.20)))
    exp.rows.append(Row('worst error, tests 1-5, moving, cross-talk off (mm)', fmt(worst_moving), '',
                        Check('worst error against reference + offset, moving, cross-talk off', worst_moving,
                              '<=', 10.0, 'mm')))
    lines = ['| test | K, C, ±F | cross-talk | reference | RMS x / y (mm) | worst x / y (mm) | offset RMS x / y (mm) '
             '| fidelity x / y | offset vs ideal sensor x / y |', '|---|---|---|---|---|---|---|---|---|']
    for (test, crosstalk, moving), r in results.items():
        k, c, amp = IMPEDANCE_TESTS[test]
        lines.append(
            f'| {test} | {k:g}, {c:g}, {amp:g} N | {_xt_label(crosstalk)} | {"moving" if moving else "held"} '
            f'| {fmt(r["rms_mm"][0])} / {fmt(r["rms_mm"][1])} | {fmt(r["worst_mm"][0])} / {fmt(r["worst_mm"][1])} '
            f'| {fmt(r["offset_rms_mm"][0])} / {fmt(r["offset_rms_mm"][1])} '
            f'| {fmt(r["fidelity"][0])} / {fmt(r["fidelity"][1])} '
            f'| {fmt(r["offset_vs_ideal"][0])} / {fmt(r["offset_vs_ideal"][1])} |')
    exp.details.append('\n'.join(lines))
    exp.notes.append(f'{reps} cycle(s) of the common trajectory (or the reference held at home), the patient '
                     f'pushing Fx = A sin(2π·{PUSH_HZ:g}t), Fy = A cos(2π·{PUSH_HZ:g}t) from t = {T_TARE_S} s '
                     f'(1 s fade-in) after a {T_TARE_S} s tare; numbers from 1 s after the push starts. Actual = '
                     'the plant\'s ground-truth end-point; offset = what the filter computed from the force it '
                     'received; "offset vs ideal sensor" = RMS(offset - offset from the true force) / RMS of the '
                     'latter: the cross-talk\'s (and noise\'s) share.')
    exp.notes.append('"calibrated": cross-talk on, the admittance given the force calibration that '
                     './pneubot calibrate force --loads --sim fits on this plant (worst entry error against the '
                     f'simulator\'s sensor model {cal_check["worst_entry_pct"]:.3f} %): the floor asks its "offset '
                     'vs ideal sensor" within 1.2 times the cross-talk-off figure of the same test, reference and '
                     'axis.')
    exp.notes.append('Cross-talk does not enter the error against reference + offset directly (the offset is '
                     'computed from the corrupted force): it changes the offset itself, and the feed-forward '
                     'then opposes a wrong torque. Its effect on the rendered impedance is the last column.')
    plt = pyplot()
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
        exp.figures.append(save_figure(bench, fig, f'fig{10 + test}_impedance_test{test}.png'))
    return exp
