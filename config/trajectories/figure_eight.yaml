# A horizontal figure-eight centred on the start point: 0.20 m across in y (reach),
# 0.08 m high in x (vertical), minimum-jerk phase (starts and ends at rest), 12 s per
# turn on average. Task frame, m.
# No start_xy: anchored at the end-point where /therapy/start finds it.
description: figure-eight 0.20 m wide, 0.08 m high
repetitions: 2
segments:
  - type: figure_eight
    width_m: 0.20
    height_m: 0.08
    period_s: 12.0         # s, mean time per turn
    turns: 1
