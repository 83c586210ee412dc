# Richardson et al. (2005), Section 6, impedance test 5: K = 130 N/m, C = 130 N·s/m, M = 0,
# the same on both task axes (x vertical up, y horizontal reach).
# Force amplitude in the paper's experiment: ±12 N, sinusoidal in Fx and Fy (a person
# pushing the end-point in a circle) while the robot extends and retracts in y
# (config/trajectories/extend_retract.yaml).
# Use: --ros-args --params-file config/impedance/test5.yaml
pneubot_admittance:
  ros__parameters:
    stiffness:      # N/m, range [0, 500]
      x: 130.0
      y: 130.0
    damping:        # N·s/m, range [10, 500]
      x: 130.0
      y: 130.0
    mass:           # kg, range [0, 20]; 0 = spring-damper, as in therapy
      x: 0.0
      y: 0.0
