# pneubot_trajectory: the therapy reference publisher. Loaded by scripts/run_trajectory.py;
# `-p name:=value` after it overrides these. All read-only (set at start).
pneubot_trajectory:
  ros__parameters:
    rate_hz: 100.0                        # Hz, [1, 1000]: publication rate, = the control rate
    trajectory_file: extend_retract.yaml  # a path, or a file name in config/trajectories/ (paper Fig. 8)
    repetitions: 0                        # [0, 10000]: times the segments are played; 0 = as the file says
    approach_speed_mps: 0.05              # m/s, [0.005, 0.5]: peak speed of the approach to the first point
    stop_time_s: 0.5                      # s, [0.05, 10]: smooth deceleration of /therapy/stop
