"""The session report's numbers, from a :class:`~pneubot_session.report_data.SessionData` (no ROS).

:func:`compute_numbers` gives a JSON-ready dict: tracking against reference +
impedance offset, the task force, saturation, safety events and protective stops,
impedance changes, loop timing, the patient's numbers (:mod:`pneubot_session.metrics`)
and the movement quality (:mod:`pneubot_session.movement_report`). Each group is
present only when the topics it needs are; ``numbers['unavailable']`` says why not.

The actual end-point (:func:`end_point`) is the forward kinematics (``RobotModel.fk``)
of the simulator's noise-free ``/sim/ground_truth`` when the bag has it, else the
measured end-point of ``/admittance/state``, else the forward kinematics of
``/joint_states``; the numbers say which.

Reference: Richardson et al., Control Engineering Practice 13 (2005) 291-303,
Figs. 11-15 and Section 6 (the impedance tests).

Example
-------
>>> numbers = compute_numbers(load_session('sessions/demo/bag'))     # doctest: +SKIP
>>> numbers['tracking']['rms_error_mm']                                # doctest: +SKIP
{'x': 2.0, 'y': 3.0}
"""
from __future__ import annotations

import numpy as np

from . import metrics
from .bags import error_line, seconds_since
from .report_data import AXES, JOINTS, session_duration_s

__all__ = [
    'ADMITTANCE_NODE',
    'IMPEDANCE_NAMES',
    'SMOOTHNESS_WINDOW_S',
    'VELOCITY_WINDOW_S',
    'load_model',
    'interpolate_at',
    'unique_times',
    'end_point',
    'task_force',
    'saturation_flags',
    'impedance_timeline',
    'stop_intervals',
    'compute_numbers',
]

ADMITTANCE_NODE = '/pneubot_admittance'
IMPEDANCE_NAMES = tuple(f'{q}.{a}' for q in ('stiffness', 'damping', 'mass') for a in AXES)
SMOOTHNESS_WINDOW_S = 0.3      # s, Savitzky-Golay window of the jerk: about 6 Hz low-pass at 100 Hz
VELOCITY_WINDOW_S = 0.1        # s, Savitzky-Golay window of the velocity in the work integral
_STATE_NAMES = {0: 'NOT_STARTED', 1: 'OK', 2: 'PROTECTIVE_STOP'}


def load_model():
    """``(RobotModel, None)``, or ``(None, why)`` when it cannot be loaded (the measured end-point is used)."""
    try:
        from pneubot_description.model import RobotModel
        return RobotModel.load(), None
    except Exception as err:  # noqa: BLE001 - no model: the measured end-point is used
        return None, f'robot model not loaded ({error_line(err)})'


def _fk_series(model, q):
    return np.array([model.fk(row) for row in q])


def _finite_rows(*arrays):
    ok = np.ones(len(arrays[0]), dtype=bool)
    for a in arrays:
        a = np.asarray(a, dtype=float)
        ok &= np.all(np.isfinite(a.reshape(len(a), -1)), axis=1)
    return ok


def unique_times(t, *arrays):
    """Drop samples whose time repeats (a re-sent stamp) so the derivatives are defined."""
    keep = np.r_[True, np.diff(t) > 0]
    return (t[keep], *(a[keep] for a in arrays))


def end_point(data, model):
    """``(t, actual (n, 2) m, source text)`` of the end-point, or None (computed once per session)."""
    if 'end_point' not in data.cache:
        data.cache['end_point'] = _compute_end_point(data, model)
    return data.cache['end_point']


def _compute_end_point(data, model):
    gt = data.topics.get('/sim/ground_truth') if data.has('/sim/ground_truth') else None
    if gt is not None and model is not None:
        ok = _finite_rows(gt['position'])
        if np.count_nonzero(ok) >= 2:
            return (data.t('/sim/ground_truth')[ok], _fk_series(model, gt['position'][ok]),
                    'the forward kinematics (RobotModel.fk) of /sim/ground_truth (noise-free, simulator)')
    if data.has('/admittance/state'):
        return (data.t('/admittance/state'), data.topics['/admittance/state']['measured'],
                'the measured end-point of /admittance/state (forward kinematics of the measured, '
                'noisy joint angles)')
    js = data.topics.get('/joint_states') if data.has('/joint_states') else None
    if js is not None and model is not None:
        ok = _finite_rows(js['position'])
        if np.count_nonzero(ok) >= 2:
            return (data.t('/joint_states')[ok], _fk_series(model, js['position'][ok]),
                    'the forward kinematics of /joint_states (measured, noisy)')
    return None


