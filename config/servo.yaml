# pneubot_servo parameters (ros2 params file). Units: gains in V per rad (kp), V per rad.s (ki),
# V.s per rad (kd), in the torque-linear units of U_des (volts at the linkage's reference angle).
# PID gains: ISTE Nelder-Mead on the simulator's +0.2 rad step (kp bounded to 0.45 V/rad so a
# 0.2 rad step does not saturate the valves), plus a small integral gain for the residual gravity.
# Pole-placement models: identified on the simulator at 100 Hz by ./pneubot identify --joint J
# --shipped (ARX, two A coefficients, two B coefficients, delay 2), with the settings of
# config/identify.yaml ("shipped", where the choice of each joint's PRBS is explained); with one B
# coefficient joint3 matches the paper's Eq. (1).
pneubot_servo:
  ros__parameters:
    rate_hz: 100.0
    controller: pole_placement
    linearise: true
    feedforward: true
    gravity_compensation: true       # the model's gravity torque as feed-forward (pneubot_description)
    u_limit_v: 0.12
    velocity_filter_hz: 10.0
    demand_filter_hz: 6.0
    demand_filter_order: 2           # the paper's H is first order (1); 2 cuts joint2's chatter 4x
    pid:
      joint1: {kp: 0.45, ki: 0.5, kd: 0.0054}
      joint2: {kp: 0.45, ki: 0.5, kd: 0.0186}
      joint3: {kp: 0.45, ki: 0.5, kd: 0.0}
    pole_placement:
      sample_time: 0.01
      pole_re: 0.5                      # the paper's 0.3 +- 0.05j suit joint3; on joint1 and joint2, five times
      pole_im: 0.1                      # lower in gain, they chatter on pot noise (30 mV std, README)
      integral: false                   # with the paper's fast poles the integral design's R has a root
                                        # outside the unit circle (-1.47): it chatters on the sim; see README
      antiwindup: true
      auxiliary_pole: 0.0               # none; with integral: true use 0.95, the integrator's slow pole that
                                        # gives the design a delay margin of 3.5+ samples (docs/method.md)
      # ./pneubot identify --joint J --shipped (config/identify.yaml): two B coefficients (z^-2, z^-3).
      # adaptive: self-tuning of the joint (RLS with forgetting and a redesign, selftune.py).
      # The paper's one-b form (joint3: a -1.7591 0.7589, b 0.0859) misses the hold's half sample, and
      # the paper's fast poles designed on it limit-cycle on the simulator; designed on these they do not.
      joint1: {a: [-1.7917, 0.7914], b: [0.0118, 0.0277], delay: 2, adaptive: false}
      joint2: {a: [-1.8430, 0.8437], b: [0.0063, 0.0166], delay: 2, adaptive: false}
      joint3: {a: [-1.5298, 0.5296], b: [0.0447, 0.0722], delay: 2, adaptive: false}
