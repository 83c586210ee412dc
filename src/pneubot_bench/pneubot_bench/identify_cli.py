"""./pneubot identify: excite a joint of the simulator with a PRBS and fit the paper's ARX model."""
import argparse
import os
import sys

import numpy as np

from pneubot_bench.identify_config import JOINTS, load_identify_config

PAPER = {'a': (-1.76, 0.76), 'b': (0.0845,)}


def main(argv=None):
    p = argparse.ArgumentParser(prog='pneubot identify', description=__doc__,
                                epilog='Defaults: config/identify.yaml, its "paper" entry (with --shipped, the '
                                       'joint\'s "shipped" entry).')
    p.add_argument('--joint', default=None, choices=list(JOINTS), help='default joint3')
    p.add_argument('--shipped', action='store_true',
                   help='the settings behind config/servo.yaml\'s model of --joint (config/identify.yaml); '
                        'the options below override them')
    p.add_argument('--amplitude', type=float, default=None, help='V, PRBS amplitude on the linearised input')
    p.add_argument('--duration', type=float, default=None, help='s of simulated excitation')
    p.add_argument('--hold', type=int, default=None,
                   help='samples, shortest PRBS level (1: white, for models that fast poles are designed on)')
    p.add_argument('--seed', type=int, default=None)
    p.add_argument('--na', type=int, default=None)
    p.add_argument('--nb', type=int, default=None)
    p.add_argument('--delay', type=int, default=None, help='samples')
    p.add_argument('--plot', default='identify.png', help='PNG of measured vs predicted ("" for none)')
    p.add_argument('--bag', help='fit from a recorded session (its /servo/state) instead of exciting the sim')
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        cfg = load_identify_config()
    except (OSError, ValueError) as exc:
        print(f'identify: config/identify.yaml: {exc}', file=sys.stderr)
        return 2
    args.joint = args.joint or cfg.paper_joint
    base = cfg.shipped[args.joint] if args.shipped else cfg.paper
    for opt, value in (('amplitude', base.amplitude_v), ('duration', base.duration_s), ('hold', base.hold),
                       ('seed', base.seed), ('na', base.na), ('nb', base.nb), ('delay', base.delay)):
        if getattr(args, opt) is None:
            setattr(args, opt, value)
    if not (0.0 < args.amplitude <= 0.12):
        p.error(f'--amplitude {args.amplitude} V: allowed (0, 0.12] (the valve range)')
    if not (1 <= args.hold <= 50):
        p.error(f'--hold {args.hold} samples: allowed 1 to 50')
    if not (1.0 <= args.duration <= 600.0):
        p.error(f'--duration {args.duration} s: allowed [1, 600]')
    from pneubot_bench.joint_experiments import IdentifyResult, identify_joint
    if args.bag:
        from pneubot_control.bagdata import BagDataError, servo_samples
        from pneubot_control.sysid import fit_arx
        try:
            t, u, y = servo_samples(args.bag, args.joint)
        except BagDataError as exc:
            print(f'identify: {exc}', file=sys.stderr)
            return 2
        dt = float(np.median(np.diff(t)))
        print(f'identify: {args.joint} from {args.bag}: {len(t)} samples at {1 / dt:.0f} Hz', flush=True)
        m = fit_arx(u, y, args.na, args.nb, args.delay, dt_s=dt)
        pred = np.full_like(y, np.nan)
        p_ = m.predict(u, y)
        pred[len(y) - len(p_):] = p_
        res = IdentifyResult(m, t - t[0], u, y, pred, args.joint)
    else:
        print(f'identify: {args.joint}, PRBS ±{args.amplitude} V (levels of {args.hold} samples or more) for '
              f'{args.duration:g} s (simulated) ...',
              flush=True)
        res = identify_joint(args.joint, args.amplitude, args.duration, args.seed, args.na, args.nb, args.delay,
                             min_hold=args.hold)
        m = res.model
    print('A(z^-1) = 1 ' + ' '.join(f'{c:+.4f} z^-{i + 1}' for i, c in enumerate(m.a)))
    print('B(z^-1) = ' + ' '.join(f'{c:+.4f} z^-{i}' for i, c in enumerate(m.b)) + f'   delay {m.delay} samples')
    print(f'normalised prediction error {m.npe:.4f}')
    if args.joint == 'joint3' and args.na == 2 and args.nb == 1 and args.delay == 2:
        print(f'paper Eq. (1): a1 {PAPER["a"][0]}, a2 {PAPER["a"][1]}, b {PAPER["b"][0]}; '
              f'here a1 {m.a[0]:+.4f}, a2 {m.a[1]:+.4f}, b {m.b[0]:.4f} '
              f'({100 * (m.b[0] / PAPER["b"][0] - 1):+.1f} %)')
    print('servo.yaml: pole_placement.%s: {a: [%s], b: [%s], delay: %d}' % (
        args.joint, ', '.join(f'{c:.4f}' for c in m.a), ', '.join(f'{c:.4f}' for c in m.b), m.delay))
    if args.plot:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        ax1.plot(res.t, res.theta, label='measured')
        ax1.plot(res.t, res.predicted, '--', label='one-step prediction')
        ax1.set_ylabel(f'{args.joint} angle (rad)')
        ax1.legend()
        ax1.grid(True, alpha=0.3)
        ax2.step(res.t, res.u_des, where='post', lw=0.7)
        ax2.set_ylabel('u_des (V)')
        ax2.set_xlabel('time (s)')
        ax2.grid(True, alpha=0.3)
        fig.suptitle(f'identification of {args.joint}: npe {m.npe:.4f}')
        fig.tight_layout()
        fig.savefig(args.plot, dpi=100)
        print(f'plot: {os.path.abspath(args.plot)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
