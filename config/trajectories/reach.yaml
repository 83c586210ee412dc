# Point-to-point minimum-jerk reaches out to three targets and back to the start,
# as offsets (m) from the anchor in the task frame (x vertical up, y horizontal reach).
# No start_xy: anchored at the end-point where /therapy/start finds it.
description: centre-out reaches, forward, forward-up and forward-down
repetitions: 2
segments:
  - {type: reach, name: forward, target_xy: [0.00, 0.15], duration_s: 2.0, dwell_s: 1.0}
  - {type: reach, name: back, target_xy: [0.00, 0.00], duration_s: 2.0, dwell_s: 1.0}
  - {type: reach, name: forward-up, target_xy: [0.08, 0.12], duration_s: 2.0, dwell_s: 1.0}
  - {type: reach, name: back, target_xy: [0.00, 0.00], duration_s: 2.0, dwell_s: 1.0}
  - {type: reach, name: forward-down, target_xy: [-0.08, 0.12], duration_s: 2.0, dwell_s: 1.0}
  - {type: reach, name: back, target_xy: [0.00, 0.00], duration_s: 2.0, dwell_s: 1.0}