def interpolate_at(t_src, values, t):
    """``values`` (n,) or (n, k) sampled at ``t_src`` (s), linearly interpolated at ``t``: (m, k)."""
    values = np.asarray(values, dtype=float)
    values = values[:, None] if values.ndim == 1 else values
    return np.column_stack([np.interp(t, t_src, values[:, j]) for j in range(values.shape[1])])


def impedance_timeline(data):
    """``{name: [(t_s, value, how)]}`` of K, C, M of the admittance node, and the event list."""
    timeline = {n: [] for n in IMPEDANCE_NAMES}
    events = []
    start = 0.0
    if data.has('/admittance/state'):
        a = data.topics['/admittance/state']
        start = float(data.t('/admittance/state')[0])
        for q in ('stiffness', 'damping', 'mass'):
            for j, axis in enumerate(AXES):
                timeline[f'{q}.{axis}'].append((start, float(a[q][0, j]), 'in force at the first '
                                                '/admittance/state'))
    if data.has('/parameter_events'):
        pe = data.topics['/parameter_events']
        t = data.log_t(pe['log_ns'])
        for k in np.argsort(t, kind='stable'):
            if pe['node'][k] != data.namespace + ADMITTANCE_NODE or pe['name'][k] not in IMPEDANCE_NAMES:
                continue
            name, value, tk = pe['name'][k], float(pe['value'][k]), float(max(t[k], 0.0))
            series = timeline[name]
            old = series[-1][1] if series else None
            if series and tk <= series[0][0]:
                continue   # before the first state, which already says what was in force
            if old is not None and value == old:
                continue
            series.append((tk, value, 'parameter event'))
            events.append({'t_s': round(tk, 3), 'parameter': name, 'old': old, 'new': value})
    elif data.has('/admittance/state'):
        a = data.topics['/admittance/state']
        t = data.t('/admittance/state')
        for q in ('stiffness', 'damping', 'mass'):
            for j, axis in enumerate(AXES):
                v = a[q][:, j]
                for k in np.flatnonzero(np.diff(v) != 0.0) + 1:
                    timeline[f'{q}.{axis}'].append((float(t[k]), float(v[k]), '/admittance/state'))
                    events.append({'t_s': round(float(t[k]), 3), 'parameter': f'{q}.{axis}',
                                   'old': float(v[k - 1]), 'new': float(v[k])})
    events.sort(key=lambda e: e['t_s'])
    return timeline, events


def _safety_events(data):
    if not data.has('/safety/status'):
        return []
    s = data.topics['/safety/status']
    t = np.where(s['stamp_ns'] > 0, seconds_since(s['stamp_ns'], data.t0_ns), data.log_t(s['log_ns']))
    out, last = [], None
    for k in np.argsort(t, kind='stable'):
        key = (int(s['state'][k]), s['reason'][k])
        if key == last:
            continue
        last = key
        out.append({'t_s': round(float(t[k]), 3), 'state': _STATE_NAMES.get(key[0], str(key[0])),
                    'reason': s['reason'][k], 'source': s['source'][k]})
    return out


def stop_intervals(events, t_end):
    """Intervals spent in a protective stop after the session was first OK: [{start_s, end_s, reason}].

    ``end_s`` is ``t_end`` for a stop never reset. The latch the graph starts in (NOT_STARTED,
    and a PROTECTIVE_STOP before the first OK) is not a stop of the therapy.
    """
    out, seen_ok, current = [], False, None
    for e in events:
        if e['state'] == 'OK':
            seen_ok = True
            if current is not None:
                current['end_s'] = e['t_s']
                out.append(current)
                current = None
        elif e['state'] == 'PROTECTIVE_STOP' and seen_ok and current is None:
            current = {'start_s': e['t_s'], 'end_s': None, 'reason': e['reason'], 'source': e['source']}
    if current is not None:
        current['end_s'] = max(float(t_end), current['start_s'])
        current['never_reset'] = True
        out.append(current)
    return out


def _per_axis(values, scale=1.0, digits=3):
    return {a: (None if not np.isfinite(v) else round(float(v) * scale, digits)) for a, v in zip(AXES, values)}


