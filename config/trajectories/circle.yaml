# Circles in the arm's plane through the start point, centre 0.06 m further along +y
# (reach), first moving up (+x). The phase is minimum-jerk over the whole segment, so
# the hand starts and ends at rest; 8 s per turn on average. Task frame, m.
# No start_xy: anchored at the end-point where /therapy/start finds it.
description: two circles of radius 0.06 m
repetitions: 1
segments:
  - type: circle
    radius_m: 0.06
    period_s: 8.0          # s, mean time per turn
    turns: 2
    initial_direction: up
