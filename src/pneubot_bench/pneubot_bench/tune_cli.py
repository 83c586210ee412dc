"""./pneubot tune: ISTE Nelder-Mead tuning of one joint's PID gains on the simulator's step response."""
import argparse
import sys


def main(argv=None):
    p = argparse.ArgumentParser(prog='pneubot tune', description=__doc__)
    p.add_argument('--joint', default='joint3', choices=['joint1', 'joint2', 'joint3'])
    p.add_argument('--step', type=float, default=0.2, help='rad, step size about the linkage reference angle')
    p.add_argument('--iterations', type=int, default=60)
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--kp-max', type=float, default=0.45, help='V/rad, upper bound of kp')
    p.add_argument('--out', default='gains.yaml', help='params YAML to write (merged per joint)')
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    if not (0.0 < args.kp_max <= 5.0):
        p.error(f'--kp-max {args.kp_max} V/rad: allowed above 0 up to 5 (the servo\'s range of pid.<joint>.kp)')
    if not (0.01 <= abs(args.step) <= 0.5):
        p.error(f'--step {args.step} rad: allowed 0.01 to 0.5 in magnitude')
    from tqdm import tqdm

    from pneubot_bench.joint_experiments import step_response
    from pneubot_control.pid import PidGains
    from pneubot_control.servo import ServoConfig
    from pneubot_control.tune import tune_pid, write_gains_yaml
    from pneubot_description.model import RobotModel
    model = RobotModel.load()

    def simulate(gains):
        cfg = ServoConfig(controller='pid')
        cfg.pid = dict(cfg.pid)
        cfg.pid[args.joint] = gains
        r = step_response(cfg, joint=args.joint, step_rad=args.step, duration_s=1.5, model=model,
                          plant_overrides={'pot_noise_rad': 0.0, 'pot_resolution_rad': 0.0})
        after = r.t >= 0.3
        return r.t[after] - 0.3, r.demand[after], r.theta[after]

    bar = tqdm(total=args.iterations, desc=f'tune {args.joint}', unit='it')

    def progress(it, cost):
        bar.update(1)
        bar.set_postfix(iste=f'{cost:.3g}')

    res = tune_pid(simulate, PidGains(kp=0.3, ki=0.5, kd=0.01), bounds=[(0, args.kp_max), (0, 10), (0, 0.1)],
                   seed=args.seed, maxiter=args.iterations, progress=progress)
    bar.close()
    g = res.gains
    print(f'{args.joint}: kp {g.kp:.4f} V/rad, ki {g.ki:.4f} V/(rad s), kd {g.kd:.4f} V s/rad; '
          f'ISTE {res.cost0:.3g} -> {res.cost:.3g}')
    write_gains_yaml(args.out, args.joint, g, res.cost, {'step_rad': args.step, 'seed': args.seed})
    print(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