def compute_numbers(data, model=None):
    """The report's numbers (a JSON-ready dict) from a :class:`SessionData`.

    ``model`` is a ``RobotModel`` (loaded when None). Each group is present
    only when the topics it needs are; ``numbers['unavailable']`` says which
    groups are missing and why.
    """
    if model is None:
        model, why = load_model()
        if why:
            data.notes.append(why)
    n = {'session': data.name, 'splits': data.splits, 'unavailable': {}}
    if data.meta is not None:
        m = data.meta
        n['meta'] = {'patient_id': m.patient_id, 'preset': m.preset, 'trajectory': m.trajectory,
                     'mode': m.mode, 'start': m.start, 'end': m.end, 'sim_time': m.sim_time,
                     'closed_cleanly': m.closed_cleanly, 'recovered': m.recovered, 'lost': m.lost,
                     'force_calibration': m.force_calibration}
    n['duration_s'] = session_duration_s(data)
    n['missing_topics'] = data.missing

    end = end_point(data, model)
    n['actual_source'] = end[2] if end is not None else None

    # --- tracking against reference + offset, at the admittance samples
    if data.has('/admittance/state') and end is not None:
        a = data.topics['/admittance/state']
        t = data.t('/admittance/state')
        wanted = a['reference'] + a['offset']
        actual = interpolate_at(end[0], end[1], t)
        err_rms, err_max = metrics.tracking_error(actual, wanted)
        fid = metrics.impedance_fidelity(actual - wanted, a['offset'])
        n['tracking'] = {'samples': int(t.size), 'rms_error_mm': _per_axis(err_rms, 1e3),
                         'worst_error_mm': _per_axis(err_max, 1e3),
                         'rms_offset_mm': _per_axis(metrics.rms(a['offset']), 1e3),
                         'impedance_fidelity': _per_axis(fid, 1.0, 4)}
    else:
        n['unavailable']['tracking'] = 'needs /admittance/state (reference and impedance offset)'

    # --- force (task frame)
    force = task_force(data, model)
    if force is not None:
        tf, f, how = force
        n['force'] = {'source': how, 'min_n': _per_axis(f.min(axis=0)), 'max_n': _per_axis(f.max(axis=0))}
    else:
        n['unavailable']['force'] = 'needs /admittance/state or /ft_sensor/wrench'

    # --- saturation
    sat = saturation_flags(data)
    if sat is not None:
        t, flags, how = sat
        share = metrics.time_share(t, flags) if t.size >= 2 else np.zeros(3)
        n['saturation'] = {'source': how, 'any': round(metrics.time_share(t, flags.any(axis=1)), 4)
                           if t.size >= 2 else 0.0,
                           'per_joint': {j: round(float(s), 4) for j, s in zip(JOINTS, share)}}
        if data.has('/valve_state'):
            n['saturation']['count'] = int(data.topics['/valve_state']['saturation_count'][-1])
    else:
        n['unavailable']['saturation'] = 'needs /valve_state or /servo/state'

    n['safety_events'] = _safety_events(data)
    n['stops'] = stop_intervals(n['safety_events'], n.get('duration_s') or 0.0)
    if not data.has('/safety/status'):
        n['unavailable']['safety_events'] = 'needs /safety/status'
    _, n['impedance_changes'] = impedance_timeline(data)
    if not (data.has('/parameter_events') or data.has('/admittance/state')):
        n['unavailable']['impedance_changes'] = 'needs /parameter_events or /admittance/state'

    # --- loop timing
    if data.has('/joint_states') and data.topics['/joint_states']['stamp_ns'].size >= 3:
        lt = metrics.loop_timing(data.t('/joint_states'))
        n['loop_timing'] = {'samples': lt.samples, 'period_p50_ms': round(lt.period_p50_s * 1e3, 3),
                            'period_p99_ms': round(lt.period_p99_s * 1e3, 3),
                            'period_max_ms': round(lt.period_max_s * 1e3, 3),
                            'gaps': lt.gaps, 'missed_samples': lt.missed}
    else:
        n['unavailable']['loop_timing'] = 'needs /joint_states (3 samples or more)'

    # --- patient side, over the admittance samples (or the whole end-point record)
    n['patient'] = _patient_numbers(data, end, force, n['unavailable'])
    from .movement_report import movement_numbers
    n['movement'], why = movement_numbers(data, model)
    if why:
        n['unavailable']['movement quality'] = why
    n['notes'] = list(data.notes)
    return n


