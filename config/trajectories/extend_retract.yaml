# The paper's task-space test (Richardson et al. 2005, Section 5, Fig. 8), also the
# scenario of its impedance tests (Section 6): extend 0.20 m horizontally along task y
# (reach) and retract to the start, with no motion in x. Each move is minimum-jerk over
# 4 s, with a 1 s rest at each end: +0.20 m at 4 s, back at 9 s, 10 s per cycle.
# No start_xy: the trajectory is anchored at the end-point where /therapy/start finds it.
# Task frame: x vertical up, y horizontal reach, m.
description: extend and retract 0.20 m in y (paper Fig. 8)
repetitions: 3
segments:
  - type: extend_retract
    name: extend and retract
    amplitude_m: 0.20     # m, along +y (away from the base)
    axis: y
    duration_s: 4.0       # s, each of the extension and the retraction
    dwell_s: 1.0          # s, rest at full extension and again at the start
