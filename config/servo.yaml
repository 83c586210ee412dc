# pneubot_servo parameters (ros2 params file). Units: gains in V per rad (kp), V per rad.s (ki),
# V.s per rad (kd), in the torque-linear units of U_des (volts at the linkage's reference angle).
# PID gains: ISTE Nelder-Mead on the simulator's +0.2 rad step (kp bounded to 0.45 V/rad so a
# 0.2 rad step does not saturate the valves), plus a small integral gain for the residual gravity.
# Pole-placement models: identified on the simulator at 100 Hz by ./pneubot identify (ARX, two A
# coefficients, one B coefficient, delay 2); joint3 matches the paper's Eq. (1).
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
    demand_filter_order: 1
    pid:
      joint1: {kp: 0.45, ki: 0.5, kd: 0.0054}
      joint2: {kp: 0.45, ki: 0.5, kd: 0.0186}
      joint3: {kp: 0.45, ki: 0.5, kd: 0.0}
    pole_placement:
      sample_time: 0.01
      pole_re: 0.5                      # the paper used 0.3 +- 0.05j: with one sample of realtime jitter it
                                        # saturates 18 % of the time and drifts 9 mm at rest (README)
      pole_im: 0.1
      integral: false                   # with the paper's fast poles the integral design's R has a root
                                        # outside the unit circle (-1.47): it chatters on the sim; see README
      antiwindup: true
      joint1: {a: [-1.8704, 0.8738], b: [0.0285], delay: 2}
      joint2: {a: [-1.8921, 0.8926], b: [0.0184], delay: 2}
      joint3: {a: [-1.7591, 0.7589], b: [0.0859], delay: 2}