def task_force(data, model):
    """``(t, force (n, 2) N, source)`` in the task frame, or None."""
    if data.has('/admittance/state'):
        return (data.t('/admittance/state'), data.topics['/admittance/state']['force'],
                'force_task of /admittance/state (tared, task frame)')
    if data.has('/ft_sensor/wrench') and data.has('/joint_states') and model is not None:
        w = data.topics['/ft_sensor/wrench']
        tw = data.t('/ft_sensor/wrench')
        q = interpolate_at(data.t('/joint_states'), np.nan_to_num(data.topics['/joint_states']['position']), tw)
        f = np.array([(model.rotation_task_sensor(qk) @ fk)[:2] for qk, fk in zip(q, w['force'])])
        return tw, f, '/ft_sensor/wrench rotated into the task frame (not tared)'
    return None


def saturation_flags(data):
    """``(t, saturated (n, 3) bool per joint, source)``, or None without /valve_state and /servo/state."""
    if data.has('/valve_state'):
        v = data.topics['/valve_state']
        return data.t('/valve_state'), np.asarray(v['saturated'], dtype=bool), '/valve_state saturated[]'
    if data.has('/servo/state'):
        s = data.topics['/servo/state']
        flags = np.abs(np.nan_to_num(s['output']) - np.nan_to_num(s['output_unsaturated'])) > 1e-9
        return data.t('/servo/state'), flags, '/servo/state output != output_unsaturated'
    return None


def _patient_numbers(data, end, force, unavailable):
    out = {}
    if end is None:
        unavailable['patient'] = 'needs /sim/ground_truth, /admittance/state or /joint_states'
        return out
    t_end, pos = end[0], end[1]
    if data.has('/admittance/state'):   # the session proper: while the admittance filter ran
        t = data.t('/admittance/state')
        pos = interpolate_at(t_end, pos, t)
    else:
        t = t_end
    t, pos = unique_times(t, pos)
    if t.size < 3:
        unavailable['patient'] = f'only {t.size} end-point samples'
        return out
    out['samples'] = int(t.size)
    out['range_of_motion_mm'] = _per_axis(metrics.range_of_motion(pos), 1e3, 2)
    out['path_length_mm'] = round(metrics.path_length(pos) * 1e3, 2)
    try:
        segments, out['movements_from'] = None, 'the end-point'
        if data.has('/therapy/reference'):   # move by move, even when the patient never rests
            tr, ref = unique_times(data.t('/therapy/reference'), data.topics['/therapy/reference']['point'])
            if tr.size >= 3 and np.max(metrics.range_of_motion(ref)) > 0.005:
                spans = [(tr[a], tr[b]) for a, b in metrics.movement_segments(tr, ref, window_s=0.05)]
                idx = [(int(np.searchsorted(t, a)), int(np.searchsorted(t, b, side='right')) - 1)
                       for a, b in spans]
                segments = [(a, b) for a, b in idx if 0 <= a < b < t.size]
                out['movements_from'] = 'the therapy reference'
        sm = metrics.movement_smoothness(t, pos, window_s=SMOOTHNESS_WINDOW_S, segments=segments)
        out['smoothness_dsj'] = None if not np.isfinite(sm.median_dsj) else round(sm.median_dsj, 1)
        out['movements'] = sm.movements
    except metrics.MetricsError as err:
        unavailable['smoothness'] = str(err)
    if force is None:
        unavailable['patient force'] = 'needs /admittance/state or /ft_sensor/wrench'
        return out
    tf, f = unique_times(force[0], force[1])
    peak, mean = metrics.force_magnitude(f)
    out['force_peak_n'] = round(peak, 3)
    out['force_mean_n'] = round(mean, 3)
    cycles, axis = metrics.force_cycles(f)
    out['force_cycles'] = cycles
    out['force_cycles_axis'] = AXES[axis]
    fa = interpolate_at(tf, f, t)
    try:
        w = metrics.patient_work(t, fa, pos, window_s=VELOCITY_WINDOW_S)
        out['work_j'] = {'net': round(w.net_j, 4), 'assisting': round(w.assisting_j, 4),
                         'resisting': round(w.resisting_j, 4)}
    except metrics.MetricsError as err:
        unavailable['work'] = str(err)
    return out

